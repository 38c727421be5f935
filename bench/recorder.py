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
a frame is written to the ASC log, then kept in a short pending chunk that goes, once full, to
the BLF writer (``bus.blf.part`` during the run, renamed when closed), to the MDF stream (asammdf's
own temporary file) and to the recorder's sinks (the run's metrics accumulator,
:mod:`bench.metric_stream`); at the end the last chunk goes too. So the log, the BLF and MF4 copies
and the metrics always hold the same frames.

Times: frames carry seconds from the log's start, from one clock (virtual time in lockstep, the
bus's own timestamps since the start in realtime: :class:`Recorder`), and every file's header
carries the absolute start, to the
millisecond: the run's real start time, or the ``log_epoch`` the caller pins. In lockstep the
frames are bit-identical between runs; with a pinned epoch the whole files are.
:func:`read_bus_log` reads a log back and says whether it is complete, and up to which time it
is good when it is not.
"""

from __future__ import annotations

import io
import re
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import can

from bench.mf4 import MF4_NAME
from bench.mf4_process import open_mf4_writer
from hil_common.contract import dbc_path
from hil_common.errors import OutputError
from hil_common.textfile import LOG_LIMIT_BYTES, read_bytes

LOG_NAME = "bus.asc"
BLF_NAME = "bus.blf"
PART = ".part"  #: the suffix of the BLF log while it is written
#: frames kept pending before they go to the BLF and MF4 writers and the sinks: a lockstep run's
#: chunks are large (fewer calls); a realtime run's small (the work spread thin over the loop)
CHUNK_LOCKSTEP, CHUNK_REALTIME = 4096, 32
END_MARKER = "End TriggerBlock"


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
    """python-can's ASC writer with the log's start in the header and frame times from that start."""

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
        sinks: callables handed every logged :class:`Frame`, in order (after it is in the log).
        fd: the bus carries CAN FD frames (the MF4 records are 64 bytes wide, else 8).
        mf4_process: write ``bus.mf4`` in a child process if asammdf is not loaded in this one
            (:func:`bench.mf4_process.open_mf4_writer`).
    """

    def __init__(self, run_dir: Path, *, lockstep: bool, log_epoch: datetime | None = None, sinks=(),
                 fd: bool = False, mf4_process: bool = False):
        self.path = Path(run_dir) / LOG_NAME
        self.frames = 0  #: frames logged
        self.sinks = list(sinks)
        self.notes: list[str] = []  #: trouble with a log copy (the ASC log is whole regardless)
        self.lockstep = lockstep
        self._pending: list[Frame] = []
        self._pending_msgs: list[can.Message] = []  #: the same frames as handed to the ASC writer
        self._chunk = CHUNK_LOCKSTEP if lockstep else CHUNK_REALTIME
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
                                    child=mf4_process)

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
        data = bytes(msg.data)
        extended, fd, brs = bool(msg.is_extended_id), bool(msg.is_fd), bool(msg.is_fd and msg.bitrate_switch)
        out = can.Message(timestamp=t, arbitration_id=msg.arbitration_id, data=data, is_extended_id=extended,
                          is_fd=fd, bitrate_switch=brs, is_rx=is_rx, channel=0)
        frame = Frame(t, msg.arbitration_id, data, is_rx, extended, fd, brs)
        with self._lock:
            if self._closed:
                self.late_frames += 1
                return
            if t < self._last_t:
                self.backward_steps += 1
                self.max_backward_s = max(self.max_backward_s, self._last_t - t)
            self._last_t = t
            try:
                self._writer.on_message_received(out)
                self.frames += 1
                self._pending.append(frame)
                self._pending_msgs.append(out)
                if len(self._pending) >= self._chunk:
                    self._hand_on()
            except OSError as exc:
                raise OutputError(f"{self.path}: cannot write the bus log: {exc.strerror or exc}") from exc

    def _hand_on(self) -> None:
        """The pending frames to the BLF and MF4 writers and the sinks (under the lock)."""
        chunk, msgs, self._pending, self._pending_msgs = self._pending, self._pending_msgs, [], []
        if not chunk:
            return
        if self._blf is None:
            self._open_copies()
        for msg in msgs:  # the messages the ASC writer was handed: the same frames, the same times
            self._blf.on_message_received(msg)
        if self._mf4 is not None:
            try:
                self._mf4.add(chunk)
            except ValueError as exc:  # a frame longer than the records (CAN FD on a bus declared classic)
                self.notes.append(f"{MF4_NAME} not written: {exc}")
                self._mf4.close()
                self._mf4 = None
        self._last_frame_t = chunk[-1].t
        for sink in self.sinks:
            for f in chunk:
                sink(f)

    def _open_copies(self) -> None:
        self._blf_part = self.path.with_name(BLF_NAME + PART)
        blf = can.BLFWriter(str(self._blf_part))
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
                self._file.flush()
            except OSError as exc:
                raise OutputError(f"{self.path}: cannot write the bus log: {exc.strerror or exc}") from exc

    def close(self) -> None:
        """Close the ASC log (its end marker), hand on the last frames and finish the BLF and MF4 copies."""
        if self.start is None:
            self.start_clock()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.stop()
                self.written.append(self.path)
                self._hand_on()
                if self._blf is None:
                    self._open_copies()
                self._finish_blf()
                if self._mf4 is not None:
                    mf4, self._mf4 = self._mf4, None
                    saved = mf4.save(self.path.with_name(MF4_NAME), self.start)
                    if saved is not None:  # None: asammdf is missing in the writer's process (it warned)
                        self.written.append(saved)
            except OSError as exc:
                raise OutputError(f"{self.path.parent}: cannot finish the bus logs: {exc.strerror or exc}") from exc

    def _finish_blf(self) -> None:
        blf, self._blf = self._blf, None
        origin = self.start.timestamp()
        # the header's start and stop (written on close) are absolute times
        blf.start_timestamp, blf.stop_timestamp = origin, origin + self._last_frame_t
        blf.stop()
        path = self.path.with_name(BLF_NAME)
        self._blf_part.replace(path)
        self.written.append(path)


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
