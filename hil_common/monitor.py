"""Per-message receive monitors: timeout, cycle-time statistics, E2E counts.

A monitor never reads the clock: callers pass integer nanoseconds (the node's clock for
arrival, the frame's own timestamp - the kernel's where the interface gives one - for the
cycle statistics). Queries (``is_valid``, ``snapshot``) do not change state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil_common.e2e import E2ECounters
from hil_common.e2e_profiles import E2ECheckStatus, E2EReceiver

DEFAULT_TIMEOUT_FACTOR = 10.0


class CycleStats:
    """Running statistics of inter-frame intervals, kept as integer nanoseconds (exact sums).

    A frame costs a few integer additions (:meth:`add_ns`); the mean, standard deviation and extremes
    are computed from the sums when asked, in seconds.
    """

    __slots__ = ("count", "sum_ns", "sumsq_ns", "min_ns", "max_ns")

    def __init__(self) -> None:
        self.count = 0
        self.sum_ns = 0
        self.sumsq_ns = 0
        self.min_ns: int | None = None
        self.max_ns = 0

    def add_ns(self, dt_ns: int) -> None:
        self.count += 1
        self.sum_ns += dt_ns
        self.sumsq_ns += dt_ns * dt_ns
        if self.min_ns is None or dt_ns < self.min_ns:
            self.min_ns = dt_ns
        if dt_ns > self.max_ns:
            self.max_ns = dt_ns

    def add(self, dt: float) -> None:
        """One interval in seconds (rounded to the nanosecond)."""
        self.add_ns(int(round(dt * 1e9)))

    @property
    def mean(self) -> float:
        return self.sum_ns / self.count * 1e-9 if self.count else 0.0

    @property
    def std(self) -> float:
        n = self.count
        if n < 2:
            return 0.0
        return math.sqrt((n * self.sumsq_ns - self.sum_ns * self.sum_ns) / (n * (n - 1))) * 1e-9

    @property
    def minimum(self) -> float:
        return math.inf if self.min_ns is None else self.min_ns * 1e-9

    @property
    def maximum(self) -> float:
        return self.max_ns * 1e-9


@dataclass(frozen=True)
class MonitorSnapshot:
    """What a dashboard or report shows of one message."""

    name: str
    period_s: float | None
    frames: int
    rate_hz: float
    cycle_mean_s: float
    cycle_std_s: float
    cycle_min_s: float
    cycle_max_s: float
    timeouts: int
    timed_out: bool
    e2e: E2ECounters | None


_NEVER = 1 << 62  #: a deadline no node time reaches (no timeout watched)


class MessageMonitor:
    """Monitor of one received message.

    Per frame (:meth:`observe`) and per step (:meth:`update`) it does a few integer operations: the
    timeout is kept as the absolute node time after which the message counts as silent.

    Args:
        name: the message's name.
        period_ns: expected period; None for event messages (no timeout).
        timeout_factor: the message times out after this many periods.
        e2e: the E2E receiver of the message's decoder (its counts are the node's), None when unprotected.
    """

    __slots__ = ("name", "_period_ns", "timeout_factor", "e2e", "frames", "timeouts", "last_arrival_ns",
                 "last_frame_ts_ns", "first_frame_ts_ns", "cycle", "_in_timeout", "_watch_from_ns", "_timeout_ns",
                 "deadline_ns")

    def __init__(self, name: str, period_ns: int | None, timeout_factor: float = DEFAULT_TIMEOUT_FACTOR,
                 e2e: E2EReceiver | None = None):
        self.name = name
        self.timeout_factor = timeout_factor
        self.e2e = e2e
        self.frames = 0
        self.timeouts = 0
        self.last_arrival_ns: int | None = None
        self.last_frame_ts_ns: int | None = None
        self.first_frame_ts_ns: int | None = None
        self.cycle = CycleStats()
        self._in_timeout = False
        self._watch_from_ns: int | None = None
        #: the node time after which :meth:`update` reports a timeout (_NEVER while none can happen)
        self.deadline_ns = _NEVER
        self.period_ns = period_ns

    @property
    def period_ns(self) -> int | None:
        return self._period_ns

    @period_ns.setter
    def period_ns(self, value: int | None) -> None:
        self._period_ns = value
        self._timeout_ns = None if value is None else int(value * self.timeout_factor)
        self._rearm()

    @property
    def timeout_ns(self) -> int | None:
        return self._timeout_ns

    def _rearm(self) -> None:
        reference = self.last_arrival_ns if self.last_arrival_ns is not None else self._watch_from_ns
        if self._timeout_ns is None or reference is None or self._in_timeout:
            self.deadline_ns = _NEVER
        else:
            self.deadline_ns = reference + self._timeout_ns

    def arm(self, now_ns: int) -> None:
        """Start watching for timeouts from ``now_ns`` even before the first frame."""
        self._watch_from_ns = now_ns
        self._rearm()

    def observe(self, arrival_ns: int, frame_ts_ns: int, data: bytes | None = None) -> E2ECheckStatus:
        """Record one frame; returns its AUTOSAR E2E check status (OK for unprotected messages)."""
        self.frames += 1
        last = self.last_frame_ts_ns
        if last is not None:  # self.cycle.add_ns(frame_ts_ns - last), inline: this runs for every frame
            c, dt = self.cycle, frame_ts_ns - last
            c.count += 1
            c.sum_ns += dt
            c.sumsq_ns += dt * dt
            if c.min_ns is None or dt < c.min_ns:
                c.min_ns = dt
            if dt > c.max_ns:
                c.max_ns = dt
        else:
            self.first_frame_ts_ns = frame_ts_ns
        self.last_frame_ts_ns = frame_ts_ns
        self.last_arrival_ns = arrival_ns
        self._in_timeout = False
        timeout = self._timeout_ns
        self.deadline_ns = _NEVER if timeout is None else arrival_ns + timeout
        if self.e2e is not None and data is not None:
            return self.e2e.check(data)
        return E2ECheckStatus.OK

    def is_valid(self, now_ns: int) -> bool:
        """True while the message arrives within its timeout (pure query)."""
        if self._timeout_ns is None:
            return self.last_arrival_ns is not None
        reference = self.last_arrival_ns if self.last_arrival_ns is not None else self._watch_from_ns
        if reference is None:
            return False
        return now_ns - reference <= self._timeout_ns

    def update(self, now_ns: int) -> bool:
        """Count a new timeout event when the message has just gone silent; True on that event."""
        if now_ns <= self.deadline_ns:
            return False
        self._in_timeout = True
        self.deadline_ns = _NEVER
        self.timeouts += 1
        return True

    def snapshot(self) -> MonitorSnapshot:
        """A copy of the figures, for dashboards and reports."""
        span = 0.0
        if self.first_frame_ts_ns is not None and self.last_frame_ts_ns is not None:
            span = (self.last_frame_ts_ns - self.first_frame_ts_ns) * 1e-9
        return MonitorSnapshot(
            name=self.name,
            period_s=None if self.period_ns is None else self.period_ns * 1e-9,
            frames=self.frames,
            rate_hz=(self.frames - 1) / span if span > 0 else 0.0,
            cycle_mean_s=self.cycle.mean,
            cycle_std_s=self.cycle.std,
            cycle_min_s=self.cycle.minimum if self.cycle.count else 0.0,
            cycle_max_s=self.cycle.maximum,
            timeouts=self.timeouts,
            timed_out=self._in_timeout,
            e2e=None if self.e2e is None else E2ECounters(**vars(self.e2e.counters)),
        )
