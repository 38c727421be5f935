"""The bus log: every frame the bench sees or sends, in Vector ASC through python-can's writer.

ASC is line-oriented text: the bench flushes it to the kernel after every tick (lockstep) or
every 50 ms (realtime), so a run killed by SIGKILL leaves every frame up to the last flush on
disk, readable by :class:`can.ASCReader`, CANoe/CANalyzer and can-utils' ``asc2log``. When the
run ends (completed, failed or interrupted, but not killed) the log gets its end marker and the
same frames are also written as ``bus.blf`` (Vector BLF) and ``bus.mf4`` (ASAM MDF 4 bus
logging, with the DBC attached; needs asammdf, see :mod:`bench.mf4`); a killed run leaves
neither.

One lock guards the log: frames are written by the bench's thread and flushed by the realtime
watcher, and a text stream must not be used by two threads at once. Nothing grows with the run:
a frame's raw fields (time, identifier, flags, payload) are appended to the columns of a short
pending chunk (:class:`FrameChunk`); its ASC lines are written, in one pass, at every flush and
when the chunk is full, and the full chunk goes to the BLF writer (``bus.blf.part`` during the
run, renamed when closed), to the MDF stream (asammdf's own temporary file) and to the recorder's
sinks (the run's metrics accumulator, :mod:`bench.metric_stream`); at the end the last chunk goes
too. So the log, the BLF and MF4 copies and the metrics always hold the same frames. (Per frame,
python-can's writers and a ``can.Message`` for them cost about 10 us; the chunk's lines and BLF
objects are made in one pass, in the writers' own formats, byte for byte.)

Times: frames carry seconds from the log's start, from one clock (virtual time in lockstep, the
bus's own timestamps since the start in realtime: :class:`Recorder`), and every file's header
carries the absolute start, to the
millisecond: the run's real start time, or the ``log_epoch`` the caller pins. In lockstep the
frames are bit-identical between runs; with a pinned epoch the whole files are.
:func:`read_bus_log` reads a log back and says whether it is complete, and up to which time it
is good when it is not.
"""

from __future__ import annotations

import collections
import io
import logging
import re
import threading
import time
from array import array
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import can
import numpy as np
from can.io.blf import CAN_FD_MESSAGE, CAN_MESSAGE, CAN_MSG_EXT, EDL, TIME_ONE_NANS
from can.io.blf import BRS as BLF_BRS
from can.io.blf import DIR as BLF_DIR
from can.util import len2dlc

from bench.mf4 import MF4_NAME
from bench.mf4_process import READY_TIMEOUT_S, open_mf4_writer
from hil_common.contract import dbc_path
from hil_common.errors import OutputError
from hil_common.textfile import LOG_LIMIT_BYTES, read_bytes

log = logging.getLogger(__name__)

LOG_NAME = "bus.asc"
BLF_NAME = "bus.blf"
PART = ".part"  #: the suffix of the BLF log while it is written
#: frames kept pending before they go to the BLF and MF4 writers (and, in lockstep, to the sinks, as
#: one chunk). In realtime the sinks (the run's metrics, whose chunk form has numpy's fixed costs)
#: take each frame as it is logged instead, so that no chunk of that work lands on one deadline of
#: the nodes' loop; the copies' chunks are large there too (their fixed cost paid rarely).
CHUNK_LOCKSTEP, CHUNK_REALTIME = 4096, 64
#: realtime chunks that may wait for their copies (:meth:`Recorder.copy_step`); with more, a frame's
#: record hands them on itself: the memory stays bounded when nothing calls copy_step
PENDING_CHUNKS_MAX = 64
END_MARKER = "End TriggerBlock"
#: realtime: python-can's BLF options for containers compressed in the nodes' loop's slack (a piece of
#: :meth:`Recorder.copy_step`): a quarter of its default size, zlib's fastest level (a default 128 KiB
#: container took 4 ms to compress here, one of these 0.4-0.7 ms)
REALTIME_BLF = {"compression_level": 1, "max_container_size": 32 * 1024}
#: a frame's flags in a :class:`FrameChunk`
RX, EXTENDED, FD, BRS = 1, 2, 4, 8
CHANNEL = 0  #: the channel the logs give the bench's bus (python-can's writers write it as 1)


@dataclass(frozen=True)
class Frame:
    """A logged frame: time (s), id, payload, direction as the bench saw it, and its framing."""

    t: float
    arbitration_id: int
    data: bytes
    is_rx: bool = True
    is_extended: bool = False  #: 29-bit identifier
    is_fd: bool = False  #: CAN FD frame
    bitrate_switch: bool = False  #: CAN FD with bit rate switch

    @property
    def key(self) -> tuple[int, bool]:
        """(identifier, extended flag): what tells two messages apart on a bus."""
        return self.arbitration_id, self.is_extended


class FrameChunk:
    """Frames as columns: times (s), identifiers, flags (:data:`RX`, :data:`EXTENDED`, :data:`FD`,
    :data:`BRS`) and payloads, in log order (what the recorder hands its copies and sinks)."""

    __slots__ = ("t", "arbitration_id", "flags", "data", "_lengths", "_payloads")

    def __init__(self, t: np.ndarray, arbitration_id: np.ndarray, flags: np.ndarray, data: list[bytes]):
        self.t, self.arbitration_id, self.flags, self.data = t, arbitration_id, flags, data
        self._lengths = None
        self._payloads: dict[int, np.ndarray] = {}

    @classmethod
    def from_frames(cls, frames) -> "FrameChunk":
        """The chunk of :class:`Frame` objects (or anything with their fields)."""
        n = len(frames)
        flags = np.fromiter(((RX if f.is_rx else 0) | (EXTENDED if getattr(f, "is_extended", False) else 0)
                             | (FD if getattr(f, "is_fd", False) else 0)
                             | (BRS if getattr(f, "bitrate_switch", False) else 0) for f in frames), np.uint8, n)
        return cls(np.fromiter((f.t for f in frames), np.float64, n),
                   np.fromiter((f.arbitration_id for f in frames), np.uint32, n), flags,
                   [bytes(f.data) for f in frames])

    def __len__(self) -> int:
        return len(self.data)

    @property
    def lengths(self) -> np.ndarray:
        """Payload lengths (bytes)."""
        if self._lengths is None:
            self._lengths = np.fromiter(map(len, self.data), np.uint8, len(self.data))
        return self._lengths

    def flag(self, bit: int) -> np.ndarray:
        """Whether each frame has ``bit`` (one of the flags), as booleans."""
        return (self.flags & bit) != 0

    def payloads(self, width: int) -> np.ndarray:
        """The payloads as rows of ``width`` bytes (zero-padded, longer ones cut); made once per width."""
        rows = self._payloads.get(width)
        if rows is None:
            joined = b"".join([d[:width].ljust(width, b"\0") for d in self.data])
            rows = self._payloads[width] = np.frombuffer(joined, np.uint8).reshape(len(self.data), width)
        return rows

    def frames(self) -> list[Frame]:
        """The chunk as :class:`Frame` objects."""
        return [Frame(t, i, d, bool(f & RX), bool(f & EXTENDED), bool(f & FD), bool(f & BRS))
                for t, i, f, d in zip(self.t.tolist(), self.arbitration_id.tolist(), self.flags.tolist(), self.data)]


def asc_date(moment: datetime) -> str:
    """``moment`` as CANoe writes an ASC date in English: local time, 12-hour clock, milliseconds.

    python-can's own writer drops the milliseconds' leading zeros (".5" for 5 ms); can-utils'
    ``asc2log`` reads this form with its en_US locale (before can-utils 2024.x only "pm" dates).
    """
    local = moment.astimezone()
    return local.strftime(f"%a %b %d %I:%M:%S.{local.microsecond // 1000:03d} %p %Y").replace(" AM ", " am ").replace(
        " PM ", " pm ")


def _milliseconds(moment: datetime) -> datetime:
    """``moment`` (timezone-aware; naive means local) truncated to whole milliseconds, in UTC."""
    moment = moment.astimezone(timezone.utc)
    return moment.replace(microsecond=moment.microsecond // 1000 * 1000)


class _ASCWriter(can.ASCWriter):
    """python-can's ASC writer with the log's start in the header, frame times from that start, and
    a chunk of frames written at once (:meth:`write_frames`)."""

    def __init__(self, file):
        super().__init__(file)
        #: (id, flags, length) -> the frame line's text before and after the payload
        self._fixed_parts: dict[tuple[int, int, int], tuple[str, str]] = {}

    def write_header(self, start: datetime) -> None:
        self.file.seek(0)
        self.file.truncate()  # python-can wrote its own date (now) on construction
        self.file.write(f"date {asc_date(start)}\n")
        self.file.write("base hex  timestamps absolute\n")
        self.file.write("internal events logged\n")
        self.file.write(f"Begin Triggerblock {asc_date(start)}\n")
        self.header_written = True
        self.started = self.last_timestamp = 0.0  # frame times are already relative to the start
        self.log_event("Start of measurement", 0.0)

    def write_frames(self, t: list[float], arbitration_id: list[int], flags: list[int], data: list[bytes]) -> None:
        """Frame lines (times, identifiers, flags and payloads in log order) in one write: the
        lines python-can's ``on_message_received`` writes for these data frames on channel
        :data:`CHANNEL`, byte for byte; each message's fixed part is python-can's, formatted once."""
        lines, fixed_parts, event = [], self._fixed_parts, self.FORMAT_EVENT
        append, hexed, at = lines.append, b"".join(data).hex(" ").upper(), 0  # byte k at 3k
        last_t, stamp = None, ""
        for t_, i, f, d in zip(t, arbitration_id, flags, data):
            if t_ != last_t or not t_:  # the time's text once per instant (0.0 == -0.0 but prints apart)
                last_t, stamp = t_, event.format(timestamp=t_, message="")[:-1]
            n = len(d)
            fixed = fixed_parts.get((i, f, n))
            if fixed is None:
                fixed = fixed_parts[(i, f, n)] = self._fixed(i, f, n)
            end = at + 3 * n
            append(f"{stamp}{fixed[0]}{hexed[at:end - 1] if n else ''}{fixed[1]}")  # the payload's hex(" ").upper()
            at = end
        self.file.write("".join(lines))

    def _fixed(self, arbitration_id: int, flags: int, length: int) -> tuple[str, str]:
        """python-can's line of such a frame at time 0 without the time: the text before and after the payload."""
        msg = can.Message(timestamp=0.0, arbitration_id=arbitration_id, data=bytes(length),
                          is_extended_id=bool(flags & EXTENDED), is_fd=bool(flags & FD),
                          bitrate_switch=bool(flags & BRS), is_rx=bool(flags & RX), channel=CHANNEL, check=False)
        msg.data = _PayloadMark(length)
        file, self.file = self.file, io.StringIO()
        try:
            can.ASCWriter.on_message_received(self, msg)
            line = self.file.getvalue()
        finally:
            self.file = file
        stamp = self.FORMAT_EVENT.format(timestamp=0.0, message="")[:-1]
        assert line.startswith(stamp) and line.count(_PayloadMark.MARK) == 1, line
        before, after = line[len(stamp):].split(_PayloadMark.MARK)
        return before, after


class _PayloadMark(bytearray):
    """A payload of some length whose hex text is a mark: where python-can's line puts the data."""

    MARK = "\x00"

    def hex(self, *args) -> str:
        return self.MARK


class _BLFWriter(can.BLFWriter):
    """python-can's BLF writer fed a chunk at a time: the chunk's objects made in one numpy pass,
    byte for byte the ones its ``on_message_received`` makes (CAN_MESSAGE, CAN_FD_MESSAGE, channel
    :data:`CHANNEL` + 1, times in ns from ``start_timestamp``), then cut into its containers.

    With ``background``, the containers are cut, compressed and written by one worker thread (zlib
    and the writes release the GIL: about 1 us a frame off the caller's thread), a chunk at a time
    in order; the next chunk and :meth:`stop` wait for the one before (and raise its error)."""

    def __init__(self, file, background: bool = False, **options):
        super().__init__(file, **options)
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="blf") if background else None
        self._in_flight: Future | None = None

    def add_chunk(self, chunk: FrameChunk, cut: bool = True) -> None:
        """Add a chunk's objects; ``cut=False`` leaves the full containers to :meth:`cut` (a realtime
        run's housekeeping does the two apart: each fits the loop's slack, together they may not)."""
        fd = chunk.flag(FD)
        if not fd.any():
            blob = self._objects(chunk, _BLF_CLASSIC, CAN_MESSAGE, slice(None), 8).tobytes()
        elif fd.all():
            blob = self._objects(chunk, _BLF_FD, CAN_FD_MESSAGE, slice(None), 64).tobytes()
        else:  # both kinds: each kind in one pass, then the objects in log order
            rows = np.flatnonzero(~fd), np.flatnonzero(fd)
            classic = self._objects(chunk, _BLF_CLASSIC, CAN_MESSAGE, rows[0], 8)
            fds = self._objects(chunk, _BLF_FD, CAN_FD_MESSAGE, rows[1], 64)
            at = {}
            at.update((r, classic[k].tobytes()) for k, r in enumerate(rows[0].tolist()))
            at.update((r, fds[k].tobytes()) for k, r in enumerate(rows[1].tolist()))
            blob = b"".join(at[r] for r in range(len(chunk)))
        self.stop_timestamp = float(chunk.t[-1])
        if self._worker is None:
            self._add_objects(blob, len(chunk), cut)
        else:
            self._wait()
            self._in_flight = self._worker.submit(self._add_objects, blob, len(chunk), cut)

    def _add_objects(self, blob: bytes, count: int, cut: bool = True) -> None:
        self._buffer.append(blob)
        self._buffer_size += len(blob)
        self.object_count += count
        if cut:
            self.cut()

    @property
    def cut_due(self) -> bool:
        """A whole container is buffered (:meth:`cut` would write it)."""
        return self._buffer_size >= self.max_container_size

    def cut(self) -> None:
        """Compress and write every whole container buffered."""
        while self._buffer_size >= self.max_container_size:
            self._flush()  # python-can's own: one container of max_container_size, the rest kept

    def _wait(self) -> None:
        in_flight, self._in_flight = self._in_flight, None
        if in_flight is not None:
            in_flight.result()

    def stop(self) -> None:
        try:
            self._wait()
        finally:
            if self._worker is not None:
                self._worker.shutdown()
        super().stop()

    def _objects(self, chunk: FrameChunk, dtype: np.dtype, obj_type: int, rows, width: int) -> np.ndarray:
        t, ids, flags, lengths = chunk.t[rows], chunk.arbitration_id[rows], chunk.flags[rows], chunk.lengths[rows]
        out = np.zeros(lengths.size, dtype)
        out["signature"] = b"LOBJ"
        out["header_size"] = 32
        out["header_version"] = 1
        out["obj_size"] = dtype.itemsize
        out["obj_type"] = obj_type
        out["time_flags"] = TIME_ONE_NANS
        # python-can: int((timestamp - start_timestamp) * 1e9), at least 0
        out["timestamp"] = np.maximum(((t - self.start_timestamp) * 1e9).astype(np.int64), 0).astype(np.uint64)
        out["channel"] = CHANNEL + 1
        out["flags"] = np.where(flags & RX, 0, BLF_DIR)
        out["arbitration_id"] = ids | np.where(flags & EXTENDED, CAN_MSG_EXT, 0).astype(np.uint32)
        out["data"] = chunk.payloads(width)[rows]
        if obj_type == CAN_MESSAGE:
            out["dlc"] = lengths
        else:
            out["dlc"] = [len2dlc(int(n)) for n in lengths]
            out["fd_flags"] = EDL | np.where(flags & BRS, BLF_BRS, 0)
            out["valid_data_bytes"] = lengths
        return out


_BLF_HEADER = [("signature", "S4"), ("header_size", "<u2"), ("header_version", "<u2"), ("obj_size", "<u4"),
               ("obj_type", "<u4"), ("time_flags", "<u4"), ("client_index", "<u2"), ("object_version", "<u2"),
               ("timestamp", "<u8")]
#: python-can's CAN_MSG_STRUCT ("<HBBL8s") and CAN_FD_MSG_STRUCT ("<HBBLLBBB5x64s") behind the object header
_BLF_CLASSIC = np.dtype(_BLF_HEADER + [("channel", "<u2"), ("flags", "u1"), ("dlc", "u1"), ("arbitration_id", "<u4"),
                                       ("data", "u1", (8,))])
_BLF_FD = np.dtype(_BLF_HEADER + [("channel", "<u2"), ("flags", "u1"), ("dlc", "u1"), ("arbitration_id", "<u4"),
                                  ("frame_length", "<u4"), ("bit_count", "u1"), ("fd_flags", "u1"),
                                  ("valid_data_bytes", "u1"), ("reserved", "V5"), ("data", "u1", (64,))])


class Recorder(can.Listener):
    """The bus log as one python-can :class:`~can.Listener`: every frame the bench's handle hears.

    The bench's handle is opened with ``receive_own_messages``, so its own frames come back (as
    ``is_rx=False``, logged ``Tx``) in their place among everyone else's, and every frame carries
    the timestamp of one clock: the bus's (the embedded bus's channel clock, the kernel's on
    SocketCAN), from the log's start. In lockstep on a shared bus, whose timestamps are wall time,
    the run's virtual time is that clock instead (:meth:`use_clock`). A frame stamped before an
    earlier one (a clock stepped back) is logged in its place and counted (``backward_steps``).

    Args:
        run_dir: the run folder; the logs are ``bus.asc``, ``bus.blf`` and ``bus.mf4`` in it.
        lockstep: the run's frames carry virtual time (seconds from 0), not wall time.
        log_epoch: the absolute time written as the logs' start instead of the real start time
            (bit-identical files between runs); None: the real start time.
        sinks: callables handed every logged :class:`Frame`, in order (after it is in the log), or
            objects with ``add_chunk`` (the run's accumulator), handed each :class:`FrameChunk`.
        fd: the bus carries CAN FD frames (the MF4 records are 64 bytes wide, else 8).
        mf4_process: write ``bus.mf4`` in a child process (:mod:`bench.mf4_process`); a realtime
            run always does, so that its loop never waits for asammdf.
    """

    def __init__(self, run_dir: Path, *, lockstep: bool, log_epoch: datetime | None = None, sinks=(),
                 fd: bool = False, mf4_process: bool = False):
        self.path = Path(run_dir) / LOG_NAME
        self.frames = 0  #: frames logged
        self.sinks = list(sinks)
        calls = [_chunk_call(sink) for sink in self.sinks]
        #: lockstep, per sink: (its chunk call, or None) and (its Frame call, or None): :func:`_chunk_call`
        self._chunk_calls = calls if lockstep else []
        #: realtime: every sink takes each frame as it is logged (see :data:`CHUNK_REALTIME`)
        self._frame_calls = [] if lockstep else [frame_call for _, frame_call in calls]
        self.notes: list[str] = []  #: trouble with a log copy (the ASC log is whole regardless)
        self.lockstep = lockstep
        self._new_columns()
        self._in_asc = 0  #: pending frames whose lines are in the ASC log
        self._chunk = CHUNK_LOCKSTEP if lockstep else CHUNK_REALTIME
        #: realtime: chunks cut from the columns whose copies are still to be made, a piece per
        #: :meth:`copy_step` (the loop's housekeeping), never on a frame's way to the nodes
        self._pending: collections.deque[_PendingChunk] = collections.deque()
        self._fd = fd
        self._blf = None
        self._mf4 = None
        self._last_frame_t = 0.0
        self.late_frames = 0  #: frames offered after close (a node thread that outlived the run); not logged
        self.times_clamped = 0  #: frames stamped before time 0 (a clock stepped back), logged at 0
        self.backward_steps = 0  #: frames stamped before the frame logged before them
        self.max_backward_s = 0.0
        self.log_epoch = _milliseconds(log_epoch) if log_epoch is not None else None
        self.start: datetime | None = None  #: the logs' start (t = 0), set by start_clock
        self.origin = 0.0  #: the timestamp of t = 0 (seconds since 1970 in realtime, 0 in lockstep)
        self.written: list[Path] = []  #: the log files written so far
        self._clock = None
        self._last_t = 0.0
        self._lock = threading.Lock()
        self._closed = False
        try:
            self._file = open(self.path, "w", encoding="ascii", newline="\n")
            self._writer = _ASCWriter(self._file)
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write the bus log: {exc.strerror or exc}") from exc
        # the MF4 writer may be a child process that needs its start-up: it begins now, before the run
        self._mf4 = open_mf4_writer(self.path.with_name(MF4_NAME), dbc=Path(str(dbc_path())), width=64 if fd else 8,
                                    child=mf4_process or not lockstep)

    def start_clock(self) -> float:
        """Mark t = 0 of the log now; returns that instant in seconds since 1970 (the wall clock).

        The ASC header is written here with the log's start: the pinned ``log_epoch`` or now. In
        realtime, frame times count from the returned instant (the bus stamps wall time).
        """
        ms = time.time_ns() // 1_000_000
        now = datetime.fromtimestamp(ms // 1000, timezone.utc).replace(microsecond=ms % 1000 * 1000)
        with self._lock:
            self.start = self.log_epoch or now
            self.origin = 0.0 if self.lockstep else ms / 1000
            try:
                self._writer.write_header(self.start)
            except OSError as exc:
                raise OutputError(f"{self.path}: cannot write the bus log: {exc.strerror or exc}") from exc
        return ms / 1000

    def wait_for_mf4_writer(self, stop: threading.Event | None = None) -> None:
        """Wait (bounded) until a child process writing ``bus.mf4`` has its imports done: a realtime run
        calls this before its t = 0, so that the child's start-up does not share the cores with the
        run's first deadlines. A child slower than that is told in the log; the run goes on. ``stop``
        set (Ctrl-C) ends the wait at once."""
        wait_ready = getattr(self._mf4, "wait_ready", None)
        if wait_ready is not None and not wait_ready(stop=stop) and not (stop is not None and stop.is_set()):
            log.warning("%s: the process writing it was not ready within %g s; the run starts while it loads "
                        "asammdf", self.path.with_name(MF4_NAME), READY_TIMEOUT_S)

    def use_clock(self, clock) -> None:
        """Time every frame by ``clock()`` (seconds from the start) instead of its timestamp."""
        self._clock = clock

    def on_message_received(self, msg: can.Message) -> None:
        """python-can's listener call: log ``msg`` at its time (see the class docstring)."""
        t = self._clock() if self._clock is not None else msg.timestamp - self.origin
        self.record(msg, t, msg.is_rx)

    def stop(self) -> None:
        """python-can's listener end: the same as :meth:`close`."""
        self.close()

    def record(self, msg: can.Message, t: float, is_rx: bool) -> None:
        """Log one frame at time ``t`` (seconds from the log's start)."""
        if self.start is None:
            self.start_clock()
        if not t >= 0.0:  # ASC has no negative times (python-can's reader would skip the line)
            t = 0.0
            self.times_clamped += 1
        flags = (RX if is_rx else 0) | (EXTENDED if msg.is_extended_id else 0) | (
            (FD | BRS if msg.bitrate_switch else FD) if msg.is_fd else 0)
        data = bytes(msg.data)
        with self._lock:
            if self._closed:
                self.late_frames += 1
                return
            if t < self._last_t:
                self.backward_steps += 1
                self.max_backward_s = max(self.max_backward_s, self._last_t - t)
            self._last_t = t
            self._t.append(t)
            self._ids.append(msg.arbitration_id)
            self._flags.append(flags)
            self._data.append(data)
            self.frames += 1
            if self._frame_calls:  # realtime: the metrics take each frame now, not a chunk at once in the loop
                frame = Frame(t, msg.arbitration_id, data, is_rx, bool(flags & EXTENDED), bool(flags & FD),
                              bool(flags & BRS))
                for call in self._frame_calls:
                    call(frame)
            if len(self._data) >= self._chunk:
                if not self.lockstep and len(self._pending) < PENDING_CHUNKS_MAX:
                    self._cut()
                    return
                try:
                    self._hand_on()
                except OSError as exc:
                    raise OutputError(f"{self.path}: cannot write the bus log: {exc.strerror or exc}") from exc

    def _new_columns(self) -> None:
        self._t, self._ids, self._flags, self._data = array("d"), array("I"), array("B"), []

    def _cut(self) -> None:
        """The columns become a pending chunk (its ASC lines, BLF and MF4 copies to come); new columns."""
        self._pending.append(_PendingChunk(self._chunk_of_columns(), self._in_asc))
        self._new_columns()
        self._in_asc = 0

    def _chunk_of_columns(self) -> FrameChunk:
        return FrameChunk(np.frombuffer(self._t, np.float64), np.frombuffer(self._ids, np.uint32),
                          np.frombuffer(self._flags, np.uint8), self._data)

    def copies_pending(self) -> int:
        """Chunks cut whose copies are not made yet (realtime: :meth:`copy_step` makes them)."""
        return len(self._pending)

    def copy_step(self) -> None:
        """One piece of the oldest pending chunk's copies: its ASC lines (with every older line), its
        BLF objects, the BLF containers they filled, or its MF4 records. A realtime run's housekeeping
        calls this in the loop's slack: each piece costs a few hundred microseconds at most, the
        whole hand-on of a chunk up to 1.3 ms (measured), more than the slack before the ECU's sample."""
        with self._lock:
            if self._closed or not self._pending:
                return
            try:
                self._copy_piece(self._pending[0])
            except OSError as exc:
                raise OutputError(f"{self.path}: cannot write the bus log: {exc.strerror or exc}") from exc

    def _copy_piece(self, pending: "_PendingChunk") -> None:
        chunk = pending.chunk
        if pending.asc < len(chunk):
            self._write_pending_asc()
        elif pending.stage == _PendingChunk.BLF:
            if self._blf is None:
                self._open_copies()
            self._blf.add_chunk(chunk, cut=False)
            self._last_frame_t = float(chunk.t[-1])
            pending.stage = _PendingChunk.CUT if self._blf.cut_due else _PendingChunk.MF4
        elif pending.stage == _PendingChunk.CUT:
            self._blf.cut()
            pending.stage = _PendingChunk.MF4
        else:
            self._add_mf4(chunk)
            self._pass_to_sinks(chunk)
            self._pending.popleft()

    def _write_asc(self) -> None:
        """The ASC lines of the pending frames not written yet (under the lock): the pending chunks'
        first, then the columns'."""
        self._write_pending_asc()
        n = len(self._data)
        if n > self._in_asc:
            k = self._in_asc
            self._writer.write_frames(self._t[k:].tolist(), self._ids[k:].tolist(), self._flags[k:].tolist(),
                                      self._data[k:])
            self._in_asc = n

    def _write_pending_asc(self) -> None:
        for pending in self._pending:
            chunk, k = pending.chunk, pending.asc
            if k < len(chunk):
                self._writer.write_frames(chunk.t[k:].tolist(), chunk.arbitration_id[k:].tolist(),
                                          chunk.flags[k:].tolist(), chunk.data[k:])
                pending.asc = len(chunk)

    def _hand_on(self) -> None:
        """The pending frames to the ASC log (what is not there yet), the BLF and MF4 writers and the
        sinks (under the lock): the pending chunks' remaining pieces first, then the columns."""
        while self._pending:
            self._copy_piece(self._pending[0])
        if not self._data:
            return
        self._write_asc()
        chunk = self._chunk_of_columns()
        self._new_columns()  # the chunk keeps the old ones
        self._in_asc = 0
        if self._blf is None:
            self._open_copies()
        self._blf.add_chunk(chunk)
        self._add_mf4(chunk)
        self._last_frame_t = float(chunk.t[-1])
        self._pass_to_sinks(chunk)

    def _add_mf4(self, chunk: FrameChunk) -> None:
        if self._mf4 is not None:
            try:
                self._mf4.add(chunk)
            except ValueError as exc:  # a frame longer than the records (CAN FD on a bus declared classic)
                self.notes.append(f"{MF4_NAME} not written: {exc}")
                self._mf4.close()
                self._mf4 = None

    def _pass_to_sinks(self, chunk: FrameChunk) -> None:
        frames = None
        for chunk_call, frame_call in self._chunk_calls:
            if chunk_call is not None:
                chunk_call(chunk)
                continue
            if frames is None:
                frames = chunk.frames()
            for f in frames:
                frame_call(f)

    def _open_copies(self) -> None:
        self._blf_part = self.path.with_name(BLF_NAME + PART)
        blf = _BLFWriter(str(self._blf_part), background=self.lockstep, **({} if self.lockstep else REALTIME_BLF))
        # frame offsets from t = 0 exactly, as in the ASC log (python-can subtracts this; it would
        # otherwise take the first frame's time cut to milliseconds)
        blf.start_timestamp = 0.0
        self._blf = blf

    def flush(self) -> None:
        """Hand what is buffered to the kernel (survives SIGKILL of this process from here on)."""
        with self._lock:
            if self._closed:
                return
            try:
                self._write_asc()
                self._file.flush()
            except OSError as exc:
                raise OutputError(f"{self.path}: cannot write the bus log: {exc.strerror or exc}") from exc

    def close(self) -> None:
        """Close the ASC log (its end marker), hand on the last frames and finish the BLF and MF4 copies."""
        self.close_frames()
        self.close_copies()

    def close_frames(self) -> None:
        """Close the ASC log (its end marker), hand on the last frames and finish the BLF; a child
        writing the MF4 copy is told to save it. Every sink has had every frame from here on, while
        :meth:`close_copies` waits for the MF4 copy (a run draws its plots meanwhile)."""
        if self.start is None:
            self.start_clock()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._write_asc()
                self._writer.stop()
                self.written.append(self.path)
                self._hand_on()
                if self._blf is None:
                    self._open_copies()
                self._finish_blf()
                if self._mf4 is not None and hasattr(self._mf4, "request_save"):
                    self._mf4.request_save(self.path.with_name(MF4_NAME), self.start)
            except OSError as exc:
                raise OutputError(f"{self.path.parent}: cannot finish the bus logs: {exc.strerror or exc}") from exc

    def close_copies(self) -> None:
        """Wait for the MF4 copy to be written (:meth:`close_frames` first)."""
        if not self._closed:
            self.close_frames()
        with self._lock:
            mf4, self._mf4 = self._mf4, None
        if mf4 is not None:
            try:
                saved = mf4.save(self.path.with_name(MF4_NAME), self.start)
            except OSError as exc:
                raise OutputError(f"{self.path.parent}: cannot finish the bus logs: {exc.strerror or exc}") from exc
            if saved is not None:  # None: asammdf is missing in the writer's process (it warned)
                self.written.append(saved)

    def _finish_blf(self) -> None:
        blf, self._blf = self._blf, None
        origin = self.start.timestamp()
        # the header's start and stop (written on close) are absolute times
        blf.start_timestamp, blf.stop_timestamp = origin, origin + self._last_frame_t
        blf.stop()
        path = self.path.with_name(BLF_NAME)
        self._blf_part.replace(path)
        self.written.append(path)


class _PendingChunk:
    """A chunk cut in realtime and how far its copies are: ASC rows written, then the stage."""

    BLF, CUT, MF4 = range(3)
    __slots__ = ("chunk", "asc", "stage")

    def __init__(self, chunk: FrameChunk, asc: int):
        self.chunk, self.asc, self.stage = chunk, asc, self.BLF


def _chunk_call(sink):
    """How a sink takes frames: (its ``add_chunk``, its ``add``) for an object that takes chunks
    (the run's accumulator), else (None, the sink itself: a callable that takes one :class:`Frame`)."""
    chunk_call = getattr(sink, "add_chunk", None)
    if chunk_call is not None:
        return chunk_call, sink.add
    return None, sink


@dataclass(frozen=True)
class LogReading:
    """A bus log read back: its frames, and whether the log is whole."""

    frames: list[Frame]
    complete: bool  #: every line good and the end marker present
    good_until: float | None  #: time of the last good frame (None: no frame)
    problem: str | None  #: why the log is not complete

    def describe(self) -> str:
        """One line for a person: complete, or incomplete up to when and why."""
        if self.complete:
            return f"complete, {len(self.frames)} frames"
        until = "no good frame" if self.good_until is None else f"good up to t = {self.good_until:.6f} s"
        return f"incomplete: {self.problem}; {until} ({len(self.frames)} frames)"


_HEADER = (re.compile(r"date \S.*"), re.compile(r"base (hex|dec)\s+timestamps (absolute|relative)"),
           re.compile(r"(no )?internal events logged"))
_TRIGGER = re.compile(r"Begin Triggerblock( \S.*)?")
_START = re.compile(r"\s*\d+\.\d+ Start of measurement")
_FRAME = re.compile(r"\s*\d+\.\d{6} \d+\s+[0-9A-F]{1,8}x?\s+(Rx|Tx)\s+d ([0-9a-f])((?: [0-9A-F]{2})*) ?")  # python-can ends an empty frame with a space
#: a CAN FD frame as python-can's writer puts it: channel, direction, id, (no symbolic name), BRS, ESI,
#: DLC, data length, data, then message duration, length, flags, CRC and four bit-timing fields
_FD_FRAME = re.compile(r"\s*\d+\.\d{6} CANFD +\d+ (Rx|Tx)\s+[0-9A-F]{1,8}x?\s+[01] [01] [0-9a-f] +(\d+)"
                       r"((?: [0-9A-F]{2})*)(?: +[0-9A-F]+){8}")


def read_bus_log(path: Path) -> LogReading:
    """Read an ASC bus log the bench wrote, line by line, checking each line.

    The frames are those of the longest good beginning of the log, read by python-can's
    :class:`can.ASCReader`. A log is complete when every line is good and it ends with its end
    marker; a log cut short (a killed run), with a damaged line or with bytes that are not text
    is incomplete, and :attr:`LogReading.problem` says where.

    Raises:
        ConfigError: the file cannot be read at all (missing, a folder, unreadable).
    """
    raw = read_bytes(path, LOG_NAME, limit_bytes=LOG_LIMIT_BYTES)
    good, problem, complete = _good_lines(raw)
    text = "".join(line + "\n" for line in good)
    frames = []
    for msg in can.ASCReader(io.StringIO(text)):
        if msg.is_error_frame or msg.is_remote_frame:
            continue
        frames.append(Frame(msg.timestamp, msg.arbitration_id, bytes(msg.data), bool(msg.is_rx),
                            bool(msg.is_extended_id), bool(msg.is_fd), bool(msg.is_fd and msg.bitrate_switch)))
    expected = sum(1 for line in good if _FRAME.fullmatch(line) or _FD_FRAME.fullmatch(line))
    if len(frames) != expected:  # python-can read something else than our check did: say so, loudly
        raise RuntimeError(f"{path}: {expected} frame lines checked but python-can read {len(frames)}")
    return LogReading(frames, complete, frames[-1].t if frames else None, problem)


def _good_lines(raw: bytes) -> tuple[list[str], str | None, bool]:
    """The good lines at the start of a log, why the rest is not good, and whether the log is whole."""
    if not raw:
        return [], "the log is empty", False
    lines = raw.split(b"\n")
    cut_short = lines[-1] != b""  # the last line has no newline: the writer was stopped mid-line
    if not cut_short:
        lines = lines[:-1]
    good: list[str] = []
    for n, line in enumerate(lines, start=1):
        last = n == len(lines)
        if last and cut_short:
            return good, f"line {n} is cut short", False
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            return good, f"line {n} is not text", False
        if n <= len(_HEADER):
            if not _HEADER[n - 1].fullmatch(text):
                return good, f"line {n} is not the ASC header", False
        elif text == END_MARKER:
            if not last:
                return good, f"line {n + 1} follows the end marker", False
            return good, None, True
        elif not _line_ok(text, n):
            return good, f"line {n} is damaged", False
        good.append(text)
    return good, f"the log ends at line {len(lines)} without its end marker (the run was killed?)", False


def _line_ok(text: str, n: int) -> bool:
    if n == len(_HEADER) + 1 and _TRIGGER.fullmatch(text):
        return True
    if _START.fullmatch(text):
        return True
    match = _FRAME.fullmatch(text)
    if match is not None:
        return len(match.group(3)) // 3 == int(match.group(2), 16)
    match = _FD_FRAME.fullmatch(text)
    return match is not None and len(match.group(3)) // 3 == int(match.group(2))


def read_log(path: Path) -> list[Frame]:
    """Frames of an ASC bus log (of a log cut short by a crash: those before the cut)."""
    return read_bus_log(path).frames
