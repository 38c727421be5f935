"""The two clocks that run nodes: realtime (wall clock) and lockstep (virtual time over the bus).

* :class:`RealtimeRunner` runs one or several nodes on **one** thread with absolute deadlines on
  the monotonic clock (deadline k of a node is ``t0 + k*period``, never a drifting
  ``sleep(period)``): it sleeps to the earliest deadline (optionally finishing with a short
  spin), hands every node the frames queued for it, steps the nodes that are due in the order of
  the run's :class:`~hil_common.phases.PhaseSchedule` (frames of the SENSE nodes are delivered
  before the ACT nodes step), and records each step's lateness (start minus deadline) and compute
  time in :class:`CycleTimes`. A node more than a period late skips the deadlines it missed
  (counted as overruns; an absolute schedule never bursts). Work that is not a node (flushing a
  log, a dashboard's snapshot) runs in the slack before the next deadline (``idle``). The nodes
  start at their first deadline at or after the loop is ready (t = 0 when the caller did its slow
  set-up before fixing t = 0, as :class:`bench.drivers.RealtimeDriver` does): a deadline before
  the loop existed was never due, and is no overrun.
* :class:`LockstepRunner` does nothing on its own: each LOCKSTEP_SYNC frame from the bench sets
  virtual time to ``SyncTick * TickPeriod``; in its own phase the node steps and answers with its
  LOCKSTEP_ACK. It is what a node *process* runs (``clutch-bench plant|ecu --clock lockstep``); the
  bench steps the nodes it hosts itself (:mod:`hil_common.lockstep`), without any sync frame.

  A sync is checked before virtual time moves: the first is tick 0, each next one is the same
  tick in a later phase or the next tick, with the run's tick period and a phase of the DBC's
  table. Any other sync (a stray or forged frame) is counted in ``bad_syncs`` and ignored, so no
  frame can make a plant simulate hours in one step.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import can

from hil_common.errors import BenchError, BenchTimeoutError, NodeFailure, must_be
from hil_common.node import NodeABC, RateLimitedLog
from hil_common.phases import Phase, PhaseSchedule

log = logging.getLogger(__name__)
_PHASES = (Phase.SENSE, Phase.ACT, Phase.STOP)

SYNC_MESSAGE = "LOCKSTEP_SYNC"
#: lateness and compute times are binned by the microsecond up to this bound (then one overflow bin)
HISTOGRAM_LIMIT_NS = 65_536_000
#: the coarse histogram of reports: upper edges in microseconds (the last bin is everything above)
REPORT_EDGES_US = (10, 20, 50, 100, 200, 500, 1_000, 2_000, 5_000, 10_000, 20_000, 50_000)


def ack_message(node_name: str) -> str:
    """Name of the acknowledgement message a node sends in lockstep."""
    return f"LOCKSTEP_ACK_{node_name}"


def ack_signals(node_name: str) -> tuple[str, str]:
    """Names of the tick and phase signals of a node's acknowledgement (AckPlantTick, AckPlantPhase)."""
    prefix = f"Ack{node_name.capitalize()}"
    return f"{prefix}Tick", f"{prefix}Phase"


def frame_timestamp_ns(msg: can.Message) -> int:
    """A received frame's own timestamp (the kernel's on SocketCAN) in nanoseconds."""
    return int(round(msg.timestamp * 1e9))


class CycleTimes:
    """A distribution of durations (ns): exact count, mean and maximum, quantiles to the microsecond.

    Memory does not grow with the run: one counter per microsecond up to
    :data:`HISTOGRAM_LIMIT_NS` and one above it. A quantile is the upper edge of the microsecond in
    which it falls (never below the true value), the maximum itself when that is smaller. Counts
    are also kept per block of 1024 bins, so that a quantile walks at most 64 blocks and then one block's
    bins up to the quantile's (a few hundred steps for a lateness p99), cheap enough for a live
    dashboard's snapshot.
    """

    _BINS = HISTOGRAM_LIMIT_NS // 1000
    _BLOCK_BITS = 10

    def __init__(self) -> None:
        self.counts = [0] * (self._BINS + 1)
        self.blocks = [0] * ((self._BINS >> self._BLOCK_BITS) + 1)
        self.n = 0
        self.total_ns = 0
        self.max_ns = 0

    def add(self, ns: int) -> None:
        if ns < 0:
            ns = 0
        i = ns // 1000
        if i > self._BINS:
            i = self._BINS
        self.counts[i] += 1
        self.blocks[i >> self._BLOCK_BITS] += 1
        self.n += 1
        self.total_ns += ns
        if ns > self.max_ns:
            self.max_ns = ns

    def quantile_ns(self, q: float) -> int | None:
        """The q-quantile (0 < q <= 1) in ns, or None without samples."""
        if not self.n:
            return None
        rank = max(1, int(-(-q * self.n // 1)))  # ceil(q * n)
        seen = 0
        for b, in_block in enumerate(self.blocks):
            if seen + in_block < rank:
                seen += in_block
                continue
            counts, i = self.counts, b << self._BLOCK_BITS
            seen += counts[i]
            while seen < rank:  # to the bin where the count reaches the rank (a live p99 is in its first few
                i += 1  # hundred bins: a walk stops there, a whole block's running sums cost ~40 us)
                seen += counts[i]
            return self.max_ns if i >= self._BINS else min((i + 1) * 1000, self.max_ns)
        return self.max_ns

    def histogram(self) -> dict[str, int]:
        """Counts by the coarse bins of :data:`REPORT_EDGES_US` ("<=10us", ..., ">50000us")."""
        out, lo = {}, 0
        for edge in REPORT_EDGES_US:
            out[f"<={edge}us"] = sum(self.counts[lo:edge])
            lo = edge
        out[f">{REPORT_EDGES_US[-1]}us"] = sum(self.counts[lo:])
        return out

    def summary(self) -> dict:
        """Seconds: count, mean, p50, p99, p99.9, max, and the coarse histogram."""
        def s(ns):
            return None if ns is None else ns * 1e-9

        return {"count": self.n, "mean_s": s(self.total_ns / self.n) if self.n else None,
                "p50_s": s(self.quantile_ns(0.5)), "p99_s": s(self.quantile_ns(0.99)),
                "p999_s": s(self.quantile_ns(0.999)), "max_s": s(self.max_ns) if self.n else None,
                "histogram": self.histogram()}


@dataclass
class RealtimeStats:
    """Loop figures of one node under a realtime runner."""

    steps: int = 0
    overruns: int = 0  #: deadlines skipped because the node was late by more than a period
    max_lateness_s: float = 0.0
    period_s: float = 0.0
    lateness: CycleTimes = field(default_factory=CycleTimes, repr=False)  #: step start minus its deadline
    compute: CycleTimes = field(default_factory=CycleTimes, repr=False)  #: duration of each step

    def live(self) -> dict:
        """Plain figures for a dashboard: counts, lateness p50/p99/max and compute p99 so far (seconds)."""
        def s(ns):
            return None if ns is None else ns * 1e-9

        late, compute = self.lateness, self.compute
        return {"steps": self.steps, "overruns": self.overruns, "max_lateness_s": self.max_lateness_s,
                "period_s": self.period_s, "lateness_p50_s": s(late.quantile_ns(0.5)),
                "lateness_p99_s": s(late.quantile_ns(0.99)), "compute_p99_s": s(compute.quantile_ns(0.99))}

    def summary(self) -> dict:
        """Everything, for metrics.json: counts, and the lateness and compute distributions."""
        return {"steps": self.steps, "overruns": self.overruns, "period_s": self.period_s,
                "max_lateness_s": self.max_lateness_s, "lateness": self.lateness.summary(),
                "compute": self.compute.summary()}


@dataclass
class _Member:
    node: NodeABC
    period_ns: int
    stats: RealtimeStats
    next_due: int = 0
    offset_ns: int = 0  #: the node's deadlines are ``k * period + offset``


def _check_period(period) -> float:
    if isinstance(period, bool) or not isinstance(period, (int, float)) or not 0 < period < float("inf"):
        raise ValueError(must_be("period_s", "a period > 0 s", period))
    return float(period)


#: a handle, what takes its frames (``take(frame, now_ns)``), and whose they are (for a crash)
Receiver = tuple[can.BusABC, Callable[[can.Message, int], None], str]


def node_receiver(node: NodeABC) -> Receiver:
    """The node's own handle, its frames handed to :meth:`NodeABC.handle_frame` (arrival = now)."""
    handle = node.handle_frame
    return node.bus, lambda msg, now_ns: handle(msg, now_ns, int(msg.timestamp * 1e9)), node.NAME


class RealtimeRunner:
    """Run nodes on the wall clock, on one thread, each with its own fixed step period.

    Args:
        nodes: a node, or several (one loop for all: no thread per node).
        period_s: the period of a single node; with several, ``periods``.
        periods: node name -> period [s].
        schedule: the order of the nodes due at one deadline (default: from their ``PHASE``).
        receivers: whose frames to dispatch before each phase (default: each node's own handle).
        spin_s: finish each wait by spinning this long (a dedicated core: less lateness, more CPU).
        idle: called as ``idle(now_ns, slack_ns)`` after each deadline's steps (housekeeping).
        phase_offset_s: the nodes of the schedule's k-th phase are due ``k * phase_offset_s`` after
            their period's deadline (a time-triggered schedule: the ECU samples once the plant's
            SENSE work is done, instead of queueing behind it; its lateness is then its own).
            Less than the shortest period divided by the number of phases.
    """

    clock_mode = "realtime"

    def __init__(self, nodes: NodeABC | Sequence[NodeABC], period_s: float | None = None, *,
                 periods: dict[str, float] | None = None, schedule: PhaseSchedule | None = None,
                 receivers: Iterable[Receiver] | None = None, spin_s: float = 0.0,
                 idle: Callable[[int, int], None] | None = None, phase_offset_s: float = 0.0):
        nodes = [nodes] if isinstance(nodes, NodeABC) or not isinstance(nodes, Sequence) else list(nodes)
        if period_s is not None or not periods:
            _check_period(period_s)
            periods = {n.NAME: period_s for n in nodes}
        members = []
        for node in nodes:
            period = _check_period(periods.get(node.NAME))
            members.append(_Member(node, int(round(period * 1e9)), RealtimeStats(period_s=float(period))))
        if isinstance(spin_s, bool) or not 0 <= spin_s < 1:
            raise ValueError(must_be("spin_s", "a duration in 0..1 s", spin_s))
        self.node = nodes[0]
        self.members = {m.node.NAME: m for m in members}
        schedule = schedule or PhaseSchedule.of_nodes(nodes)
        self._phases = [[self.members[n] for n in names if n in self.members] for _, names in schedule.phases]
        shortest = min(m.period_ns for m in members)
        if isinstance(phase_offset_s, bool) or not 0 <= phase_offset_s * 1e9 * len(self._phases) < shortest:
            raise ValueError(must_be("phase_offset_s", f"a duration >= 0 s shorter than the shortest period "
                                     f"({shortest * 1e-9:g} s) over the {len(self._phases)} phases", phase_offset_s))
        self.phase_offset_ns = int(round(phase_offset_s * 1e9))
        for k, phase in enumerate(self._phases):
            for m in phase:
                m.offset_ns = k * self.phase_offset_ns
        receivers = list(receivers) if receivers is not None else [node_receiver(n) for n in nodes]
        self._receivers = receivers
        #: each hosted node's receivers, and those of no hosted node (delivered at every delivery)
        self._receivers_of = {name: [r for r in receivers if r[2] == name] for name in self.members}
        self._unowned = [r for r in receivers if r[2] not in self.members]
        self.spin_ns = int(spin_s * 1e9)
        self.idle = idle
        self._t0: int | None = None

    @property
    def stats(self) -> RealtimeStats:
        """The first node's figures (the only node's, for a node process)."""
        return self.members[self.node.NAME].stats

    def all_stats(self) -> dict[str, RealtimeStats]:
        return {name: m.stats for name, m in self.members.items()}

    def now_ns(self) -> int:
        """The nodes' time: nanoseconds since the runner started."""
        return time.monotonic_ns() - (self._t0 or 0)

    def start_clock(self, t0_ns: int | None = None) -> int:
        """Fix t = 0 of the nodes' time (monotonic ns); :meth:`run` does it when nobody did."""
        self._t0 = time.monotonic_ns() if t0_ns is None else t0_ns
        return self._t0

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """Step every node at its deadlines until ``stop`` is set (or ``duration_s`` has elapsed)."""
        if self._t0 is None:
            self.start_clock()
        members = list(self.members.values())
        ready = self.now_ns()
        for m in members:  # the schedule starts at each node's first deadline once the loop is ready
            m.next_due = -(-(ready - m.offset_ns) // m.period_ns) * m.period_ns + m.offset_ns
            m.node.start(m.next_due)
        end_ns = None if duration_s is None else int(duration_s * 1e9)
        while not stop.is_set():
            deadline = min(m.next_due for m in members)
            if end_ns is not None and deadline > end_ns:
                break
            self._sleep_until(deadline)
            for phase in self._phases:
                due = [m for m in phase if m.next_due <= deadline]
                if due:
                    self._deliver(due)
                    for m in due:
                        self._step(m)
            # frames now go to the nodes due next; the others' wait in their queues: the bench's record
            # and checks of the plant's frames come after the ECU's sample, not between them
            upcoming = min(m.next_due for m in members)
            self._deliver([m for m in members if m.next_due == upcoming])
            if self.idle is not None:
                now = self.now_ns()
                self.idle(now, upcoming - now)
        self._deliver()  # every frame still queued (the last ones of the run) to what takes it

    def _step(self, m: _Member) -> None:
        start = self.now_ns()
        lateness = start - m.next_due
        try:
            m.node.step(start)
        except BenchError:
            raise
        except Exception as exc:  # a crash of a hosted node fails the run, naming the node
            raise NodeFailure(f"{m.node.NAME} crashed: {exc!r}", node=m.node.NAME) from exc
        done = self.now_ns()
        stats = m.stats
        stats.steps += 1
        stats.lateness.add(lateness)
        stats.compute.add(done - start)
        if lateness * 1e-9 > stats.max_lateness_s:
            stats.max_lateness_s = lateness * 1e-9
        m.next_due += m.period_ns
        behind = (done - m.next_due) // m.period_ns
        if behind > 0:
            stats.overruns += behind
            m.next_due += behind * m.period_ns

    def _deliver(self, members: list[_Member] | None = None) -> None:
        """Hand queued frames to their takers: every receiver's, or those of ``members`` and of no hosted node."""
        now = self.now_ns()
        if members is None:
            self._hand(self._receivers, now)
            return
        for m in members:
            self._hand(self._receivers_of[m.node.NAME], now)
        self._hand(self._unowned, now)

    @staticmethod
    def _hand(receivers: list[Receiver], now: int) -> None:
        for bus, take, name in receivers:
            try:
                while (msg := bus.recv(0)) is not None:
                    take(msg, now)
            except BenchError:
                raise
            except Exception as exc:
                raise NodeFailure(f"{name} crashed: {exc!r}", node=name) from exc

    def _sleep_until(self, deadline_ns: int) -> None:
        remaining = deadline_ns - self.now_ns()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) * 1e-9)
        while self.now_ns() < deadline_ns:  # the spin finish (a sleep rarely ends exactly on time)
            pass


class LockstepRunner:
    """Run a node in its own process (or thread) in virtual time, driven by LOCKSTEP_SYNC frames.

    Args:
        node: the node.
        liveness_timeout_s: ``run()`` without a stop event raises :class:`BenchTimeoutError` when
            no frame arrives for this long; None waits for ever (a node the bench started stops
            through its stop event when the bench is gone).
    """

    clock_mode = "lockstep"

    def __init__(self, node: NodeABC, *, liveness_timeout_s: float | None = None):
        self.node = node
        self.liveness_timeout_s = liveness_timeout_s
        self.now_ns = 0
        self.stopped = False
        self.steps = 0
        self.bad_syncs = 0  #: syncs refused (not monotonic, a jump, another tick period, no such phase)
        codec = node.codec
        self._sync = codec[SYNC_MESSAGE]
        self._ack = ack_message(node.NAME)
        self._ack_tick, self._ack_phase = ack_signals(node.NAME)
        self._started = False
        self._last: tuple[int, int] | None = None  #: (tick, phase) of the last accepted sync
        self._period_us: int | None = None
        self._log = RateLimitedLog(log)

    def handle(self, msg: can.Message) -> None:
        """One received frame: a valid sync advances time (and steps in this node's phase)."""
        if msg.arbitration_id != self._sync.frame_id or msg.is_extended_id or msg.is_remote_frame:
            self.node.handle_frame(msg, self.now_ns, self.now_ns)
            return
        if len(msg.data) != self._sync.length or msg.is_error_frame:
            self._bad_sync(f"{len(msg.data)} bytes")
            return
        sync = self._sync.decode(bytes(msg.data))
        tick, phase, period = int(sync["SyncTick"]), int(sync["SyncPhase"]), int(sync["TickPeriod"])
        problem = self._check_sync(tick, phase, period)
        if problem is not None:
            self._bad_sync(problem)
            return
        self._last, self._period_us = (tick, phase), period
        if phase == Phase.STOP:
            self.stopped = True
            return
        self.now_ns = tick * period * 1000
        if not self._started:
            self.node.start(self.now_ns)
            self._started = True
        if phase == self.node.PHASE:
            self.node.step(self.now_ns)
            self.steps += 1
            self.node.send(self._ack, {self._ack_tick: tick, self._ack_phase: phase}, self.now_ns)

    def _check_sync(self, tick: int, phase: int, period: int) -> str | None:
        """Why a sync cannot be followed, or None."""
        if phase not in _PHASES:
            return f"phase {phase} is not in the DBC's table"
        if period < 1 or (self._period_us is not None and period != self._period_us):
            return f"tick period {period} us, the run's is {self._period_us} us"
        if self._last is None:
            return None if tick == 0 else f"tick {tick} before tick 0"
        last_tick, last_phase = self._last
        if tick == last_tick and phase > last_phase:
            return None
        if tick == last_tick + 1:
            return None
        return f"tick {tick} phase {phase} after tick {last_tick} phase {last_phase}"

    def _bad_sync(self, problem: str) -> None:
        self.bad_syncs += 1
        self._log.warning("bad sync", self.now_ns, "%s: LOCKSTEP_SYNC ignored: %s", self.node.NAME, problem)

    def poll(self) -> None:
        """Handle every frame already queued, without waiting."""
        while not self.stopped:
            msg = self.node.bus.recv(timeout=0)
            if msg is None:
                return
            self.handle(msg)

    def run(self, stop: threading.Event | None = None) -> None:
        """Block, handling frames, until the bench sends STOP (or ``stop`` is set)."""
        last_frame = time.monotonic()
        while not self.stopped and not (stop is not None and stop.is_set()):
            msg = self.node.bus.recv(timeout=0.1)
            if msg is not None:
                last_frame = time.monotonic()
                self.handle(msg)
            elif self.liveness_timeout_s is not None and time.monotonic() - last_frame > self.liveness_timeout_s:
                raise BenchTimeoutError(
                    f"{self.node.NAME}: no lockstep frame for {self.liveness_timeout_s:g} s (bench gone?)")
