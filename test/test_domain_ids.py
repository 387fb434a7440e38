"""The ROS tests' and benchmarks' domain ids come from their reserved range, never the caller's."""

import errno
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bench'))

import domain_ids  # noqa: E402


def test_the_default_range_is_200_to_229():
    assert domain_ids.reserved_ids({}) == range(200, 230)
    assert domain_ids.reserved_ids({domain_ids.ENV: ' '}) == range(200, 230)


def test_the_environment_variable_sets_the_range():
    assert domain_ids.reserved_ids({domain_ids.ENV: '210-212'}) == range(210, 213)
    assert domain_ids.reserved_ids({domain_ids.ENV: '205'}) == range(205, 206)
    assert domain_ids.reserved_ids({domain_ids.ENV: '0-232'}) == range(0, 233)


@pytest.mark.parametrize('text', ['230-240', '233', '12-3', '-1-4', 'a-b', '1-2-3', '200:210'])
def test_a_range_fast_dds_cannot_use_or_a_malformed_one_is_refused(text):
    with pytest.raises(ValueError, match=domain_ids.ENV):
        domain_ids.reserved_ids({domain_ids.ENV: text})


def test_the_largest_id_keeps_fast_dds_ports_in_range():
    # Fast DDS: port base 7400, domain gain 250, user unicast offset 11, participant gain 2
    top = domain_ids.MAX_DOMAIN_ID
    assert 7400 + 250 * top + 11 + 2 * 50 <= 65535
    assert 7400 + 250 * (top + 1) > 65535


def test_the_pick_starts_from_the_pid_within_the_range():
    env = {domain_ids.ENV: '224-226'}
    picked = {domain_ids.pick_domain_id(env, pid=pid) for pid in range(3)}
    assert picked <= set(range(224, 227))
    free = [d for d in range(224, 227) if not domain_ids.domain_in_use(d)]
    if len(free) == 3:
        assert picked == {224, 225, 226}


def test_the_pick_skips_a_domain_another_process_uses():
    env = {domain_ids.ENV: '227-228'}
    if domain_ids.domain_in_use(228):
        pytest.skip('domain 228 is in use on this host')
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        try:
            holder.bind(('0.0.0.0', 7400 + 250 * 227 + 10))  # domain 227's first participant
        except OSError as exc:
            if exc.errno != errno.EADDRINUSE:
                raise
        assert domain_ids.domain_in_use(227)
        assert domain_ids.pick_domain_id(env, pid=0) == 228


def test_the_test_harness_ignores_the_callers_ros_domain_id():
    env = dict(os.environ, ROS_DOMAIN_ID='7', **{domain_ids.ENV: '221-222'})
    code = 'import ros_fixtures; print(ros_fixtures.DOMAIN_ID)'
    out = subprocess.run(
        [sys.executable, '-c', code],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO / 'test',
    )
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) in (221, 222)
