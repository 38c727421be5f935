"""The bus log as ASAM MDF 4 (``bus.mf4``), the format asammdf and other MDF tools read.

The frames go into one CAN bus-logging channel group, ``CAN_DataFrame`` with the members
asammdf's ``extract_bus_logging`` and python-can's ``MF4Reader`` expect (BusChannel, ID, IDE,
DLC, DataLength, DataBytes, Dir, EDL, BRS, ESI), and the project's DBC is embedded as an
attachment. The log is written in chunks of numpy records (:class:`MF4Stream`, the recorder's, appends
each chunk while the run goes; asammdf keeps them in its temporary file): python-can's
``MF4Writer`` appends one record per frame and takes seconds for a demo run's 30,000 frames.

asammdf is an optional dependency (the ``mf4`` extra): without it no ``bus.mf4`` is written
and :func:`write_mf4` says so.
"""

from __future__ import annotations

import functools
import hashlib
import logging
from datetime import datetime
from pathlib import Path
from typing import Sequence

import numpy as np

log = logging.getLogger(__name__)

MF4_NAME = "bus.mf4"
BUS_CHANNEL = 1  #: the channel number the ASC and BLF logs give the bench's bus (python-can: channel 0 + 1)
MISSING = "asammdf is not installed (pip install 'clutch-hil-bench[mf4]')"


@functools.lru_cache(maxsize=None)  # numpy parses the field strings on every call (30% of a small chunk's records)
def record_dtype(data_bytes: int) -> np.dtype:
    """The ``CAN_DataFrame`` record of MDF 4 bus logging, ``data_bytes`` wide (8 for classic CAN)."""
    return np.dtype([
        ("CAN_DataFrame.BusChannel", "<u1"), ("CAN_DataFrame.ID", "<u4"), ("CAN_DataFrame.IDE", "<u1"),
        ("CAN_DataFrame.DLC", "<u1"), ("CAN_DataFrame.DataLength", "<u1"),
        ("CAN_DataFrame.DataBytes", f"({data_bytes},)u1"), ("CAN_DataFrame.Dir", "<u1"),
        ("CAN_DataFrame.EDL", "<u1"), ("CAN_DataFrame.BRS", "<u1"), ("CAN_DataFrame.ESI", "<u1"),
    ])


def frame_records(frames, width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps (s from the log's start) and ``CAN_DataFrame`` records of the recorder's frames.

    Args:
        frames: a :class:`bench.recorder.FrameChunk`, or a sequence of frames (``t``,
            ``arbitration_id``, ``data``, ``is_rx``, optionally ``is_extended``, ``is_fd``, ``bitrate_switch``).
        width: the records' data width (8 or 64 bytes); None: 8 unless a frame is longer.
    """
    from can.util import len2dlc

    from bench.recorder import BRS, EXTENDED, FD, RX, FrameChunk

    chunk = frames if isinstance(frames, FrameChunk) else FrameChunk.from_frames(frames)
    n = len(chunk)
    lengths = chunk.lengths
    if width is None:
        width = 8 if n == 0 or lengths.max() <= 8 else 64
    elif n and lengths.max() > width:
        raise ValueError(f"a frame of {int(lengths.max())} bytes in an MDF channel group of {width}-byte records")
    records = np.zeros(n, dtype=record_dtype(width))
    records["CAN_DataFrame.BusChannel"] = BUS_CHANNEL
    records["CAN_DataFrame.ID"] = chunk.arbitration_id
    records["CAN_DataFrame.DataLength"] = lengths
    records["CAN_DataFrame.DLC"] = lengths if width == 8 else [len2dlc(int(k)) for k in lengths]
    records["CAN_DataFrame.IDE"] = chunk.flag(EXTENDED)
    records["CAN_DataFrame.EDL"] = chunk.flag(FD) | (lengths > 8)
    records["CAN_DataFrame.BRS"] = chunk.flag(BRS)
    records["CAN_DataFrame.Dir"] = ~chunk.flag(RX)  # 0 Rx, 1 Tx
    records["CAN_DataFrame.DataBytes"] = chunk.payloads(width)
    timestamps = np.array(chunk.t, dtype=np.float64)
    return timestamps, records


class MF4Stream:
    """MDF 4 bus logging written in chunks while the run goes: asammdf keeps the appended samples
    in its own temporary file, so memory does not grow with the run; :meth:`save` writes ``bus.mf4``.

    Args:
        dbc: a catalogue to embed as an attachment (compressed, with its MD5).
        width: the records' data width: 8 (classic CAN) or 64 (CAN FD).
    """

    def __init__(self, dbc: Path | None = None, width: int = 8):
        from asammdf import MDF  # ImportError when the extra is missing: see :func:`open_mf4_stream`

        self._mdf = MDF(version="4.10")
        self._dbc = dbc
        self._width = width
        self._started = False
        self.frames = 0

    def add(self, frames) -> None:
        """Append ``frames`` (a :class:`bench.recorder.FrameChunk` or a sequence of frames, in time
        order, after those appended before)."""
        if not frames:
            return
        self.append_records(*frame_records(frames, width=self._width))

    def append_records(self, timestamps: np.ndarray, records: np.ndarray) -> None:
        """Append records made by :func:`frame_records` (in time order, after those appended before)."""
        if not self._started:
            self._started = True
            self._mdf.append(_signal(records, timestamps, self._dbc), comment="CAN bus logging")
        else:
            self._mdf.extend(0, [(timestamps, None), (records, None)])
        self.frames += len(records)

    def save(self, path: Path, start: datetime) -> Path:
        """Write the file (``start``: the absolute time of t = 0, the measurement start) and let go of the data."""
        try:
            if not self._started:
                timestamps, records = frame_records([], width=self._width)
                self._mdf.append(_signal(records, timestamps, self._dbc), comment="CAN bus logging")
            self._mdf.header.start_time = start
            self._mdf.save(path, overwrite=True, compression=2)  # transposed deflate: about 1/6 of the raw size
        finally:
            self.close()
        return Path(path)

    def close(self) -> None:
        """Drop what was appended (its temporary file)."""
        if self._mdf is not None:
            self._mdf.close()
            self._mdf = None


def open_mf4_stream(path: Path, dbc: Path | None = None, width: int = 8) -> MF4Stream | None:
    """An :class:`MF4Stream` for ``path``; None (and a warning) when asammdf is not installed."""
    try:
        return MF4Stream(dbc, width)
    except ImportError:
        log.warning("%s not written: %s", path, MISSING)
        return None


def _signal(records: np.ndarray, timestamps: np.ndarray, dbc: Path | None):
    from asammdf import Signal, Source
    from asammdf.blocks import v4_constants as v4c

    attachment = None
    if dbc is not None:
        data = Path(dbc).read_bytes()
        attachment = (data, Path(dbc).name, hashlib.md5(data).digest())
    source = Source(name="CAN", path="CAN", comment="clutch-hil-bench bus", source_type=v4c.SOURCE_BUS,
                    bus_type=v4c.BUS_TYPE_CAN)
    return Signal(name="CAN_DataFrame", samples=records, timestamps=timestamps, attachment=attachment, source=source,
                  comment="every frame the bench saw or sent")


def write_mf4(path: Path, frames: Sequence, start: datetime, dbc: Path | None = None) -> Path | None:
    """Write ``frames`` (``t`` in seconds from ``start``) as MDF 4 bus logging; None if asammdf is missing.

    Args:
        path: the file to write.
        frames: the recorder's frames (``t``, ``arbitration_id``, ``data``, ``is_rx``), in time order.
        start: the absolute time of t = 0 (timezone-aware), the file's measurement start.
        dbc: a catalogue to embed as an attachment (compressed, with its MD5).
    """
    stream = open_mf4_stream(path, dbc, width=8 if not frames or max(len(f.data) for f in frames) <= 8 else 64)
    if stream is None:
        return None
    stream.add(frames)
    return stream.save(path, start)
