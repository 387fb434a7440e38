"""The node's accounting and report levels (control/accounting.py), without rclpy."""

import pytest

from pt1300_dynamics.control.accounting import ERROR, OK, WARN, Accounting, Thresholds


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_quiet_period_is_ok_and_counts_carry_over():
    acc = Accounting()
    for _ in range(5):
        acc.message_in()
        acc.computed(1e-4)
    acc.messages_out(15)
    report = acc.report(model='full')
    assert report.level == OK and report.message == 'ok'
    assert report.values['messages_in'] == 5 and report.values['messages_out'] == 15
    assert report.values['period_messages_in'] == 5 and report.values['model'] == 'full'
    assert acc.report().values['period_messages_in'] == 0  # a new period, totals kept
    assert acc.report().values['messages_in'] == 5


@pytest.mark.parametrize('refused, level', [(1, WARN), (4, WARN), (5, ERROR), (10, ERROR)])
def test_rejection_rate_sets_the_level(refused, level):
    acc = Accounting(Thresholds(rejection_error=0.5))
    for i in range(10):
        acc.message_in()
        if i < refused:
            acc.refused('time', 'header.stamp is negative')
        else:
            acc.computed(1e-4)
    report = acc.report()
    assert report.level == level
    assert f'rejected {refused} of 10' in report.message and 'time: header.stamp' in report.message
    assert report.values['rejected_time'] == refused


@pytest.mark.parametrize('median_ms, level', [(0.5, OK), (2.0, WARN), (20.0, ERROR)])
def test_median_compute_time_sets_the_level(median_ms, level):
    acc = Accounting(Thresholds(compute_warn_ms=1.0, compute_error_ms=10.0))
    for _ in range(9):
        acc.message_in()
        acc.computed(median_ms * 1e-3)
    acc.message_in()
    acc.computed(0.5)  # one long trajectory does not move the median
    report = acc.report()
    assert report.level == level
    assert float(report.values['compute_ms_max']) == pytest.approx(500.0)


def test_refusals_are_logged_once_per_period_per_kind():
    clock = Clock()
    acc = Accounting(log_period=1.0, clock=clock)
    assert 'rejected message (time)' in acc.refused('time', 'a')
    assert acc.refused('time', 'b') is None and acc.refused('time', 'c') is None
    assert acc.refused('not_finite', 'd') is not None  # another kind has its own budget
    clock.t = 1.5
    line = acc.refused('time', 'e')
    assert '(2 more time rejections not logged)' in line
    assert acc.rejected == 5 and acc.last_rejection == 'time: e'
