"""The bus log: every frame the bench sees or sends, in Vector ASC through python-can's writer.

ASC is line-oriented text: the bench flushes it to the kernel after every tick (lockstep) or
every bench step (realtime), so a run killed by SIGKILL leaves every frame up to the last
flushed step on disk, readable by :class:`can.ASCReader`, CANoe/CANalyzer and asammdf. (A BLF
file keeps its frames in compressed containers and writes its header statistics on close; a
killed run leaves a container half written, which is why this bench logs ASC.)

In lockstep the frames carry virtual time, and the header date is the virtual epoch, so a
repeated run gives a bit-identical log. When the run ends (completed, failed or interrupted,
but not killed) the same frames are also written as ``bus.blf``.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import can

LOG_NAME = "bus.asc"
BLF_NAME = "bus.blf"
LOCKSTEP_EPOCH = datetime(2000, 1, 1, tzinfo=timezone.utc)


@dataclass(frozen=True)
class Frame:
    """A logged frame: time (s), id, payload, direction as the bench saw it."""

    t: float
    arbitration_id: int
    data: bytes
    is_rx: bool = True


class _ASCWriter(can.ASCWriter):
    """python-can's ASC writer with the header date pinned in lockstep (bit-identical logs)."""

    def __init__(self, file, *, header_date: datetime | None):
        super().__init__(file)
        if header_date is not None:  # rewrite the three header lines python-can just wrote
            self.file.seek(0)
            self.file.truncate()
            self.file.write(f"date {self._format_header_datetime(header_date)}\n")
            self.file.write("base hex  timestamps absolute\n")
            self.file.write("internal events logged\n")


class Recorder:
    """Keeps every frame in memory (for metrics) and writes it to the ASC log."""

    def __init__(self, run_dir: Path, *, lockstep: bool):
        self.path = Path(run_dir) / LOG_NAME
        self.frames: list[Frame] = []
        self.lockstep = lockstep
        date = LOCKSTEP_EPOCH.replace(tzinfo=None) if lockstep else None
        self._file = open(self.path, "w", encoding="ascii", newline="\n")
        self._writer = _ASCWriter(self._file, header_date=date)
        self._t0: float | None = None

    def record(self, msg: can.Message, t: float, is_rx: bool) -> None:
        """Log one frame at time ``t`` (virtual seconds in lockstep, the frame's timestamp in realtime)."""
        data = bytes(msg.data)
        self.frames.append(Frame(t, msg.arbitration_id, data, is_rx))
        out = can.Message(timestamp=t, arbitration_id=msg.arbitration_id, data=data, is_extended_id=False,
                          is_rx=is_rx, channel=0)
        self._writer.on_message_received(out)

    def flush(self) -> None:
        """Hand what is buffered to the kernel (survives SIGKILL of this process from here on)."""
        self._file.flush()

    def close(self) -> None:
        """Close the ASC log and write the same frames as BLF (for tools that prefer it)."""
        if self._file.closed:
            return
        self._writer.stop()
        with can.BLFWriter(str(self.path.with_name(BLF_NAME))) as blf:
            for f in self.frames:
                blf.on_message_received(can.Message(timestamp=f.t, arbitration_id=f.arbitration_id, data=f.data,
                                                    is_extended_id=False, is_rx=f.is_rx, channel=0))


def read_log(path: Path) -> list[Frame]:
    """Frames of an ASC bus log (also one cut short by a crash)."""
    frames = []
    for msg in can.ASCReader(str(path)):
        if msg.is_error_frame or msg.is_remote_frame:
            continue
        frames.append(Frame(msg.timestamp, msg.arbitration_id, bytes(msg.data), bool(msg.is_rx)))
    return frames
