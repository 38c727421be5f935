"""Per-message receive monitors: timeout, cycle-time statistics, E2E counts.

A monitor never reads the clock: callers pass integer nanoseconds (the node's clock for
arrival, the frame's own timestamp - the kernel's where the interface gives one - for the
cycle statistics). Queries (``is_valid``, ``snapshot``) do not change state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hil_common.e2e import E2ECounters
from hil_common.e2e_profiles import E2ECheckStatus, E2EReceiver

DEFAULT_TIMEOUT_FACTOR = 10.0


@dataclass
class CycleStats:
    """Running statistics of inter-frame intervals (Welford), in seconds."""

    count: int = 0
    mean: float = 0.0
    _m2: float = 0.0
    minimum: float = math.inf
    maximum: float = 0.0

    def add(self, dt: float) -> None:
        self.count += 1
        delta = dt - self.mean
        self.mean += delta / self.count
        self._m2 += delta * (dt - self.mean)
        self.minimum = min(self.minimum, dt)
        self.maximum = max(self.maximum, dt)

    @property
    def std(self) -> float:
        return math.sqrt(self._m2 / (self.count - 1)) if self.count > 1 else 0.0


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


@dataclass
class MessageMonitor:
    """Monitor of one received message."""

    name: str
    period_ns: int | None  #: expected period; None for event messages (no timeout)
    timeout_factor: float = DEFAULT_TIMEOUT_FACTOR
    #: the E2E receiver of the message's decoder (its counts are the node's), None when unprotected
    e2e: E2EReceiver | None = None
    frames: int = 0
    timeouts: int = 0
    last_arrival_ns: int | None = None
    last_frame_ts_ns: int | None = None
    first_frame_ts_ns: int | None = None
    cycle: CycleStats = field(default_factory=CycleStats)
    _in_timeout: bool = False
    _watch_from_ns: int | None = None

    @property
    def timeout_ns(self) -> int | None:
        return None if self.period_ns is None else int(self.period_ns * self.timeout_factor)

    def arm(self, now_ns: int) -> None:
        """Start watching for timeouts from ``now_ns`` even before the first frame."""
        self._watch_from_ns = now_ns

    def observe(self, arrival_ns: int, frame_ts_ns: int, data: bytes | None = None) -> E2ECheckStatus:
        """Record one frame; returns its AUTOSAR E2E check status (OK for unprotected messages)."""
        self.frames += 1
        if self.last_frame_ts_ns is not None:
            self.cycle.add((frame_ts_ns - self.last_frame_ts_ns) * 1e-9)
        else:
            self.first_frame_ts_ns = frame_ts_ns
        self.last_frame_ts_ns = frame_ts_ns
        self.last_arrival_ns = arrival_ns
        self._in_timeout = False
        if self.e2e is not None and data is not None:
            return self.e2e.check(data)
        return E2ECheckStatus.OK

    def is_valid(self, now_ns: int) -> bool:
        """True while the message arrives within its timeout (pure query)."""
        if self.timeout_ns is None:
            return self.last_arrival_ns is not None
        reference = self.last_arrival_ns if self.last_arrival_ns is not None else self._watch_from_ns
        if reference is None:
            return False
        return now_ns - reference <= self.timeout_ns

    def update(self, now_ns: int) -> bool:
        """Count a new timeout event when the message has just gone silent; True on that event."""
        watching = self.last_arrival_ns is not None or self._watch_from_ns is not None
        if self.timeout_ns is None or not watching or self._in_timeout or self.is_valid(now_ns):
            return False
        self._in_timeout = True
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
