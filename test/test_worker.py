"""The node's trajectory worker thread (pt1300_dynamics.control.worker), without ROS."""

import threading

import pytest

from pt1300_dynamics.control.worker import Done, Failed, TrajectoryWorker


class RefusedError(ValueError):
    pass


class Harness:
    """A worker whose jobs wait for ``gate`` (to hold one running) and record their order."""

    def __init__(self, max_waiting=10):
        self.gate = threading.Event()
        self.gate.set()
        self.started = threading.Event()
        self.ran = []
        self.woken = 0
        self.worker = TrajectoryWorker(
            self.compute, self.wake, max_waiting, refusals=(RefusedError,)
        )

    def compute(self, payload):
        self.started.set()
        assert self.gate.wait(10.0)
        self.ran.append(payload)
        if payload == 'refuse':
            raise RefusedError('no')
        if payload == 'bug':
            raise ZeroDivisionError('a bug')
        return payload.upper()

    def wake(self):
        self.woken += 1

    def hold(self):
        """Submit a job and keep it running until :meth:`release`."""
        self.gate.clear()
        self.started.clear()
        self.worker.submit(0, 1, 'held')
        assert self.started.wait(10.0)

    def release(self):
        self.gate.set()
        assert self.worker.wait_idle(10.0)


@pytest.fixture
def h():
    harness = Harness()
    yield harness
    harness.gate.set()
    harness.worker.close()


def test_jobs_run_in_arrival_order_and_their_results_are_collected_once(h):
    h.hold()
    for seq, name in enumerate('abc', start=1):
        assert h.worker.submit(seq, 2, name) == []
    assert h.worker.busy and h.worker.waiting == 3
    h.release()
    assert h.ran == ['held', 'a', 'b', 'c']
    results = h.worker.results()
    assert [(r.seq, r.value, r.error) for r in results] == [
        (0, 'HELD', None),
        (1, 'A', None),
        (2, 'B', None),
        (3, 'C', None),
    ]
    assert h.worker.results() == [] and not h.worker.busy
    assert h.woken == 4  # one wake-up per result


def test_waiting_jobs_are_bounded_by_points_and_the_oldest_superseded(h):
    h.hold()
    assert h.worker.submit(1, 4, 'a') == []
    assert h.worker.submit(2, 4, 'b') == []  # 8 points wait, bound 10
    assert h.worker.submit(3, 4, 'c') == [1]  # 12 > 10: the oldest goes
    assert h.worker.submit(4, 9, 'd') == [2, 3]  # the newest always stays
    assert h.worker.waiting == 1
    h.release()
    assert h.ran == ['held', 'd']
    assert [r.seq for r in h.worker.results()] == [0, 4]


def test_a_job_over_the_bound_is_clipped_to_it_and_superseded_by_the_next(h):
    h.hold()
    assert h.worker.submit(1, 10**9, 'huge') == []  # cost clipped to the bound
    assert h.worker.submit(2, 1, 'small') == [1]
    h.release()
    assert h.ran == ['held', 'small']


def test_refusals_are_results_and_bugs_are_reported_without_stopping_the_worker(h):
    for seq, payload in enumerate(['refuse', 'bug', 'ok'], start=1):
        h.worker.submit(seq, 1, payload)
    assert h.worker.wait_idle(10.0)
    refused, bug, ok = h.worker.results()
    assert isinstance(refused, Done) and isinstance(refused.error, RefusedError)
    assert isinstance(bug, Failed) and bug.seq == 2
    assert 'ZeroDivisionError: a bug' in bug.traceback
    assert ok == Done(3, 'OK', None)


def test_close_drops_waiting_jobs_and_refuses_new_ones(h):
    h.hold()
    h.worker.submit(1, 1, 'a')
    h.worker.close(timeout=0.0)  # while 'held' runs: 'a' is dropped
    h.gate.set()
    h.worker.close()  # the running job finishes, the thread ends
    assert h.ran == ['held']
    with pytest.raises(RuntimeError, match='closed'):
        h.worker.submit(2, 1, 'b')


def test_a_failing_wake_does_not_stop_the_worker():
    calls = []

    def wake():
        calls.append(1)
        raise RuntimeError('executor gone')

    worker = TrajectoryWorker(str.upper, wake, 10)
    try:
        worker.submit(1, 1, 'a')
        worker.submit(2, 1, 'b')
        assert worker.wait_idle(10.0)
        assert [r.value for r in worker.results()] == ['A', 'B'] and len(calls) == 2
    finally:
        worker.close()
