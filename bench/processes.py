"""Node processes the bench starts on a shared bus, and how it tells a dead one from a slow one.

A node process is the same CLI a user runs (``clutch-bench plant`` / ``ecu``), given the run's
resolved scenario (``--scenario-json``) and bus configuration (``--bus-json``) whole, and the
bench's pid (``--bench-pid``: it exits by itself when the bench is gone, even after SIGKILL).
It prints READY once its node is built and every compiled path is warm, and SUMMARY (its
counts, as JSON) when it ends.

*Dead* is a process that exited, or one that is alive but has used no CPU for
``stall_timeout_s`` while the bench waits for it (a hang, or a frame lost on the bus). *Slow*
is a process that is alive and working (compiling, loaded machine): the bench waits for it, up
to a generous overall bound.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from hil_common.errors import NodeStartError, OutputError, RunInterrupted

POLL_S = 0.1


def cpu_seconds(pid: int) -> float | None:
    """CPU time (user + system) a process has used, from /proc; None where /proc cannot tell."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rfind(")") + 2:].split()  # after the command name, which may hold spaces
    try:
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (IndexError, ValueError, OSError):
        return None


class NodeProcess:
    """One node process: started, waited for, watched, stopped (every step bounded in time).

    Args:
        role: "plant" or "ecu".
        argv: the CLI arguments after ``clutch-bench ROLE``.
        log_path: where the process's stderr goes (``plant.log``, ``ecu.log``).
        stall_timeout_s: the longest it may be alive without using CPU while the bench waits.
    """

    def __init__(self, role: str, argv: list[str], log_path: Path, *, stall_timeout_s: float):
        self.role = role
        self.name = role.upper()
        self.log_path = log_path
        self.stall_timeout_s = stall_timeout_s
        self.summary: dict | None = None
        self._lines: list[str] = []
        self._ready = threading.Event()
        self._cpu = (None, time.monotonic())  #: (CPU seconds, when they last grew)
        try:
            self._log = open(log_path, "w")
        except OSError as exc:
            raise OutputError(f"{log_path}: cannot write the node's log: {exc.strerror or exc}") from exc
        # the console script's entry, not bench.cli: the node loads neither asammdf nor scipy (bench.lean_import)
        cmd = [sys.executable, "-m", "bench.entry", role, *argv, "--bench-pid", str(os.getpid())]
        try:
            self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._log, text=True,
                                         stdin=subprocess.DEVNULL)
        except OSError as exc:
            self._log.close()
            raise NodeStartError(f"{self.name}: cannot start its process: {exc}") from exc
        self._reader = threading.Thread(target=self._read, daemon=True, name=f"{self.name}-stdout")
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = line.strip()
            self._lines.append(line)
            if line == "READY":
                self._ready.set()
            elif line.startswith("SUMMARY "):
                try:
                    self.summary = json.loads(line[len("SUMMARY "):])
                except json.JSONDecodeError:
                    self.summary = {"unreadable": line}

    def wait_ready(self, limit_s: float, stop: threading.Event | None) -> None:
        """Wait until the process printed READY; a process that exits or stalls fails at once.

        Raises:
            NodeStartError: it exited, stalled, printed something else, or took longer than ``limit_s``.
            RunInterrupted: ``stop`` was set meanwhile.
        """
        since = time.monotonic()
        while not self._ready.wait(POLL_S):
            if stop is not None and stop.is_set():
                raise RunInterrupted(f"stopped while {self.name} was starting")
            reason = self.liveness(since)
            if reason is not None:
                raise NodeStartError(f"{self.name} did not start: its {reason}{self._last_words()}")
            if time.monotonic() - since > limit_s:
                raise NodeStartError(f"{self.name} did not print READY within {limit_s:g} s although alive; on a "
                                     "machine this slow raise CLUTCH_BENCH_READY_TIMEOUT" + self._last_words())

    def liveness(self, since: float) -> str | None:
        """None while the process is alive and not stalled since ``since``; else why it is dead."""
        code = self.proc.poll()
        if code is not None:
            return f"process exited with status {code} (see {self.log_path.name})"
        now = time.monotonic()
        cpu = cpu_seconds(self.proc.pid)
        last_cpu, grew_at = self._cpu
        if cpu is None:
            return None
        if last_cpu is None or cpu > last_cpu:
            self._cpu = (cpu, now)
            return None
        idle = now - max(grew_at, since)
        if idle > self.stall_timeout_s:
            return (f"process is alive but has used no CPU for {idle:.0f} s (hung, or a frame was lost); "
                    "CLUTCH_BENCH_STALL_TIMEOUT sets this bound")
        return None

    def _last_words(self) -> str:
        try:
            tail = self.log_path.read_text(errors="replace").strip().splitlines()[-1:]
        except OSError:
            tail = []
        return f"; last line of {self.log_path.name}: {tail[0]}" if tail else ""

    def stop(self, grace_s: float = 10.0) -> None:
        """Let the process end by itself (lockstep STOP), then SIGTERM, then SIGKILL; bounded."""
        for action in (None, self.proc.terminate, self.proc.kill):
            if action is not None and self.proc.poll() is None:
                action()
            try:
                self.proc.wait(grace_s if action is None else 5.0)
                break
            except subprocess.TimeoutExpired:
                continue
        self._reader.join(2.0)
        self._log.close()
