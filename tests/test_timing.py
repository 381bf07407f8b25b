"""The cycle arithmetic the realtime loops start their timers with (tvc_core.timing)."""

import time

from hypothesis import given, strategies as st
import pytest

from tvc_core.timing import (EPOCH_MARGIN_NS, epoch_change_problem, LoopStats, next_cycle_ns,
                             postponed_epoch_ns, sleep_until_ns)


@given(now=st.integers(0, 2**63 - 1), period=st.integers(1, 10**10),
       phase=st.integers(-10**10, 10**10))
def test_next_cycle_is_the_first_instant_of_the_phase_at_or_after_now(now, period, phase):
    t = next_cycle_ns(now, period, phase)
    assert now <= t < now + period
    assert (t - phase) % period == 0


def test_next_cycle_refuses_a_period_that_is_not_positive():
    with pytest.raises(ValueError, match='period'):
        next_cycle_ns(5, 0)


@given(epoch=st.integers(0, 2**62), ahead=st.integers(-10**10, 10**10),
       grid=st.integers(1, 10**9))
def test_a_postponed_epoch_is_the_first_grid_point_at_or_after_the_earliest(epoch, ahead, grid):
    earliest = epoch + ahead
    new = postponed_epoch_ns(epoch, earliest, grid)
    assert (new - epoch) % grid == 0 and new >= epoch
    if ahead <= 0:
        assert new == epoch
    else:
        assert earliest <= new < earliest + grid


def test_an_epoch_is_only_postponed_by_whole_periods_before_the_scenario_begins():
    now, period = 10**18, 1_000_000
    ahead = now + 2 * EPOCH_MARGIN_NS
    assert epoch_change_problem(ahead, ahead + 1000 * period, now, period) == ''
    assert epoch_change_problem(ahead, ahead, now, period) == ''          # no change
    assert 'whole number of periods' in epoch_change_problem(ahead, ahead + 1500, now, period)
    assert 'postponed, not brought forward' in epoch_change_problem(ahead, ahead - period, now,
                                                                    period)
    for began in (now, now - 1, now + EPOCH_MARGIN_NS - 1):
        assert 'moves only before it' in epoch_change_problem(began, began + period, now, period)
    with pytest.raises(ValueError, match='grid'):
        postponed_epoch_ns(0, 5, 0)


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


def test_late_sends_are_one_stall_per_run_as_long_as_the_largest_lateness():
    from tvc_core.timing import late_sends
    due = [k * 1_000_000 for k in range(20)]
    sent = [d + 200_000 for d in due]                 # 0.2 ms after their time: on time
    for k, late_ms in ((5, 30.0), (6, 29.0), (7, 28.0), (12, 6.0)):
        sent[k] = due[k] + int(late_ms * 1e6)
    order = list(reversed(range(20)))                 # the order of arrival does not matter
    stalls = late_sends([due[k] for k in order], [sent[k] for k in order], 0.005, 'plant')
    assert [(s.start_ns, round(s.duration_s, 6), s.what) for s in stalls] == [
        (5_000_000, 0.03, 'plant'), (12_000_000, 0.006, 'plant')]
    assert stalls[0].end_ns == 35_000_000
    assert stalls[0].text(epoch_ns=1_000_000) == 'plant stood still 30.0 ms from t = 0.004 s'
    assert late_sends(due, [d + 5_000_000 for d in due], 0.005, 'plant') == []   # not beyond
    assert late_sends([], [], 0.005, 'plant') == []


def test_send_gaps_are_the_stalls_of_a_periodic_sender():
    from tvc_core.timing import send_gaps, Stall
    sent = [0, 1_000_000, 2_000_000, 9_000_000, 10_000_000, 15_000_001]
    gaps = send_gaps(sent[::-1], 0.005, 'controller')
    assert [(g.start_ns, g.what) for g in gaps] == [(2_000_000, 'controller'),
                                                    (10_000_000, 'controller')]
    assert [g.duration_s for g in gaps] == pytest.approx([0.007, 0.005000001], rel=1e-12)
    assert isinstance(gaps[0], Stall)
    assert send_gaps(sent[:3], 0.005, 'controller') == []
    assert send_gaps([7], 0.005, 'controller') == []


def test_the_vms_steal_time_is_read_and_reported_where_it_happened():
    from tvc_core.timing import cpu_steal_ticks, StealRecord
    stat = ('cpu  1727730 613631 260911 612986 1855 0 4337 7926 0 0\n'
            'cpu0 863865 306815 130455 306493 927 0 2168 3963 0 0\n')
    assert cpu_steal_ticks(stat) == 7926
    assert cpu_steal_ticks('intr 1 2 3\n') is None and cpu_steal_ticks('cpu 1 2 3\n') is None
    rec = StealRecord(0.01)
    epoch = 10**18
    for k, ticks in enumerate([7926, 7926, 7929, 7929, 7930, 7935]):
        rec.add(epoch + k * 10**8, ticks)
    rec.add(epoch + 6 * 10**8, None)                    # no /proc/stat: nothing added
    # from t = 0.1 s (7926) to 0.5 s (7935): 90 ms of CPU, where each interval had some
    assert rec.report(epoch + 10**8, epoch + 5 * 10**8, epoch) == {
        'cpu_ms': 90.0, 'bursts': [(0.2, 30.0), (0.4, 10.0), (0.5, 50.0)]}
    assert rec.report(epoch + 5 * 10**8, epoch + 9 * 10**8, epoch) is None   # one sample
