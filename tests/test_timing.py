"""The cycle arithmetic the realtime loops start their timers with (tvc_core.timing)."""

import time

from hypothesis import given, strategies as st
import pytest

from tvc_core.timing import LoopStats, next_cycle_ns, sleep_until_ns


@given(now=st.integers(0, 2**63 - 1), period=st.integers(1, 10**10),
       phase=st.integers(-10**10, 10**10))
def test_next_cycle_is_the_first_instant_of_the_phase_at_or_after_now(now, period, phase):
    t = next_cycle_ns(now, period, phase)
    assert now <= t < now + period
    assert (t - phase) % period == 0


def test_next_cycle_refuses_a_period_that_is_not_positive():
    with pytest.raises(ValueError, match='period'):
        next_cycle_ns(5, 0)


def test_sleep_until_never_returns_early():
    for ahead_ns in (0, 200_000, 2_000_000):
        target = time.time_ns() + ahead_ns
        assert sleep_until_ns(target) >= target
        assert time.time_ns() >= target


def test_loop_stats_count_a_period_of_more_than_one_and_a_half_as_a_miss():
    s = LoopStats(0.001)
    for t in (0.0, 0.001, 0.002, 0.0036, 0.0046):
        s.tick(t)
    assert s.misses == 1 and s.count == 5
    assert s.report()['period_us']['max'] == pytest.approx(1600.0)
