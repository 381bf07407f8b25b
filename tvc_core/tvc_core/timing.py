"""Loop timing statistics the nodes keep and report (ROS-free): period jitter, latency, misses."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ['LoopStats', 'summary']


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
    end-to-end delay the loop measures (sensor stamp to command).
    """

    period_s: float
    periods: list = field(default_factory=list)
    works: list = field(default_factory=list)
    latencies: list = field(default_factory=list)
    misses: int = 0
    first: float | None = None
    last: float | None = None
    count: int = 0

    def tick(self, now: float) -> None:
        if self.last is not None:
            dt = now - self.last
            self.periods.append(dt)
            if dt > 1.5 * self.period_s:
                self.misses += 1
        else:
            self.first = now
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
        }
