"""Loop timing (ROS-free): the statistics the nodes keep and report (period jitter, latency,
misses), and when a loop takes its samples (on the wall clock's cycle, or in lockstep)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np

__all__ = ['LoopStats', 'CycleSchedule', 'TickPlan', 'LockstepSchedule', 'Stall', 'late_sends',
           'send_gaps', 'next_cycle_ns', 'sleep_until_ns', 'summary', 'realtime_priority',
           'PUBLISH', 'INTEGRATE', 'DONE', 'cpu_steal_ticks', 'StealRecord',
           'EPOCH_MARGIN_NS', 'postponed_epoch_ns', 'epoch_change_problem']


def summary(values_s, scale: float = 1e6) -> dict:
    """p50 / p99 / max / mean of a sequence of durations [s], in microseconds by default."""
    a = np.asarray(values_s, dtype=float)
    if a.size == 0:
        return {'n': 0, 'p50': None, 'p99': None, 'max': None, 'mean': None}
    a = a * scale
    return {'n': int(a.size), 'p50': float(np.percentile(a, 50)),
            'p99': float(np.percentile(a, 99)), 'max': float(np.max(a)),
            'mean': float(np.mean(a))}


@dataclass
class LoopStats:
    """Timing of a fixed-rate loop, measured on a monotonic wall clock.

    ``tick(now)`` at the start of each iteration records the period since the last one; a
    period longer than ``1.5 T`` counts as a deadline miss (the loop was at least half a period
    late). ``work(seconds)`` records how long the iteration computed; ``latency(seconds)`` any
    end-to-end delay the loop measures (sensor stamp to command). The process's CPU time at
    the first tick is kept, so that the CPU of the loop itself can be told from the start-up's.
    """

    period_s: float
    periods: list = field(default_factory=list)
    works: list = field(default_factory=list)
    latencies: list = field(default_factory=list)
    misses: int = 0
    first: float | None = None
    last: float | None = None
    count: int = 0
    first_cpu_s: float | None = None

    def tick(self, now: float) -> None:
        if self.last is not None:
            dt = now - self.last
            self.periods.append(dt)
            if dt > 1.5 * self.period_s:
                self.misses += 1
        else:
            self.first = now
            self.first_cpu_s = time.process_time()
        self.last = now
        self.count += 1

    def work(self, seconds: float) -> None:
        self.works.append(seconds)

    def latency(self, seconds: float) -> None:
        self.latencies.append(seconds)

    @property
    def rate_hz(self) -> float | None:
        """Mean rate over the whole run (iterations per second of wall time)."""
        if self.first is None or self.last is None or self.last <= self.first:
            return None
        return (self.count - 1) / (self.last - self.first)

    def report(self) -> dict:
        jitter = np.asarray(self.periods, dtype=float) - self.period_s
        return {
            'nominal_period_us': self.period_s * 1e6,
            'iterations': self.count,
            'mean_rate_hz': self.rate_hz,
            'period_us': summary(self.periods),
            'abs_jitter_us': summary(np.abs(jitter)),
            'work_us': summary(self.works),
            'latency_us': summary(self.latencies),
            'deadline_misses': self.misses,
            'cpu_at_first_tick_s': self.first_cpu_s,
        }


def next_cycle_ns(now_ns: int, period_ns: int, phase_ns: int = 0) -> int:
    """The first instant at or after ``now_ns`` that is ``phase_ns`` past a multiple of
    ``period_ns`` (ns since the epoch of the clock).

    Loops that start their timers at such instants keep a fixed phase to each other on one
    clock (as a field bus's distributed clock places each device's cycle): the plant samples
    at phase 0 and the controller computes later in the same period, so its command is in
    before the plant's next sample whatever the order the processes started in.
    """
    if period_ns <= 0:
        raise ValueError(f'period {period_ns} ns: must be positive')
    return now_ns + (phase_ns - now_ns) % period_ns


# the least time before scenario time 0 at which a loop still takes a new one: every node that
# keeps scenario time (plant, autopilot) must have it before the old one passes
EPOCH_MARGIN_NS = 50_000_000


def postponed_epoch_ns(epoch_ns: int, earliest_ns: int, grid_ns: int) -> int:
    """Scenario time 0 moved later by whole ``grid_ns`` (a common multiple of the periods of
    the loops that keep a phase to it, so none of their timers moves): the first such instant
    at or after ``earliest_ns``, and ``epoch_ns`` itself if that is not earlier."""
    if grid_ns <= 0:
        raise ValueError(f'grid {grid_ns} ns: must be positive')
    if earliest_ns <= epoch_ns:
        return epoch_ns
    return epoch_ns + -(-(earliest_ns - epoch_ns) // grid_ns) * grid_ns


def epoch_change_problem(old_ns: int, new_ns: int, now_ns: int, period_ns: int) -> str:
    """Why a loop of ``period_ns`` whose scenario time 0 is ``old_ns`` cannot take ``new_ns``
    at ``now_ns`` ('' if it can): only a scenario that has not begun is postponed, by whole
    periods of the loop (its timer keeps its phase)."""
    if new_ns == old_ns:
        return ''
    if old_ns - now_ns < EPOCH_MARGIN_NS:
        return (f'epoch_ns: the scenario began at {old_ns} (or begins within '
                f'{EPOCH_MARGIN_NS * 1e-9:g} s); scenario time 0 moves only before it')
    if new_ns < old_ns:
        return 'epoch_ns: scenario time 0 is only ever postponed, not brought forward'
    if (new_ns - old_ns) % period_ns:
        return (f'epoch_ns: {new_ns} is not a whole number of periods ({period_ns} ns) after '
                f'{old_ns}')
    return ''


def sleep_until_ns(target_ns: int, spin_s: float = 0.0005) -> int:
    """Wait until the wall clock (``time.time_ns``) reaches ``target_ns``: sleep, then spin the
    last ``spin_s`` (a sleep may overshoot by a few hundred microseconds, and a timer created
    just after inherits the error as its phase for the whole run). Returns the time reached."""
    import time
    rest = (target_ns - time.time_ns()) * 1e-9 - spin_s
    if rest > 0.0:
        time.sleep(rest)
    now = time.time_ns()
    while now < target_ns:
        now = time.time_ns()
    return now


class TickPlan(NamedTuple):
    """What a loop on the wall clock's cycle does at one tick (:meth:`CycleSchedule.plan`)."""

    unseen: int     # samples that pass with the torque off, neither measured nor commanded
    taken: int      # samples to take after them, each at its due time (0: the tick came early)


class CycleSchedule:
    """The samples a loop that samples at fixed instants owes the wall clock.

    Sample k is due at ``first_ns + k period_ns``. A tick that comes late owes every sample
    due since the last one it took (:meth:`owed`); each is stamped with its due time
    (:meth:`stamp`), so lateness shows as latency and never stretches the sampled physics.
    """

    def __init__(self, first_ns: int, period_ns: int) -> None:
        self.first_ns = first_ns
        self.period_ns = period_ns
        self.next_index = 0

    def owed(self, now_ns: int) -> int:
        """Samples due by ``now_ns`` not taken yet (0 when the tick came early)."""
        return max(0, (now_ns - self.first_ns) // self.period_ns + 1 - self.next_index)

    def plan(self, now_ns: int, stall_periods: int) -> TickPlan:
        """What a tick at ``now_ns`` does with the samples it owes: takes them all, the late
        ones to catch up; or, when ``stall_periods`` or more of them are late, it stalled:
        those pass unseen with the torque off (a drive does not replay what it missed) and
        only the sample due now is taken."""
        owed = self.owed(now_ns)
        if owed < 1:
            return TickPlan(0, 0)
        if owed - 1 >= stall_periods:
            return TickPlan(owed - 1, 1)
        return TickPlan(0, owed)

    def stamp(self) -> int:
        """Due time of the next sample to take."""
        return self.first_ns + self.next_index * self.period_ns

    def take(self) -> int:
        """Take the next sample; its due time."""
        ns = self.stamp()
        self.next_index += 1
        return ns


def realtime_priority() -> str:
    """Run under SCHED_FIFO at ``TVC_RT_PRIORITY`` (1-99) when set and permitted.

    Called before rclpy starts its threads, so the DDS threads inherit the policy. A fixed-rate
    loop on a busy 2-core machine otherwise waits for the time-sharing scheduler after every
    wake-up (milliseconds of jitter); HIL rigs run their loops this way (on PREEMPT_RT).
    """
    import os
    prio = os.environ.get('TVC_RT_PRIORITY')
    if not prio:
        return 'time-sharing scheduler'
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(prio)))
        return f'SCHED_FIFO priority {int(prio)}'
    except (AttributeError, OSError, ValueError) as exc:
        return f'time-sharing scheduler (SCHED_FIFO {prio} refused: {exc})'


# what a lockstep plant does next (LockstepSchedule.next)
PUBLISH, INTEGRATE, DONE = 'publish', 'integrate', 'done'


class LockstepSchedule:
    """The order of a lockstep plant's work, pipelined by one sample (ROS-free).

    The plant's state is at sample k. It publishes sample k, then integrates the interval
    [k, k+1) as soon as the command that answers sample k-1 is in (the one sample of
    computation delay; the interval from sample 0 has no command before it: torque off), and
    publishes sample k+1 at once. So while the controller computes its answer to sample k, the
    plant already integrates and publishes sample k+1 with the answer to k-1: the two work at
    the same time, and the trajectory is the one of a strict ping-pong. At most two published
    samples wait for their answers.

    Parameters
    ----------
    period_ns : int
        Sample period.
    last_index : int or None
        The last sample to publish (``None``: run until stopped). After it the plant still
        integrates the interval that starts at it (its loads are recorded), then the run is
        done once the answer to the last sample is in.
    """

    def __init__(self, period_ns: int, last_index: int | None = None) -> None:
        if period_ns <= 0:
            raise ValueError(f'period {period_ns} ns: must be positive')
        self.period_ns = period_ns
        self.last_index = last_index
        self.state_index = 0        # the sample the plant's state is at
        self.published_index = -1   # the newest sample published

    def next(self, answered: Callable[[int], bool]) -> tuple[str, int] | None:
        """What to do now, as (``PUBLISH``, stamp of the sample to publish), (``INTEGRATE``,
        stamp of the interval's start) or (``DONE``, stamp of the last sample); ``None``: wait
        for a command. ``answered(stamp_ns)`` tells whether the answer to a sample is in."""
        k, last, period = self.state_index, self.last_index, self.period_ns
        beyond = last is not None and k > last
        if self.published_index < k and not beyond:
            return PUBLISH, k * period
        if beyond:
            return (DONE, last * period) if answered(last * period) else None
        if k == 0 or answered((k - 1) * period):
            return INTEGRATE, k * period
        return None

    def published(self) -> None:
        """The sample the state is at went out."""
        self.published_index = self.state_index

    def integrated(self) -> None:
        """The interval from the state's sample was integrated: the state is at the next."""
        self.state_index += 1

    def waiting_for(self) -> list[int]:
        """Stamps of the published samples whose answers the plant still needs, oldest first
        (what a retransmission republishes)."""
        first = max(0, self.state_index - 1)
        return [i * self.period_ns for i in range(first, self.published_index + 1)]


@dataclass(frozen=True)
class Stall:
    """A stretch of wall time in which a loop stood still, seen in the messages it sent."""

    start_ns: int           # when it stopped: first late message's due time, or last send
    duration_s: float       # how long it stood still
    what: str               # whose messages show it

    @property
    def end_ns(self) -> int:
        return self.start_ns + int(round(self.duration_s * 1e9))

    def text(self, epoch_ns: int = 0) -> str:
        return (f'{self.what} stood still {self.duration_s * 1e3:.1f} ms from t = '
                f'{(self.start_ns - epoch_ns) * 1e-9:.3f} s')


def late_sends(due_ns, sent_ns, threshold_s: float, what: str) -> list[Stall]:
    """Stalls of a loop that stamps each message with the time it was due (the plant stamps a
    sample with its scheduled instant): a run of messages sent more than ``threshold_s`` after
    their due time is one stall, as long as the largest lateness in it, from the first late
    message's due time. Messages in any order; ``sent_ns`` the send (DDS source) times."""
    due = np.asarray(due_ns, dtype=np.int64)
    sent = np.asarray(sent_ns, dtype=np.int64)
    order = np.argsort(due, kind='stable')
    due, late = due[order], (sent[order] - due[order]) * 1e-9
    out = []
    i, n = 0, len(due)
    while i < n:
        if late[i] <= threshold_s:
            i += 1
            continue
        j = i
        while j + 1 < n and late[j + 1] > threshold_s:
            j += 1
        out.append(Stall(int(due[i]), float(np.max(late[i:j + 1])), what))
        i = j + 1
    return out


def send_gaps(sent_ns, threshold_s: float, what: str) -> list[Stall]:
    """Stalls of a loop that sends every period: gaps longer than ``threshold_s`` between its
    consecutive sends (in any order)."""
    sent = np.sort(np.asarray(sent_ns, dtype=np.int64))
    gaps = np.diff(sent) * 1e-9
    return [Stall(int(sent[k]), float(gaps[k]), what) for k in np.nonzero(gaps > threshold_s)[0]]


def cpu_steal_ticks(stat_text: str) -> int | None:
    """The time the hypervisor ran something else on this VM's CPUs (the ``steal`` column of
    the ``cpu`` line of /proc/stat, all CPUs together), in clock ticks; None if absent."""
    first = stat_text.split('\n', 1)[0].split()
    if len(first) < 9 or first[0] != 'cpu':
        return None
    try:
        return int(first[8])
    except ValueError:
        return None


class StealRecord:
    """Samples of the VM's steal time over a run, to tell the host's stalls from the loop's:
    while the host runs something else, every thread of the VM stands still, real-time
    priority or not.

    Parameters
    ----------
    tick_s : float
        The length of a /proc/stat tick (``1 / os.sysconf('SC_CLK_TCK')``).
    """

    def __init__(self, tick_s: float) -> None:
        self.tick_s = tick_s
        self.samples: list[tuple[int, int]] = []

    def add(self, now_ns: int, ticks: int | None) -> None:
        if ticks is not None:
            self.samples.append((now_ns, ticks))

    def report(self, start_ns: int, end_ns: int, epoch_ns: int) -> dict | None:
        """Steal between ``start_ns`` and ``end_ns``: its CPU time [ms] and, for each sample
        interval that had some, its end (s after ``epoch_ns``) and ms; None if not sampled."""
        inside = [(t, v) for t, v in self.samples if start_ns <= t <= end_ns]
        if len(inside) < 2:
            return None
        bursts = [(round((t1 - epoch_ns) * 1e-9, 3), round((v1 - v0) * self.tick_s * 1e3, 1))
                  for (_, v0), (t1, v1) in zip(inside, inside[1:]) if v1 > v0]
        return {'cpu_ms': round((inside[-1][1] - inside[0][1]) * self.tick_s * 1e3, 1),
                'bursts': bursts}
