"""The embedded bus: an in-process CAN bus on python-can's interface, cheaper than ``virtual``.

Registered as the python-can interface ``clutch-embedded`` (entry point ``can.interface`` in
``pyproject.toml``), so ``can.Bus(interface="clutch-embedded", channel="x")`` opens it, python-can's
configuration files and tools name it like any other interface, and the bench uses it as its
default when no bus is configured. Every handle opened on the same channel (any hashable) in this
process is a node on one bus; a frame one handle sends reaches every other handle (and the sender
itself with ``receive_own_messages=True``, marked ``is_rx=False``), in the order the frames were
sent, without loss.

**Why receivers cannot alter each other's frames.** python-can's ``virtual`` deep-copies every
frame for every receiver, because a :class:`can.Message` is mutable (its ``data`` is a
``bytearray``, every attribute can be assigned) and a receiver that changed its copy would change
what the others receive. Here :meth:`EmbeddedBus.send` copies the sender's frame exactly once, into
a :class:`SharedFrame`: ``data`` becomes ``bytes`` (immutable), every other field is an ``int``,
``bool``, ``float`` or the channel name (immutable values), and assigning or deleting any attribute
raises :class:`AttributeError`. An object with no mutable part and no way to rebind its parts
cannot be changed by anyone, so the one copy can be handed to every receiver. That single copy at
send is also what keeps the sender from changing the frame after sending it (re-using and
mutating its ``can.Message``). A receiver that wants to modify a frame takes a copy
(``copy.copy(frame)`` gives an ordinary mutable :class:`can.Message`). The same argument is why a
*shallow* copy per receiver would be enough once ``data`` is immutable, and why it is not enough
with python-can's ``bytearray`` (a shallow copy shares it).

**Time.** Each channel has one clock that stamps every frame at send (``time.time`` unless the
owner of the run sets another: virtual time in lockstep, the run's monotonic wall clock in
realtime, see :meth:`EmbeddedChannel.set_clock` and :meth:`EmbeddedChannel.set_time`), so every
handle sees the same timestamp for a frame and the frames of one queue never step back in time.

**Wire timing** (optional, lockstep): with a :class:`hil_common.wire.WireModel` attached
(:meth:`EmbeddedChannel.use_wire`), a sent frame is not delivered at once: it takes its wire time
at the configured bitrates, competes by identifier when the bus is busy, and is delivered (stamped
with the instant its last bit is on the wire) when the owner of virtual time moves it past that
instant (:meth:`EmbeddedChannel.advance_to`).
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any, Callable, Hashable

import can
from can import CanOperationError, CanProtocol

INTERFACE = "clutch-embedded"
MAX_CLASSIC = 8
FD_LENGTHS = frozenset((0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64))

_set = object.__setattr__


class SharedFrame(can.Message):
    """A received frame of the embedded bus: immutable, shared by every receiver (see the module doc)."""

    __slots__ = ()

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"a frame received from the embedded bus is shared by every receiver and cannot be "
                             f"changed (tried to set {name!r}); change a copy: copy.copy(frame)")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"a frame received from the embedded bus cannot be changed (tried to delete {name!r})")


class _Unsealed(can.Message):
    """A frame being filled in by :func:`share` (plain slot stores), sealed as a :class:`SharedFrame`
    by assigning its class: the layouts are the same, only the two attribute hooks differ."""

    __slots__ = ()


def share(msg: can.Message, timestamp: float, channel: Hashable, is_rx: bool) -> SharedFrame:
    """An immutable copy of ``msg`` stamped ``timestamp`` (the one copy a send makes)."""
    frame = _new(_Unsealed)
    frame.timestamp = timestamp
    frame.arbitration_id = int(msg.arbitration_id)
    frame.is_extended_id = bool(msg.is_extended_id)
    frame.is_remote_frame = bool(msg.is_remote_frame)
    frame.is_error_frame = bool(msg.is_error_frame)
    frame.channel = channel
    frame.dlc = int(msg.dlc)
    frame.data = bytes(msg.data) if msg.data is not None else b""
    frame.is_fd = bool(msg.is_fd)
    frame.is_rx = is_rx
    frame.bitrate_switch = bool(msg.bitrate_switch)
    frame.error_state_indicator = bool(msg.error_state_indicator)
    _set(frame, "__class__", SharedFrame)
    return frame


def restamp(frame: SharedFrame, timestamp: float, is_rx: bool) -> SharedFrame:
    """The same frame with another timestamp and direction (delivery after its wire time, own echo)."""
    copy = _new(_Unsealed)
    for name in _SLOTS:
        _set(copy, name, getattr(frame, name))
    copy.timestamp = timestamp
    copy.is_rx = is_rx
    _set(copy, "__class__", SharedFrame)
    return copy


_new = object.__new__
_NONE = ()  #: what take_pending returns when nothing waits (no list made)
_SLOTS = tuple(name for name in can.Message.__slots__ if name != "__weakref__")


class EmbeddedChannel:
    """The bus every handle of one channel shares: its receivers, its clock, its optional wire model."""

    def __init__(self, name: Hashable):
        self.name = name
        self.lock = threading.Lock()
        self.handles: list[EmbeddedBus] = []
        self._clock: Callable[[], float] = time.time
        self._time: float | None = None
        self.wire = None  #: a hil_common.wire.WireModel, or None: delivery at send
        self.faults = None  #: a hil_common.bus_faults.BusFaultLayer, or None: a healthy transport
        self.frames_sent = 0

    # -- time ----------------------------------------------------------------------------
    def set_clock(self, clock: Callable[[], float]) -> None:
        """Stamp frames with ``clock()`` (seconds) from now on."""
        with self.lock:
            self._clock, self._time = clock, None

    def set_time(self, seconds: float) -> None:
        """Stamp frames with this instant until told otherwise (virtual time: one call per tick)."""
        self._time = seconds

    def now(self) -> float:
        return self._time if self._time is not None else self._clock()

    # -- wire ----------------------------------------------------------------------------
    def use_wire(self, wire) -> None:
        """Deliver frames after their wire time (``wire``: a :class:`hil_common.wire.WireModel`), or None."""
        with self.lock:
            self.wire = wire

    def use_faults(self, faults) -> None:
        """Pass every sent frame through ``faults`` (a :class:`hil_common.bus_faults.BusFaultLayer`), or None."""
        with self.lock:
            self.faults = faults

    def advance_to(self, seconds: float) -> int:
        """Deliver every frame whose wire time ended by ``seconds``; returns how many were delivered."""
        if self.faults is not None:  # delayed frames that are due, a babbler's frames
            with self.lock:
                self.faults.advance(seconds)
        wire = self.wire
        if wire is None:
            return 0
        with self.lock:
            delivered = wire.advance(seconds)
            for frame, sender in delivered:
                self._deliver(frame, sender)
        return len(delivered)

    # -- frames --------------------------------------------------------------------------
    def transmit(self, sender: "EmbeddedBus", msg: can.Message) -> None:
        lock = self.lock
        lock.acquire()  # not `with`: acquire and release cost half as much (measured), per frame
        try:
            self.frames_sent += 1
            # share(msg, now, self.name, True), inline: this runs for every frame sent
            frame = _new(_Unsealed)
            t = self._time
            frame.timestamp = t if t is not None else self._clock()
            frame.arbitration_id = int(msg.arbitration_id)
            frame.is_extended_id = bool(msg.is_extended_id)
            frame.is_remote_frame = bool(msg.is_remote_frame)
            frame.is_error_frame = bool(msg.is_error_frame)
            frame.channel = self.name
            frame.dlc = int(msg.dlc)
            data = msg.data
            frame.data = bytes(data) if data is not None else b""
            frame.is_fd = bool(msg.is_fd)
            frame.is_rx = True
            frame.bitrate_switch = bool(msg.bitrate_switch)
            frame.error_state_indicator = bool(msg.error_state_indicator)
            _set(frame, "__class__", SharedFrame)
            if self.faults is not None:  # a fault layer decides; it forwards what it lets through
                self.faults.on_send(frame, sender)
                return
            wire = self.wire
            if wire is not None and wire.times(frame):
                wire.release(frame, sender)
                return
            for handle in self.handles:  # _deliver, inline: this runs for every frame sent
                if handle is sender:
                    if handle.receive_own_messages:
                        handle._put(restamp(frame, frame.timestamp, False))
                else:
                    handle._queue.append(frame)
                    if handle._waiting:
                        handle._wake.set()
        finally:
            lock.release()

    def forward(self, frame: SharedFrame, sender: "EmbeddedBus") -> None:
        """What a fault layer lets through: onto the wire model, or delivered (under the lock)."""
        if self.wire is not None and self.wire.times(frame):
            self.wire.release(frame, sender)
        else:
            self._deliver(frame, sender)

    def _deliver(self, frame: SharedFrame, sender: "EmbeddedBus") -> None:
        for handle in self.handles:
            if handle is sender:
                if handle.receive_own_messages:
                    handle._put(restamp(frame, frame.timestamp, False))
            else:
                handle._queue.append(frame)  # EmbeddedBus._put, inline: this runs for every frame and receiver
                if handle._waiting:
                    handle._wake.set()


_channels: dict[Hashable, EmbeddedChannel] = {}
_channels_lock = threading.Lock()


def channel(name: Hashable) -> EmbeddedChannel | None:
    """The channel of that name while a handle is open on it, else None."""
    with _channels_lock:
        return _channels.get(name)


class EmbeddedBus(can.BusABC):
    """One handle on an embedded channel (see the module docstring).

    Args:
        channel: any hashable; handles on equal channels share one bus.
        receive_own_messages: also receive what this handle sends (``is_rx=False``).
        fd: the handle sends and receives CAN FD frames (up to 64 bytes); classic otherwise.
        can_filters: python-can's software filters.
        kwargs: other python-can options (``bitrate``, ``data_bitrate``, ...) are accepted and kept
            (:attr:`bitrate`, :attr:`data_bitrate`): the bus itself has no bitrate, a wire model may.
    """

    def __init__(self, channel: Hashable = "clutch-embedded-0", receive_own_messages: bool = False,
                 fd: bool = False, can_filters=None, **kwargs: Any):
        self.channel_name = channel
        self.channel_info = f"embedded bus channel {channel}"
        self.receive_own_messages = bool(receive_own_messages)
        self.fd = bool(fd)
        self.bitrate = kwargs.get("bitrate")
        self.data_bitrate = kwargs.get("data_bitrate")
        self._can_protocol = CanProtocol.CAN_FD if self.fd else CanProtocol.CAN_20
        self._queue: collections.deque[SharedFrame] = collections.deque()
        self._wake = threading.Event()
        self._waiting = False
        super().__init__(channel=channel, can_filters=can_filters)
        with _channels_lock:
            chan = _channels.get(channel)
            if chan is None:
                chan = _channels[channel] = EmbeddedChannel(channel)
            with chan.lock:
                chan.handles.append(self)
        self._chan = chan

    # -- python-can's interface ----------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Put ``msg`` on the bus (one immutable copy for every receiver).

        Raises:
            CanOperationError: the handle is shut down, or the frame is not one a CAN controller of
                this kind could send (a payload longer than 8 bytes on a classic handle, an FD
                length that does not exist, an FD frame on a classic handle).
        """
        if self._is_shutdown:
            raise CanOperationError(f"{self.channel_info}: the handle is shut down")
        data = msg.data
        n = len(data) if data is not None else 0
        if msg.is_fd:
            if not self.fd:
                raise CanOperationError(f"{self.channel_info}: a CAN FD frame on a classic handle (open it with fd=True)")
            if n not in FD_LENGTHS:
                raise CanOperationError(f"{self.channel_info}: {n} bytes is not a CAN FD frame length")
        elif n > MAX_CLASSIC:
            raise CanOperationError(f"{self.channel_info}: {n} bytes in a classic CAN frame (at most 8)")
        self._chan.transmit(self, msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame that passes the filters, waiting up to ``timeout`` s (None: for ever)."""
        queue = self._queue
        filtered = self._filters is not None
        if queue and not filtered:  # the lockstep and node loops' case: a frame waits, no filter
            return queue.popleft()
        deadline = None
        while True:
            if queue:
                msg = queue.popleft()
                if not filtered or self._matches_filters(msg):
                    return msg
                continue
            if timeout is not None and timeout <= 0:
                return None
            if self._is_shutdown:
                return None
            if deadline is None and timeout is not None:
                deadline = time.monotonic() + timeout
            if not self._wait(None if deadline is None else deadline - time.monotonic()):
                if not queue:
                    return None

    def _recv_internal(self, timeout: float | None):
        msg = self.recv(timeout)
        return msg, True

    def pending(self) -> int:
        """Frames waiting in this handle's queue."""
        return len(self._queue)

    def take_pending(self) -> list[SharedFrame] | tuple[()]:
        """Every frame waiting in this handle's queue that passes the filters, in order, without waiting
        (what ``recv(0)`` would return one by one, in one call: the lockstep scheduler's delivery)."""
        queue = self._queue
        if not queue:
            return _NONE
        frames = [queue.popleft() for _ in range(len(queue))]
        if self._filters is not None:
            frames = [msg for msg in frames if self._matches_filters(msg)]
        return frames

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        chan = self._chan
        with _channels_lock:
            with chan.lock:
                if self in chan.handles:
                    chan.handles.remove(self)
                if not chan.handles and _channels.get(chan.name) is chan:
                    del _channels[chan.name]
        self._wake.set()

    @staticmethod
    def _detect_available_configs():
        with _channels_lock:
            names = list(_channels)
        return [{"interface": INTERFACE, "channel": name} for name in names]

    # -- delivery ------------------------------------------------------------------------
    def _put(self, frame: SharedFrame) -> None:
        self._queue.append(frame)
        if self._waiting:
            self._wake.set()

    def _wait(self, timeout: float | None) -> bool:
        """Wait until a frame arrives (True) or ``timeout`` passes (False)."""
        if timeout is not None and timeout <= 0:
            return False
        self._wake.clear()
        self._waiting = True
        try:
            if self._queue:  # arrived between the caller's check and the flag
                return True
            return self._wake.wait(timeout)
        finally:
            self._waiting = False


def channel_of(bus: can.BusABC) -> EmbeddedChannel | None:
    """The embedded channel of a handle (None for any other interface)."""
    return bus._chan if isinstance(bus, EmbeddedBus) else None
