"""Open a bus log of any format the field uses and say whether it is complete.

:func:`read_log` takes a Vector ASC (the bench's, CANoe's, CANalyzer's, python-can's), a BLF,
an ASAM MDF 4 bus log, a ``candump -L`` log (``.log``) or a PEAK TRC file, picked by its suffix
as :func:`can.LogReader` picks python-can's readers; :mod:`bench.log_formats` checks each
format for completeness. :func:`read_run_log` reads a run folder's own log (``bus.asc`` with the
recorder's strict line checks, :func:`bench.recorder.read_bus_log`; else ``bus.blf``, else
``bus.mf4``).

What comes out is a :class:`BusLog`: the data frames of the bench's bus as
:class:`bench.recorder.Frame` (seconds from the log's start), whether the log is whole and up to
when it is good, and every frame that cannot be used, counted by reason (error frames, remote
frames, frames of other channels, 29-bit ids the catalogue does not use); nothing is dropped
silently. Records that are not frames (an ASC's statistics and status lines, BLF markers, MDF
groups of other buses) are counted too.

Times. A lockstep run whose nodes the bench hosts stamps every frame with its tick's virtual time
(to the microsecond in the log): with the run's tick (:func:`on_ticks`) such a log's frames are put
back on their ticks exactly. A log of a lockstep run with node processes holds LOCKSTEP_SYNC frames; a capture of one made by another
tool (``candump -L`` during the run) has the wall-clock times of a run that did not follow the
wall clock. In lockstep every frame belongs to a tick: a node sends its frames after the sync
of its phase, the bench sends its own (requests, faults) just before the sync of the tick they
belong to. :func:`lockstep_times` gives every frame that tick's virtual time, which is what the
bench itself logs, so a capture gives the run's own figures. ``time_base="log"`` keeps the
log's times.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path

from bench import log_formats
from bench.recorder import BLF_NAME, LOG_NAME, Frame, read_bus_log
from hil_common.errors import ConfigError, must_be
from hil_common.textfile import LOG_LIMIT_BYTES, read_bytes

MF4_LOG = "bus.mf4"
#: The formats read, by suffix (python-can's :data:`can.io.player.MESSAGE_READERS` picks the same readers).
FORMATS = {".asc": "Vector ASC", ".blf": "Vector BLF", ".mf4": "ASAM MDF 4", ".log": "candump -L",
           ".trc": "PEAK TRC"}
RUN_LOGS = (LOG_NAME, BLF_NAME, MF4_LOG)  #: a run folder's logs, in the order report picks them
TIME_BASES = ("auto", "log")


@dataclass(frozen=True)
class BusLog:
    """A bus log read back: the usable frames, how whole the log is, and what could not be used."""

    path: Path
    format: str  #: e.g. "Vector ASC", "candump -L"
    frames: list[Frame]
    complete: bool
    good_until: float | None  #: time of the last good frame (None: no frame)
    problem: str | None  #: why the log is not complete
    start: datetime | None = None  #: the absolute time of t = 0, when the log says (UTC)
    channel: str | None = None  #: the log's channel the frames are from
    time_base: str = "log"  #: "log" (the log's own times) or "lockstep" (virtual time from the sync frames)
    not_used: dict = field(default_factory=dict)  #: frames not used, by reason
    events: dict = field(default_factory=dict)  #: records that are not frames, by kind

    def describe(self) -> str:
        """One line for a person: complete, or incomplete up to when and why."""
        if self.complete:
            return f"complete, {len(self.frames)} frames"
        until = "no good frame" if self.good_until is None else f"good up to t = {self.good_until:.6f} s"
        return f"incomplete: {self.problem}; {until} ({len(self.frames)} frames)"

    def as_dict(self) -> dict:
        """The ``log`` entry of metrics.json."""
        return {"path": str(self.path), "format": self.format, "complete": self.complete, "frames": len(self.frames),
                "good_until": self.good_until, "problem": self.problem,
                "start": self.start.isoformat() if self.start else None, "channel": self.channel,
                "time_base": self.time_base, "not_used": self.not_used, "events": self.events}


def read_run_log(run_dir: Path, *, time_base: str = "auto", codec=None, tick_s: float | None = None) -> BusLog:
    """The log of a run folder: ``bus.asc`` (checked line by line), else ``bus.blf``, else ``bus.mf4``.

    Args:
        tick_s: the lockstep tick of the run (None: not a lockstep run). A lockstep run whose
            nodes the bench hosted has no LOCKSTEP_SYNC frames: its frames are stamped with the
            virtual time of their tick, which the log keeps to the microsecond; with ``tick_s``
            they are put back on their ticks exactly as the bench computed them.

    Raises:
        ConfigError: the folder holds none of them.
    """
    run_dir = Path(run_dir)
    for name in RUN_LOGS:
        path = run_dir / name
        if path.exists():
            if name != LOG_NAME:
                return on_ticks(read_log(path, what=name, time_base=time_base, codec=codec), time_base, tick_s)
            reading = read_bus_log(path)
            own = BusLog(path, "Vector ASC, written by the bench", reading.frames, reading.complete, reading.good_until,
                         reading.problem, channel="1")
            return on_ticks(_timed(own, time_base, codec), time_base, tick_s)
    raise ConfigError(must_be(LOG_NAME, f"in the run folder (or {BLF_NAME} or {MF4_LOG})",
                              f"none in {str(run_dir)!r}", literal=True))


TICK_TOLERANCE_S = 0.6e-6  #: a log keeps times to the microsecond: a frame this close to a tick is on it


def on_ticks(bus_log: BusLog, time_base: str, tick_s: float | None) -> BusLog:
    """A lockstep log without sync frames (its nodes hosted by the bench) with every frame back on its
    tick; unchanged when any frame is off the tick grid (a capture in wall-clock time)."""
    if time_base == "log" or tick_s is None or bus_log.time_base == "lockstep" or not bus_log.frames:
        return bus_log
    tick_ns = round(tick_s * 1e9)
    ticks = [round(f.t * 1e9 / tick_ns) for f in bus_log.frames]
    if any(abs(f.t - k * tick_ns * 1e-9) > TICK_TOLERANCE_S for f, k in zip(bus_log.frames, ticks)):
        return bus_log
    frames = [replace(f, t=(k * tick_ns) * 1e-9) for f, k in zip(bus_log.frames, ticks)]  # as the bench computes it
    return replace(bus_log, frames=frames, time_base="lockstep", good_until=frames[-1].t)


def read_log(path: Path, *, what: str = "--log", channel: str | None = None, extended_ids: bool = False,
             time_base: str = "auto", codec=None) -> BusLog:
    """Read any bus log and say whether it is complete.

    Args:
        path: the log; its suffix names the format (:data:`FORMATS`).
        what: how the user named the file, for messages.
        channel: the log's channel that is the bench's bus (as the file names it: ``1`` in ASC,
            BLF, MF4 and TRC, ``vcan0`` in a candump log); None: the only channel with frames.
        extended_ids: the catalogue uses 29-bit ids (otherwise such frames are counted, not used).
        time_base: "auto" (virtual time when the log holds LOCKSTEP_SYNC frames) or "log".
        codec: the contract's codec (for the lockstep sync frames); default the project's.

    Raises:
        ConfigError: the file cannot be read at all, its suffix is no known format, or its frames
            are on several channels and ``channel`` does not say which (or names none of them).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        known = ", ".join(f"{s} ({name})" for s, name in FORMATS.items())
        raise ConfigError(must_be(what, f"a bus log: {known}", str(path)))
    if time_base not in TIME_BASES:
        raise ValueError(must_be("time_base", " or ".join(TIME_BASES), time_base))
    raw = read_bytes(path, what, limit_bytes=LOG_LIMIT_BYTES)
    if suffix == ".asc":
        parsed = log_formats.read_asc(raw)
    elif suffix == ".log":
        parsed = log_formats.read_candump(raw)
    elif suffix == ".trc":
        parsed = log_formats.read_trc(raw)
    elif suffix == ".blf":
        parsed = log_formats.read_blf(raw, path)
    else:
        parsed = log_formats.read_mf4(raw, path)
    frames, chosen, not_used = _usable(parsed.records, path, channel, extended_ids)
    bus_log = BusLog(path, FORMATS[suffix], frames, parsed.problem is None, frames[-1].t if frames else None,
                     parsed.problem, parsed.start, chosen, "log", not_used, dict(parsed.events))
    return _timed(bus_log, time_base, codec)


def _usable(records: list[log_formats.Record], path: Path, channel: str | None,
            extended_ids: bool) -> tuple[list[Frame], str | None, dict]:
    """The data frames of the bench's channel, and the others counted by reason."""
    channels = Counter(r.channel for r in records)
    if channel is None and len(channels) > 1:
        listed = ", ".join(f"{c} ({n} frames)" for c, n in sorted(channels.items(), key=lambda i: str(i[0])))
        raise ConfigError(f"{path} has frames on several channels: {listed}; say which is the bench's bus with "
                          "--log-channel")
    if channel is not None and channel not in channels:
        listed = ", ".join(sorted(str(c) for c in channels)) or "none"
        raise ConfigError(must_be("--log-channel", f"a channel of {path} ({listed})", channel))
    chosen = channel if channel is not None else next(iter(channels), None)
    counts: dict = {"error_frames": 0, "remote_frames": 0, "other_channels": Counter(), "extended_ids": Counter()}
    frames = []
    for r in records:
        if r.channel != chosen:
            counts["other_channels"][str(r.channel)] += 1
        elif r.kind == "error":
            counts["error_frames"] += 1
        elif r.kind == "remote":
            counts["remote_frames"] += 1
        elif r.msg.is_extended_id and not extended_ids:
            counts["extended_ids"][f"0x{r.msg.arbitration_id:08x}"] += 1
        else:
            frames.append(Frame(r.t, r.msg.arbitration_id, bytes(r.msg.data), bool(r.msg.is_rx),
                                bool(r.msg.is_extended_id), bool(r.msg.is_fd), bool(r.msg.bitrate_switch)))
    counts["other_channels"] = dict(counts["other_channels"])
    counts["extended_ids"] = dict(counts["extended_ids"])
    return frames, chosen, counts


def _timed(bus_log: BusLog, time_base: str, codec) -> BusLog:
    if time_base == "log":
        return bus_log
    timed = lockstep_times(bus_log.frames, codec)
    if timed is None:
        return bus_log
    return replace(bus_log, frames=timed, time_base="lockstep", good_until=timed[-1].t if timed else None)


def lockstep_times(frames: list[Frame], codec=None) -> list[Frame] | None:
    """``frames`` at the virtual time of the lockstep tick each belongs to; None without LOCKSTEP_SYNC frames.

    A frame the bench sends (its catalogue's sender BENCH) belongs to the next sync's tick (the
    bench sends a tick's requests before its sync); any other frame to the last sync's tick.

    Raises:
        ConfigError: the log holds more than one lockstep run (the tick goes back).
    """
    from hil_common.clock import SYNC_MESSAGE
    from hil_common.codec import Codec
    from hil_common.contract import BENCH

    codec = codec or Codec()
    sync = codec[SYNC_MESSAGE]
    bench_ids = {m.frame_id for m in codec.db.messages if BENCH in m.senders} - {sync.frame_id}
    ticks = []  #: (index of the sync frame, its virtual time)
    last_tick = -1
    for k, f in enumerate(frames):
        if f.arbitration_id != sync.frame_id or len(f.data) != sync.length:
            continue
        fields = sync.decode(f.data)
        tick = int(fields["SyncTick"])
        if tick < last_tick:
            raise ConfigError(f"the log holds more than one lockstep run: LOCKSTEP_SYNC goes back from tick {last_tick} "
                              f"to {tick} at frame {k + 1}; cut it to one run (or read it with --time log)")
        last_tick = tick
        ticks.append((k, tick * int(fields["TickPeriod"]) * 1000 * 1e-9))  # as the bench computes it (BenchNode)
    if not ticks:
        return None
    out, j, now = [], 0, 0.0
    for k, f in enumerate(frames):
        while j < len(ticks) and ticks[j][0] <= k:
            now = ticks[j][1]
            j += 1
        t = ticks[j][1] if f.arbitration_id in bench_ids and j < len(ticks) else now
        out.append(replace(f, t=t))
    return out
