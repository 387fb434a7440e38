"""Helpers shared by the ROS benchmarks: client spinning and stopping node processes.

The benchmark clients drive their executor with ``spin_once`` loops (``spin`` and
``spin_until_future_complete`` misbehave in this rclpy, see shared/ROS2_ON_PYPI.md).
"""
import signal
import subprocess
import time


def stop_process(proc):
    """Stop a node process with SIGINT (a clean exit frees its Fast DDS segments), then harder."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.terminate()
            proc.wait(5)


class SpinOnceClient:
    """Mixin for a bench client with ``executor``, ``node`` and ``pub`` attributes."""

    def spin_for(self, seconds):
        """Serve callbacks for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def wait_matched(self, timeout=20.0, poll=0.05):
        """Spin until the node subscribes to ``pub`` and publishes the first two answer topics."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.pub.get_subscription_count() > 0 and all(
                    s.get_publisher_count() > 0 for s in list(self.node.subscriptions)[:2]):
                return True
            self.executor.spin_once(timeout_sec=poll)
        return False
