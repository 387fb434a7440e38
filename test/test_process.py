"""The node's process helpers that need no ROS graph (ros/process.py)."""

import pytest

pytest.importorskip('rclpy')

from pt1300_dynamics.ros import process  # noqa: E402


@pytest.mark.parametrize(
    'args, enclave',
    [
        ([], ''),
        (['--ros-args', '--enclave', '/cell/node'], '/cell/node'),
        (['x', '--ros-args', '-p', 'a:=1', '-e', '/e'], '/e'),
        (['--ros-args', '-p', 'a:=1', '--', '--enclave', '/not_ros'], ''),
        (['--enclave', '/not_ros'], ''),  # not a ROS argument
    ],
)
def test_the_trajectory_participant_runs_in_the_nodes_enclave(args, enclave):
    assert process.enclave_of(args) == enclave


def test_a_stop_flag_is_set_by_its_signal_handler():
    import signal

    stop = process.Stop()
    assert not stop
    stop._on_signal(signal.SIGTERM, None)
    assert stop and stop.signal == signal.SIGTERM
