"""The node abstraction: periodic transmission by cycle time, receive dispatch by message,
per-message monitors.

A node never reads a clock: its runner (:mod:`hil_common.clock`) calls :meth:`NodeABC.step`
with the node's time in integer nanoseconds and :meth:`NodeABC.handle_frame` for every
received frame, so the same node runs in realtime and in lockstep.

No received frame can make a node raise: a frame is checked completely (length, E2E, decoding,
declared ranges, the node's own :meth:`NodeABC._check`) before any of it is applied, and a frame
that fails is counted in :class:`RxStats` and logged at most once per second per message. What a
node sends in its periodic frames is clipped to each signal's range and counted in
:class:`TxStats` (the nodes report both counts in their status frames).
"""

from __future__ import annotations

import abc
import logging
from collections import Counter
from collections.abc import Mapping as Mapping_
from dataclasses import dataclass, field
from typing import ClassVar

import can
import numpy as np

from hil_common.binding import FrameDecoder, FrameEncoder
from hil_common.codec import Codec, MessageCodec
from hil_common.contract import cycle_time_s, messages_received_by, messages_sent_by
from hil_common.e2e import E2EConfig
from hil_common.e2e_profiles import E2ECheckStatus, E2ESender
from hil_common.errors import DecodeError, E2EError, EncodeError, must_be
from hil_common.frame_kernel import F_OUT_OF_RANGE, F_UNMAPPED, STATUS_MASK, warm_up
from hil_common.frame_kernel import check_frame as _check_frame
from hil_common.mapping import Mapping, MessageSpec, project_mapping
from hil_common.monitor import DEFAULT_TIMEOUT_FACTOR, MessageMonitor
from hil_common.phases import Phase  # noqa: F401  (the lockstep phases, re-exported where nodes import them)

RATE_LIMIT_NS = 1_000_000_000  #: one warning per second (of the node's time) per message and kind


@dataclass
class TxEntry:
    """One message this node sends: through the mapping's encoder (a message of the ECU's catalogue,
    values are quantities) or the project DBC's codec (one of the bench's own messages, values are
    signals)."""

    name: str
    frame_id: int
    is_extended: bool
    is_fd: bool
    bitrate_switch: bool
    period_ns: int | None  #: None: sent on event only
    encoder: FrameEncoder | None = None
    codec: MessageCodec | None = None
    pages: tuple[int, ...] = ()  #: multiplexer values, sent in turn
    next_page: int = 0
    next_due_ns: int = 0
    sent: int = 0
    #: the frame handed to ``bus.send``, re-used for every frame of this message (a bus copies or
    #: serialises a frame when it is sent: python-can's interfaces and the embedded bus all do)
    msg: can.Message | None = None
    #: a compiled encoder reading the sender's own value array (FrameEncoder.source_kernel): when the
    #: node's _compose returns that array as ArrayQuantities, the frame is packed from it
    source: object | None = None

    def __post_init__(self):
        self.msg = can.Message(arbitration_id=self.frame_id, is_extended_id=self.is_extended, is_fd=self.is_fd,
                               bitrate_switch=self.bitrate_switch, check=False)

    @property
    def e2e(self) -> E2ESender | None:
        """The message's E2E sender (its counter), None when unprotected."""
        return None if self.encoder is None else self.encoder.e2e

    @property
    def mapped(self) -> bool:
        return self.encoder is not None


@dataclass
class RxEntry:
    """One message this node consumes, with its monitor (which shares the decoder's E2E receiver)."""

    name: str
    length: int
    monitor: MessageMonitor
    decoder: FrameDecoder | None = None
    codec: MessageCodec | None = None
    fresh: bool = False  #: a frame was accepted since :meth:`NodeABC.take_fresh` last asked
    #: the decoder's compiled check (E2E, decoding and ranges in one call), None: the Python path
    kernel: object | None = None

    def __post_init__(self):
        if self.decoder is not None:
            self.kernel = self.decoder.kernel

    @property
    def mapped(self) -> bool:
        return self.decoder is not None

    def decode(self, data: bytes) -> dict[str, float]:
        return self.decoder.values(data) if self.decoder is not None else self.codec.decode(data)

    def checked(self, data: bytes) -> tuple[dict[str, float], str | None]:
        """The values and why one is outside its declared range (None: all within), in one pass."""
        if self.decoder is not None:
            return self.decoder.checked(data)
        values = self.codec.decode(data)
        return values, self.codec.out_of_range(values)

    def out_of_range(self, values: dict[str, float]) -> str | None:
        return self.decoder.out_of_range(values) if self.decoder is not None else self.codec.out_of_range(values)


class ArrayQuantities(Mapping_):
    """A node's quantities held in one float array, read by name: what a node's ``_compose`` may return
    instead of a dict. The frames whose entry has a source kernel (``TxEntry.source``, made for the same
    array) are packed from the array in one compiled call, without a dict or a gather."""

    __slots__ = ("array", "index")

    def __init__(self, array: np.ndarray, index: dict[str, int]):
        self.array = array
        self.index = index  #: quantity -> its place in ``array``

    def __getitem__(self, name: str) -> float:
        return float(self.array[self.index[name]])

    def __iter__(self):
        return iter(self.index)

    def __len__(self) -> int:
        return len(self.index)


class Tally(Counter):
    """A :class:`~collections.Counter` that keeps its total as it is counted (``total_count``), so a
    node can report its rejected frames every status frame without summing its counters."""

    def __init__(self, *args, **kwargs):
        self.total_count = 0
        super().__init__(*args, **kwargs)

    def __setitem__(self, key, value):
        self.total_count += value - self.get(key, 0)
        super().__setitem__(key, value)

    def __delitem__(self, key):
        self.total_count -= self.get(key, 0)
        super().__delitem__(key)

    def clear(self):
        self.total_count = 0
        super().clear()

    def update(self, *args, **kwargs):  # Counter.update fills an empty counter through dict.update
        super().update(*args, **kwargs)
        self.total_count = sum(self.values())

    def pop(self, key, *default):
        self.total_count -= self.get(key, 0)
        return super().pop(key, *default)

    def popitem(self):
        key, value = super().popitem()
        self.total_count -= value
        return key, value

    def setdefault(self, key, default=None):
        if key not in self:
            self[key] = default
        return self[key]


@dataclass
class RxStats:
    """Frames a node could not use, counted and reported instead of raised (by message name)."""

    unknown_ids: Tally = field(default_factory=Tally)  #: by id: no DBC message, extended, error, remote
    decode_errors: Tally = field(default_factory=Tally)  #: cannot be decoded: wrong length, or the decoder refused
    e2e_rejected: Tally = field(default_factory=Tally)  #: CRC error or repeated counter
    out_of_range: Tally = field(default_factory=Tally)  #: a decoded value outside its declared range
    refused: Tally = field(default_factory=Tally)  #: content the node's own check refused

    @property
    def rejected(self) -> int:
        """Every frame counted here (each field a :class:`Tally`, which keeps its total: the nodes
        report this every status frame)."""
        return (self.unknown_ids.total_count + self.decode_errors.total_count + self.e2e_rejected.total_count
                + self.out_of_range.total_count + self.refused.total_count)

    def as_dict(self) -> dict[str, dict[str, int]]:
        return {k: dict(v) for k, v in vars(self).items()}


@dataclass
class TxStats:
    """Values a node produced that its frames could not carry: clipped to the signal's range."""

    clipped: Tally = field(default_factory=Tally)  #: "MESSAGE.Signal" -> frames in which it was clipped

    @property
    def values_clipped(self) -> int:
        return self.clipped.total_count


class RateLimitedLog:
    """At most one line per key and interval of node time (opendbc's ``rate_limited_log``).

    The lines held back are counted and the count is appended to the next line that is written.
    """

    def __init__(self, logger: logging.Logger, interval_ns: int = RATE_LIMIT_NS):
        self.logger = logger
        self.interval_ns = interval_ns
        self._last: dict[str, int] = {}
        self._held: Counter = Counter()

    def log(self, level: int, key: str, now_ns: int, msg: str, *args) -> None:
        last = self._last.get(key)
        if last is not None and 0 <= now_ns - last < self.interval_ns:
            self._held[key] += 1
            return
        self._last[key] = now_ns
        held = self._held.pop(key, 0)
        if held:
            msg, args = msg + " (and %d more like it since the last line)", (*args, held)
        self.logger.log(level, msg, *args)

    def warning(self, key: str, now_ns: int, msg: str, *args) -> None:
        self.log(logging.WARNING, key, now_ns, msg, *args)


def _ns(seconds: float | None) -> int | None:
    return None if seconds is None else int(round(seconds * 1e9))


class NodeABC(abc.ABC):
    """A node of the contract (its ``NAME`` is a DBC node name: PLANT, ECU or BENCH).

    It speaks two catalogues at once. The messages that carry the bench's quantities (sensors,
    commands, status, request, truth) are those of the ECU's catalogue, through the mapping's
    encoders and decoders (:mod:`hil_common.mapping`): their values are quantities in SI units or
    the bench's codes, whatever the catalogue's names, scalings, identifiers, byte order, E2E
    profile, multiplexing or CAN FD framing. The bench's own messages (lockstep, plant status,
    configuration, faults) are those of the project's DBC, through its codec: their values are
    signals by name. Received frames are dispatched by (identifier, extended flag).

    Subclasses implement :meth:`_tick` (work for one tick), :meth:`_compose` (the values of a
    periodic message when it is due) and :meth:`_on_message` (a received, checked frame).

    Args:
        bus: the node's bus handle (None until the runner sets it).
        mapping: the ECU's catalogue through its mapping (default: the project's own).
        codec: the project DBC's codec (the bench's own messages).
        tx_periods: period [s] (None: on event) by message name, over the catalogue's.
        rx_periods: expected period [s] of received messages by name, for their timeouts.
        timeout_factor: a received periodic message times out after this many periods.
    """

    NAME: ClassVar[str]
    PHASE: ClassVar[int] = Phase.SENSE  #: lockstep phase in which this node acts
    #: messages whose timeout is watched only once a first frame arrived (others from start())
    WATCH_AFTER_FIRST_FRAME: ClassVar[frozenset[str]] = frozenset()

    def __init__(
        self,
        bus: can.BusABC,
        *,
        mapping: Mapping | None = None,
        codec: Codec | None = None,
        tx_periods: dict[str, float | None] | None = None,
        rx_periods: dict[str, float | None] | None = None,
        timeout_factor: float = DEFAULT_TIMEOUT_FACTOR,
    ):
        warm_up()  # the frame kernels compiled (or loaded from numba's cache) before the node's first frame
        self.bus = bus
        self.mapping = mapping or project_mapping()
        self.codec = codec or Codec()
        self.rx_stats = RxStats()
        self.tx_stats = TxStats()
        self.rate_limited = RateLimitedLog(logging.getLogger(type(self).__module__))
        self.watch_after_first_frame: set[str] = set(self.WATCH_AFTER_FIRST_FRAME)
        own = self.mapping.catalogue.own - set(self.mapping.messages)  #: the bench's messages no quantity is bound to
        self._own_tx = [m for m in messages_sent_by(self.NAME, self.codec.db) if m.name in own]
        self._own_rx = [m for m in messages_received_by(self.NAME, self.codec.db) if m.name in own]
        self.tx = self._build_tx(tx_periods or {})
        self.rx = self._build_rx(rx_periods or {}, timeout_factor)
        self.monitors: dict[str, MessageMonitor] = {name: e.monitor for name, e in self.rx.items()}
        self._rx_by_key = {key: self.rx[name] for key, name in self._keys(self.rx).items()}
        #: the same by frame key (identifier, bit 31 set for an extended one): the hot path's dispatch
        self._rx_by_int = {_frame_key(fid, ext): entry for (fid, ext), entry in self._rx_by_key.items()}
        self._monitor_list = list(self.monitors.items())
        self._tx_list = list(self.tx.items())
        #: the frame key of every message of either catalogue: a frame there that this node does not
        #: consume is not unknown
        self._known_int = frozenset(_frame_key(fid, ext) for fid, ext in (
            set(self.mapping.catalogue.by_key()) | {(m.frame_id, bool(m.is_extended_frame)) for m in self.codec.db.messages}))

    # -- construction -------------------------------------------------------------------
    def _build_tx(self, periods: dict[str, float | None]) -> dict[str, TxEntry]:
        specs = {spec.name: spec for spec in self.mapping.sent_by(self.NAME)}
        known = set(specs) | {m.name for m in self._own_tx}
        _reject_unknown("tx_periods", periods, known)
        entries = {}
        for name, spec in specs.items():
            entries[name] = TxEntry(name, spec.frame_id, spec.is_extended, spec.is_fd, spec.bitrate_switch,
                                    _ns(periods.get(name, spec.period_s)), encoder=self.mapping.encoder(name),
                                    pages=spec.pages)
        for m in self._own_tx:
            if E2EConfig.of(m) is not None:
                raise E2EError(f"message {m.name}: the bench's own messages carry no E2E protection")
            entries[m.name] = TxEntry(m.name, m.frame_id, bool(m.is_extended_frame), bool(m.is_fd), False,
                                      _ns(periods.get(m.name, cycle_time_s(m))), codec=self.codec[m.name])
        return entries

    def _build_rx(self, periods: dict[str, float | None], factor: float) -> dict[str, RxEntry]:
        specs = {spec.name: spec for spec in self.mapping.received_by(self.NAME)}
        known = set(specs) | {m.name for m in self._own_rx}
        _reject_unknown("rx_periods", periods, known)
        entries = {}
        for name, spec in specs.items():
            decoder = self.mapping.decoder(name)  # the monitor counts through the decoder's E2E receiver
            monitor = MessageMonitor(name, _ns(periods.get(name, spec.period_s)), factor, decoder.e2e)
            entries[name] = RxEntry(name, spec.length, monitor, decoder=decoder)
        for m in self._own_rx:
            monitor = MessageMonitor(m.name, _ns(periods.get(m.name, cycle_time_s(m))), factor)
            entries[m.name] = RxEntry(m.name, m.length, monitor, codec=self.codec[m.name])
        return entries

    def _keys(self, entries: dict) -> dict[tuple[int, bool], str]:
        out = {}
        for name, entry in entries.items():
            if entry.mapped:
                spec = self.mapping.messages[name]
                out[(spec.frame_id, spec.is_extended)] = name
            else:
                out[(entry.codec.frame_id, bool(entry.codec.message.is_extended_frame))] = name
        return out

    def rx_keys(self) -> list[tuple[int, bool]]:
        """(frame id, extended) of every message this node consumes (for kernel filters), the sync included."""
        return sorted(self._rx_by_key)

    def specs_of(self, group: str, entries: dict | None = None) -> list[MessageSpec]:
        """The mapped messages of ``group`` this node sends or receives (``entries``: self.tx or self.rx)."""
        entries = self.tx if entries is None else entries
        return [spec for spec in self.mapping.messages_of(group) if spec.name in entries]

    # -- runtime ------------------------------------------------------------------------
    def start(self, now_ns: int) -> None:
        """Arm the timeout monitors of periodic messages at the node's start time."""
        for name, monitor in self.monitors.items():
            if name not in self.watch_after_first_frame:
                monitor.arm(now_ns)
        for entry in self.tx.values():
            entry.next_due_ns = now_ns

    def handle_frame(self, msg: can.Message, arrival_ns: int, frame_ts_ns: int) -> None:
        """Check one received frame completely, then dispatch it; a bad frame is counted, never raised.

        The checks, in order: a message of either catalogue this node consumes (by identifier and
        extended flag), its length, E2E (CRC and counter, the AUTOSAR status of its profile),
        decoding, every value within its signal's declared range, then the node's own
        :meth:`_check`. Only a frame that passed all of them reaches :meth:`_on_message`.
        """
        ext = msg.is_extended_id
        entry = self._rx_by_int.get(msg.arbitration_id | _EXTENDED if ext else msg.arbitration_id)
        if entry is None or msg.is_error_frame or msg.is_remote_frame:
            aid = msg.arbitration_id
            if entry is None and not msg.is_error_frame and not msg.is_remote_frame and 0 <= aid < _EXTENDED and (
                    (aid | _EXTENDED if ext else aid) in self._known_int):
                return  # a message of the catalogues this node does not consume (e.g. another node's ack)
            self.rx_stats.unknown_ids[hex(aid) + ("x" if ext else "")] += 1
            return
        name = entry.name
        data = msg.data
        if len(data) != entry.length:
            self.rx_stats.decode_errors[name] += 1  # checked before E2E, which needs the whole payload
            self._reject(name, "undecodable", f"{len(data)} bytes, expected {entry.length}", arrival_ns)
            return
        if type(data) is not bytes:
            data = bytes(data)
        kernel = entry.kernel
        if kernel is not None:  # E2E, decoding and ranges in one compiled call (hil_common.frame_kernel)
            entry.monitor.observe(arrival_ns, frame_ts_ns)
            code = _check_frame(data, kernel.layout, kernel.e2e_state, kernel.out)
            e2e = entry.decoder.e2e
            if e2e is not None:
                if code & _STATUS_MASK:
                    status = e2e.record(code & _STATUS_MASK)
                    if status is not _OKSOMELOST:
                        self.rx_stats.e2e_rejected[name] += 1
                        self._on_e2e_error(name, status, arrival_ns)
                        return
                else:
                    e2e.counters.ok += 1
            if code & _FLAGS:  # a value out of range or without a bench name: the Python decoder names it
                values, problem = entry.checked(data)
            else:
                values, problem = kernel.values_of(kernel.out), None
        else:
            status = entry.monitor.observe(arrival_ns, frame_ts_ns, data)
            if status is not _OK and status is not _OKSOMELOST:
                self.rx_stats.e2e_rejected[name] += 1
                self._on_e2e_error(name, status, arrival_ns)
                return
            try:
                values, problem = entry.checked(data)
            except DecodeError as exc:
                self.rx_stats.decode_errors[name] += 1
                self._reject(name, "undecodable", str(exc), arrival_ns)
                return
        if problem is not None:
            self.rx_stats.out_of_range[name] += 1
            self._reject(name, "out of range", problem, arrival_ns)
            return
        problem = self._check(name, values)
        if problem is not None:
            self.rx_stats.refused[name] += 1
            self._reject(name, "refused", problem, arrival_ns)
            return
        entry.fresh = True
        self._on_message(name, values, arrival_ns)

    def passed_over_keys(self) -> frozenset[int]:
        """The frame keys (identifier, bit 31 set for an extended one) of the messages of either
        catalogue this node does not consume: :meth:`handle_frame` does nothing with their data frames."""
        return self._known_int - frozenset(self._rx_by_int)

    def take_fresh(self, name: str) -> bool:
        """True when a frame of ``name`` was accepted since the last call; else its decoder counts a
        receive cycle without new data (AUTOSAR NONEWDATA, for protected messages)."""
        entry = self.rx[name]
        fresh, entry.fresh = entry.fresh, False
        if not fresh and entry.decoder is not None:
            entry.decoder.no_new_data()
        return fresh

    @property
    def frames_rejected(self) -> int:
        """Frames received and not used (every count of :attr:`rx_stats`)."""
        return self.rx_stats.rejected

    @property
    def values_clipped(self) -> int:
        """Signal values clipped to their range in this node's frames."""
        return self.tx_stats.values_clipped

    def _reject(self, name: str, kind: str, detail: str, now_ns: int) -> None:
        self.rate_limited.warning(f"{name} {kind}", now_ns, "%s: %s %s at t=%.6f s: %s", self.NAME, name, kind,
                                  now_ns * 1e-9, detail)
        self._on_rejected(name, kind, detail, now_ns)

    def step(self, now_ns: int) -> None:
        """One tick: timeouts, the node's own work, then every periodic message that is due."""
        for name, monitor in self._monitor_list:
            if now_ns > monitor.deadline_ns and monitor.update(now_ns):
                self._on_timeout(name, now_ns)
        self._tick(now_ns)
        for name, entry in self._tx_list:
            if now_ns < entry.next_due_ns or entry.period_ns is None:
                continue
            while entry.next_due_ns <= now_ns:  # absolute schedule; missed slots are not burst
                entry.next_due_ns += entry.period_ns
            values = self._compose(name, now_ns)
            if values is not None:
                self._send_entry(entry, values, now_ns, True)

    def send(self, name: str, values: dict[str, float], now_ns: int, *, clip: bool = False) -> can.Message:
        """Encode (E2E and alive counters included) and send one frame.

        Args:
            name: a message this node sends.
            values: a mapped message's quantities (SI, bench codes; extra ones are ignored), or
                every signal of one of the bench's own messages (by name, or as the array of
                :meth:`hil_common.codec.MessageCodec.array`). A multiplexed message is sent with
                its pages in turn.
            now_ns: the node's time.
            clip: clip values outside their signal's range (counted in :attr:`tx_stats`) instead
                of raising :class:`EncodeError`; periodic frames, which carry what the node's
                physics or control law produced, are sent so.

        Returns:
            The frame sent; the node re-uses it for the message's next frame (copy it to keep it).
        """
        entry = self.tx.get(name)
        if entry is None:
            raise ValueError(must_be("name", f"a message node {self.NAME} sends ({sorted(self.tx)})", name))
        return self._send_entry(entry, values, now_ns, clip)

    def _send_entry(self, entry: TxEntry, values: dict[str, float], now_ns: int, clip: bool) -> can.Message:
        name = entry.name
        encoder = entry.encoder
        if type(values) is ArrayQuantities and entry.source is not None:  # packed from the node's array
            data, clipped = encoder.encode_array(entry.source, values.array)
        elif encoder is not None:
            page = None
            if entry.pages:
                page = entry.pages[entry.next_page]
                entry.next_page = (entry.next_page + 1) % len(entry.pages)
            own = self._own_signals(name)
            if clip:
                data, clipped = encoder.encode_clipped(values, page, own)
            else:
                data, clipped = encoder.encode(values, page, own), ()
        elif clip:
            data, clipped = entry.codec.encode_clipped(values)
        else:
            data, clipped = entry.codec.encode(values), ()
        if clipped:
            self._count_clipped(name, clipped, now_ns)
        msg = entry.msg
        msg.data = data = self._mangle(name, data)
        msg.dlc = len(data)
        self.bus.send(msg)
        entry.sent += 1
        return msg

    def _count_clipped(self, name: str, clipped: tuple[str, ...], now_ns: int) -> None:
        for signal in clipped:
            key = f"{name}.{signal}"
            self.tx_stats.clipped[key] += 1
            self.rate_limited.warning(f"{key} clipped", now_ns, "%s: %s at t=%.6f s is outside its range; clipped",
                                      self.NAME, key, now_ns * 1e-9)

    def monitor_snapshots(self) -> dict:
        """Figures of every receive monitor, for the bench and its dashboard."""
        return {name: m.snapshot() for name, m in self.monitors.items()}

    # -- hooks --------------------------------------------------------------------------
    @abc.abstractmethod
    def _tick(self, now_ns: int) -> None:
        """The node's work for the tick ending at ``now_ns``."""

    @abc.abstractmethod
    def _compose(self, name: str, now_ns: int) -> dict[str, float] | None:
        """Values of periodic message ``name`` now due (quantities or signals, see :meth:`send`); None skips this slot."""

    @abc.abstractmethod
    def _on_message(self, name: str, values: dict[str, float], now_ns: int) -> None:
        """A received frame that passed its checks: quantities (mapped message) or signals (the bench's own)."""

    def _check(self, name: str, values: dict[str, float]) -> str | None:
        """The node's own check of a decoded, in-range frame: a reason to refuse it, or None.

        Nothing may be applied here: a frame is applied whole in :meth:`_on_message` or not at all.
        """
        return None

    def _on_rejected(self, name: str, kind: str, detail: str, now_ns: int) -> None:
        """A received frame was rejected (already counted and logged); nodes that answer override this."""

    def _on_timeout(self, name: str, now_ns: int) -> None:
        self.rate_limited.warning(f"{name} timeout", now_ns, "%s: %s timed out at t=%.6f s", self.NAME, name,
                                  now_ns * 1e-9)

    def _on_e2e_error(self, name: str, status: E2ECheckStatus, now_ns: int) -> None:
        self.rate_limited.warning(f"{name} e2e", now_ns, "%s: %s E2E %s at t=%.6f s", self.NAME, name,
                                  status.value, now_ns * 1e-9)

    def _own_signals(self, name: str) -> dict[str, float] | None:
        """Values for signals of mapped message ``name`` that no quantity drives (a node's own counts)."""
        return None

    def _mangle(self, name: str, data: bytes | bytearray) -> bytes | bytearray:
        """Last look at an outgoing payload, after E2E protection (fault injection overrides this)."""
        return data


_EXTENDED = 1 << 31  #: bit 31 of a frame key: an extended identifier (29 bits) in one int with the standard ones
_OK, _OKSOMELOST = E2ECheckStatus.OK, E2ECheckStatus.OKSOMELOST  #: the statuses whose data may be used
_STATUS_MASK, _FLAGS = STATUS_MASK, F_OUT_OF_RANGE | F_UNMAPPED


def _frame_key(frame_id: int, extended: bool) -> int:
    return frame_id | _EXTENDED if extended else frame_id


def _reject_unknown(option: str, given: dict, known) -> None:
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise ValueError(must_be(option, f"keyed by messages of this node ({sorted(known)})", unknown))


__all__ = ["ArrayQuantities", "NodeABC", "Phase", "RxEntry", "RxStats", "TxEntry", "TxStats", "RateLimitedLog", "EncodeError"]
