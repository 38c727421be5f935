"""The wire of the embedded bus when its timing matters (``--bus-timing``): arbitration and wire time.

A frame handed to the bus is *released*; whenever the wire is idle, the released frame with the
highest priority (the lowest identifier; a base frame before an extended one with the same 11
leading bits, as arbitration decides) starts, and it ends its wire time later
(:func:`hil_common.bus_timing.frame_bits`, worst-case stuffing, classic or CAN FD with the data
phase at the data bitrate): the receivers have it at that instant, and never before. A frame on
the wire is never interrupted. This is :func:`hil_common.bus_timing.arbitrate`'s model, run
incrementally: :meth:`WireModel.advance` moves it to an instant, delivering the frames that ended
by then, and decides no start at or after that instant (frames released at that instant, by the
phases of the tick that starts there, may still compete).

Each sender's controller holds **one frame per identifier** (a transmit mailbox, as AUTOSAR's
CanIf with one hardware object per PDU): a new frame of an identifier whose previous frame has
not won arbitration yet replaces it, and the replaced frame is *missed* (never sent). So an
overloaded bus shows as late and missed frames of the low-priority messages, with bounded delays,
instead of queues growing without end.

Per identifier the model records frames delivered, the queueing delay (start minus release: the
wait for the wire) and the latency (end minus release), *late* frames (latency beyond the
message's deadline, its period: the next instance was already due) and missed ones.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

from hil_common.bus_timing import frame_bits, wire_time
from hil_common.embedded_bus import SharedFrame, restamp
from hil_common.errors import must_be


def priority(arbitration_id: int, extended: bool) -> tuple[int, int, int]:
    """The arbitration order of an identifier: lower wins (base 11 bits, then base before extended)."""
    if extended:
        return arbitration_id >> 18, 1, arbitration_id & 0x3FFFF
    return arbitration_id, 0, 0


@dataclass
class MessageTiming:
    """What the wire did to one identifier's frames (seconds)."""

    delivered: int = 0
    missed: int = 0  #: replaced in their mailbox by the next frame before they won arbitration
    late: int = 0  #: latency beyond the deadline (the message's period)
    delay_sum: float = 0.0
    delay_max: float = 0.0
    latency_sum: float = 0.0
    latency_max: float = 0.0
    deadline: float | None = None

    def as_dict(self) -> dict:
        n = self.delivered
        return {"delivered": n, "missed": self.missed, "late": self.late, "deadline_s": self.deadline,
                "delay_mean_s": self.delay_sum / n if n else None, "delay_max_s": self.delay_max if n else None,
                "latency_mean_s": self.latency_sum / n if n else None,
                "latency_max_s": self.latency_max if n else None}


@dataclass
class _Pending:
    frame: SharedFrame
    sender: object
    release: float
    duration: float
    key: tuple = field(default=())
    replaced: bool = False


class WireModel:
    """One CAN wire at its bitrates (see the module docstring).

    Args:
        bitrate: nominal (arbitration) bitrate [bit/s].
        data_bitrate: CAN FD data-phase bitrate [bit/s]; FD frames with bit rate switch need it.
        deadlines: identifier -> deadline [s] (the message's period) for counting late frames.
        timed: the identifiers that take the wire; any other frame is delivered at once, as if on a
            channel of its own (None: every frame takes the wire).
    """

    def __init__(self, bitrate: float, data_bitrate: float | None = None, deadlines: dict[int, float] | None = None,
                 timed: set[int] | None = None):
        for name, value in (("bitrate", bitrate), ("data_bitrate", data_bitrate)):
            if value is None and name == "data_bitrate":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < float("inf"):
                raise ValueError(must_be(name, "bits per second > 0", value))
        self.bitrate, self.data_bitrate = float(bitrate), None if data_bitrate is None else float(data_bitrate)
        self.deadlines = dict(deadlines or {})
        self.timed = None if timed is None else frozenset(timed)
        self.timing: dict[int, MessageTiming] = {}
        self._mailbox: dict[tuple, _Pending] = {}  #: (sender, id) -> the frame waiting in it
        self._ready: list[tuple] = []  #: heap of (release, priority, seq, pending): by release first
        self._seq = 0
        self._current: tuple[_Pending, float, float] | None = None  #: (frame, start, end) on the wire
        self._idle_at = 0.0
        self.busy_s = 0.0  #: total wire time of the frames sent

    def times(self, frame: SharedFrame) -> bool:
        """Whether ``frame`` takes the wire (else it is delivered at once)."""
        return self.timed is None or frame.arbitration_id in self.timed

    def duration(self, frame: SharedFrame) -> float:
        """Wire time of ``frame`` [s] with worst-case stuffing."""
        bits = frame_bits(len(frame.data), extended=frame.is_extended_id, fd=frame.is_fd,
                          brs=frame.bitrate_switch)
        return wire_time(bits, self.bitrate, self.data_bitrate)

    def release(self, frame: SharedFrame, sender) -> None:
        """A frame handed to the bus at its timestamp (its sender's mailbox for that identifier)."""
        stats = self._stats(frame.arbitration_id)
        key = (id(sender), frame.arbitration_id, frame.is_extended_id)
        waiting = self._mailbox.get(key)
        if waiting is not None:
            waiting.replaced = True
            stats.missed += 1
        pending = _Pending(frame, sender, frame.timestamp, self.duration(frame), key)
        self._mailbox[key] = pending
        heapq.heappush(self._ready, (pending.release, self._seq, pending))
        self._seq += 1

    def in_flight(self) -> int:
        """Frames released and not delivered yet (on the wire or waiting)."""
        return len(self._mailbox) + (self._current is not None)

    def advance(self, until: float) -> list[tuple[SharedFrame, object]]:
        """Move the wire to ``until``: the frames that ended by then, stamped with their end, in order."""
        delivered = []
        while True:
            if self._current is not None:
                pending, start, end = self._current
                if end > until:
                    break
                self._current = None
                self._idle_at = end
                delivered.append((restamp(pending.frame, end, True), pending.sender))
                self._account(pending, start, end)
                continue
            start = self._next_start()
            if start is None or start >= until:
                break
            pending = self._pick(start)
            end = start + pending.duration
            self._current = (pending, start, end)
            self.busy_s += pending.duration
        return delivered

    def summary(self) -> dict:
        return {"bitrate": self.bitrate, "data_bitrate": self.data_bitrate, "busy_s": self.busy_s,
                "timed": None if self.timed is None else sorted(self.timed),
                "in_flight": self.in_flight(), "messages": {i: t.as_dict() for i, t in sorted(self.timing.items())}}

    # -- internals -------------------------------------------------------------------------
    def _stats(self, arbitration_id: int) -> MessageTiming:
        stats = self.timing.get(arbitration_id)
        if stats is None:
            stats = self.timing[arbitration_id] = MessageTiming(deadline=self.deadlines.get(arbitration_id))
        return stats

    def _drop_replaced(self) -> None:
        while self._ready and self._ready[0][2].replaced:
            heapq.heappop(self._ready)

    def _next_start(self) -> float | None:
        """When the wire starts its next frame: when it is idle and a frame is released."""
        self._drop_replaced()
        if not self._ready:
            return None
        return max(self._idle_at, self._ready[0][0])

    def _pick(self, start: float) -> _Pending:
        """The highest-priority frame released by ``start`` (arbitration at start of frame)."""
        candidates = []
        while self._ready and self._ready[0][0] <= start:
            item = heapq.heappop(self._ready)
            if not item[2].replaced:
                candidates.append(item)
        best = min(candidates, key=lambda item: (priority(item[2].frame.arbitration_id, item[2].frame.is_extended_id),
                                                  item[0], item[1]))
        for item in candidates:
            if item is not best:
                heapq.heappush(self._ready, item)
        pending = best[2]
        del self._mailbox[pending.key]
        return pending

    def _account(self, pending: _Pending, start: float, end: float) -> None:
        stats = self._stats(pending.frame.arbitration_id)
        delay, latency = start - pending.release, end - pending.release
        stats.delivered += 1
        stats.delay_sum += delay
        stats.latency_sum += latency
        stats.delay_max = max(stats.delay_max, delay)
        stats.latency_max = max(stats.latency_max, latency)
        if stats.deadline is not None and latency > stats.deadline + 1e-12:
            stats.late += 1
