"""The run's ``bus.mf4`` written by a child process, so that asammdf never loads in the run's own.

asammdf (with pandas) costs about half a second to import and its appends cost CPU on the run's
core. A ``run`` from the command line, which has not imported it (the CLI imports python-can
without it: :mod:`bench.lean_import`), and every realtime run (whose loop must not hold asammdf's
appends, about 0.4 ms a chunk) start ``python -m bench.mf4_process`` when the recorder opens: the
child imports asammdf on another core while the run sets up and goes. The recorder hands it
chunks of frames as it did :class:`bench.mf4.MF4Stream`: this side packs them into MDF records
(:func:`bench.mf4.frame_records`, numpy only) and a writer thread sends them down a pipe, so
the run never waits for the child; the child appends them to its own :class:`~bench.mf4.MF4Stream`
and writes ``bus.mf4`` when told to save. What the file holds is the same as in-process.

A child that ends without being told to save (the run was killed, or ended without logs) writes
nothing: like an in-process stream, a killed run leaves no ``bus.mf4``.

The CLI's ``run`` starts the child before its own imports (:mod:`bench.prestart`: the child's
imports then take the other core while this process's take one, instead of still running when a
short lockstep run ends); :meth:`MF4Process.start` takes that child when one is waiting, else
starts one.

Pipe protocol, child's stdin: messages of a 1-byte kind and a 4-byte little-endian length, then
the payload: ``O`` open, first (JSON: width, the DBC's path or null), ``C`` a chunk (count,
timestamps, records), ``S`` save (JSON: path, ISO start), ``Q`` quit without saving. The child
says ``{"ready": true}`` on stdout once it has imported asammdf
(``{"missing": ...}`` instead when asammdf is not installed) and answers ``S`` with one JSON line:
``{"path": ...}`` or ``{"error": ..., "errno": ...}``. A realtime run waits for the first line
before its t = 0 (:meth:`MF4Process.wait_ready`): the child's imports (seconds on a slow machine)
would otherwise share the cores with the run's first deadlines.
"""

from __future__ import annotations

if __name__ == "__main__":  # the child ignores Ctrl-C from its first import on: the run decides (it saves)
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)

import json
import logging
import queue
import select
import struct
import subprocess
import sys
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Sequence

import numpy as np

from bench import prestart
from bench.mf4 import MISSING, frame_records, record_dtype

log = logging.getLogger(__name__)

_HEAD = struct.Struct("<cI")
_READY = json.dumps({"ready": True})  #: the child's first line once asammdf is imported
SAVE_TIMEOUT_S = 120.0
READY_TIMEOUT_S = 30.0  #: the longest a realtime run waits for the child's imports
STOP_POLL_S = 0.05  #: how often that wait looks at the run's stop flag (Ctrl-C)


def open_mf4_writer(path: Path, dbc: Path | None = None, width: int = 8, *, child: bool = False):
    """The run's MF4 writer: a child process when ``child``, else in this process.

    Returns an object with :class:`bench.mf4.MF4Stream`'s ``add``, ``save`` and ``close``, or
    None (and a warning) when asammdf is not installed.
    """
    if not child:
        from bench.mf4 import open_mf4_stream

        return open_mf4_stream(path, dbc, width)
    return MF4Process.start(path, dbc, width)


class MF4Process:
    """:class:`bench.mf4.MF4Stream` in a child process (see the module docstring)."""

    def __init__(self, process: subprocess.Popen, path: Path, width: int):
        self._process = process
        self._path = path
        self._width = width
        self._outbox: queue.SimpleQueue = queue.SimpleQueue()
        self._send_error: OSError | None = None
        self._sender = threading.Thread(target=self._send_all, name="mf4-writer", daemon=True)
        self._sender.start()
        self.frames = 0
        self._save_requested = False
        self._ready: bool | None = None  #: the child has imported asammdf; None: not known yet
        self._early_lines: list[str] = []  #: what the child said before an answer was asked for

    @classmethod
    def start(cls, path: Path, dbc: Path | None, width: int) -> "MF4Process | None":
        """The writer of ``path``: the child the CLI started ahead (:mod:`bench.prestart`), else a new one."""
        process = prestart.take(prestart.MF4)
        if process is None:
            try:
                process = prestart.spawn(prestart.MF4)
            except OSError as exc:
                log.warning("%s not written: no process to write it (%s)", path, exc)
                return None
        writer = cls(process, Path(path), width)
        request = json.dumps({"width": width, "dbc": None if dbc is None else str(dbc)}).encode()
        writer._outbox.put(_HEAD.pack(b"O", len(request)) + request)
        return writer

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S, stop: threading.Event | None = None) -> bool:
        """Wait until the child has imported asammdf (or found it missing): True then; False when it
        has not within ``timeout_s`` or before ``stop`` was set (a later call waits again), or it ended first."""
        if self._ready is not None:
            return self._ready
        stdout = self._process.stdout
        end = time.monotonic() + timeout_s
        while not select.select([stdout], [], [], max(0.0, min(STOP_POLL_S, end - time.monotonic())))[0]:
            if time.monotonic() >= end or (stop is not None and stop.is_set()):
                return False
        line = stdout.readline().decode(errors="replace")
        self._ready = bool(line.strip())  # an empty read: the child ended without a word
        if self._ready:
            self._early_lines.append(line)
        return self._ready

    def add(self, frames: Sequence) -> None:
        """Append ``frames`` (in time order); raises ValueError for a frame wider than the records."""
        if not frames:
            return
        timestamps, records = frame_records(frames, width=self._width)
        payload = struct.pack("<I", len(frames)) + timestamps.tobytes() + records.tobytes()
        self._outbox.put(_HEAD.pack(b"C", len(payload)) + payload)
        self.frames += len(frames)

    def request_save(self, path: Path, start: datetime) -> None:
        """Tell the child to write the file once it has what was appended (:meth:`save` waits for it)."""
        if self._save_requested:
            return
        request = json.dumps({"path": str(path), "start": start.isoformat()}).encode()
        self._outbox.put(_HEAD.pack(b"S", len(request)) + request)
        self._outbox.put(None)
        self._save_requested = True

    def save(self, path: Path, start: datetime) -> Path | None:
        """Have the child write the file (unless :meth:`request_save` did) and wait for it; None when
        asammdf is missing there; raises OSError when the child could not write it (its reason)."""
        try:
            self.request_save(path, start)
            self._sender.join(SAVE_TIMEOUT_S)
            answer = self._answer()
        finally:
            self.close()
        if "path" in answer:
            return Path(answer["path"])
        if "missing" in answer:
            log.warning("%s not written: %s", path, answer["missing"])
            return None
        raise OSError(answer.get("errno") or 0, answer.get("error", "the MF4 process failed"))

    def _answer(self) -> dict:
        try:
            out, err = self._process.communicate(timeout=SAVE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
            return {"error": f"the MF4 process did not answer within {SAVE_TIMEOUT_S:g} s"}
        lines = [line for line in self._early_lines + out.decode(errors="replace").splitlines()
                 if line.strip() and line.strip() != _READY]
        if not lines:
            reason = self._send_error or err.decode(errors="replace").strip()[-500:] or f"exit {self._process.returncode}"
            return {"error": f"the MF4 process ended without an answer: {reason}"}
        return json.loads(lines[-1])

    def close(self) -> None:
        """Drop what was appended: the child ends without writing (a no-op after :meth:`save`)."""
        if self._sender.is_alive():
            self._outbox.put(_HEAD.pack(b"Q", 0))
            self._outbox.put(None)
            self._sender.join(5.0)
        if self._process.poll() is None:
            try:
                self._process.communicate(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()

    def _send_all(self) -> None:
        """The writer thread: every queued message down the pipe, then close it (None ends)."""
        pipe = self._process.stdin
        try:
            while (message := self._outbox.get()) is not None:
                pipe.write(message)
        except OSError as exc:  # the child is gone: its answer (or its absence) says why at save
            self._send_error = exc
            while self._outbox.get() is not None:
                pass
        finally:
            try:
                pipe.close()
            except OSError:
                pass
            self._process.stdin = None  # closed here: communicate() then only reads the answer


def serve() -> int:
    """The child: import asammdf, open the stream the first message asks for, append the chunks
    read from stdin, save when asked (see the module docstring)."""
    source = sys.stdin.buffer
    try:
        # what this child is for: the import, off the run's core, before it is asked
        from bench.lean_import import import_asammdf_without_pyarrow

        import_asammdf_without_pyarrow()
        from bench.mf4 import MF4Stream
    except ImportError:
        _reply({"missing": MISSING})
        return 0
    _say(_READY)
    head = source.read(_HEAD.size)
    if len(head) < _HEAD.size or _HEAD.unpack(head)[0] != b"O":
        return 0  # nobody took this child (or the run went away): nothing is written
    request = json.loads(source.read(_HEAD.unpack(head)[1]))
    width, dbc = request["width"], None if request["dbc"] is None else Path(request["dbc"])
    stream = MF4Stream(dbc, width)
    dtype = record_dtype(width)
    try:
        while True:
            head = source.read(_HEAD.size)
            if len(head) < _HEAD.size:
                return 0  # the run went away without saving: nothing is written
            kind, length = _HEAD.unpack(head)
            payload = source.read(length)
            if kind == b"C":
                n = struct.unpack_from("<I", payload)[0]
                timestamps = np.frombuffer(payload, np.float64, n, 4)
                records = np.frombuffer(payload, dtype, n, 4 + 8 * n)
                stream.append_records(timestamps, records)
            elif kind == b"S":
                request = json.loads(payload)
                try:
                    path = stream.save(Path(request["path"]), datetime.fromisoformat(request["start"]))
                except OSError as exc:
                    _reply({"error": str(exc), "errno": exc.errno})
                else:
                    _reply({"path": str(path)})
                return 0
            else:
                return 0
    finally:
        stream.close()


def _reply(answer: dict) -> None:
    _say(json.dumps(answer))


def _say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    from bench.entry import exit_without_teardown

    # Everything is written and closed (the answer, the file, asammdf's temporary file): the
    # interpreter's teardown, 0.1-0.4 s of freeing pandas' and asammdf's modules one by one, is
    # skipped. The run waits for this process to end (its pipes' end of file), not for its answer alone.
    exit_without_teardown(serve())
