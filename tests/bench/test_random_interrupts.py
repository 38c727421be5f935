"""Runs interrupted at random instants, lockstep and realtime, at least 50 times in all.

Three driver processes (``interrupt_driver.py``) call the CLI over and over; this test sends each
run SIGINT or SIGTERM at a random instant, from before the CLI has parsed its arguments to the
end of the run, and asserts that every run ends within a bound, that its logs read to their
ends with python-can's ASC and BLF readers, and that ``bus.asc``, ``bus.blf`` and metrics.json
hold the same frames. The total time is bounded (about a minute on a quiet two-core machine);
nothing is asserted about speed except the generous bound on ending after a signal.
"""

from __future__ import annotations

import json
import os
import queue
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

HERE = Path(__file__).parent
DRIVERS = 3
INTERRUPTS = 50  #: interrupted runs wanted in all, lockstep and realtime alternating in each driver
MAX_RUNS = 66  #: a signal that lands after its run ended interrupts nothing; so many tries at most
END_BOUND_S = 60.0  #: a signalled run must end (run folder written) within this
LATEST_S = 1.2  #: the latest instant after START a signal is sent (runs last longer than this)
# about 1.6 s of virtual time: lockstep paced at real time and realtime both outlast LATEST_S
SCENARIO = """
name = "interrupt-me"
lead_in = 0.05
[ecu]
Ts = 0.002
[thresholds]
rms_error = 5e-3
max_error = 10e-3
opening_time = 2.0
closing_time = 2.0
traction_interruption = 2.0
timeouts = 1000
e2e_errors = 1000
[[shift]]
command = "full"
T = 1.0
dwell = 0.25
"""


class _Driver:
    def __init__(self, logs: Path, scenario: Path, seed: int):
        env = {**os.environ, "CLUTCH_BENCH_SILENCE_LIMIT": "60"}  # the realtime watchdog must not decide here
        self.proc = subprocess.Popen([sys.executable, str(HERE / "interrupt_driver.py"), str(logs), str(scenario)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     text=True, env=env)
        self.lines: queue.Queue[str] = queue.Queue()
        self.rng = random.Random(seed)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            if line.startswith(("START ", "END ", "CHECK ")):
                self.lines.put(line.strip())
        self.lines.put("EOF")

    def expect(self, word: str, limit_s: float) -> tuple[str, float]:
        """The next protocol line, which must start with ``word``, and when it came."""
        line = self.lines.get(timeout=limit_s)
        assert line.startswith(word + " "), f"expected {word}, got {line!r}"
        return line, time.monotonic()

    def one_run(self) -> dict:
        self.expect("START", 120)
        time.sleep(self.rng.uniform(0.0, LATEST_S))
        sig = self.rng.choice((signal.SIGINT, signal.SIGTERM))
        sent = time.monotonic()
        self.proc.send_signal(sig)
        end, when = self.expect("END", END_BOUND_S)
        _, k, code, _ = end.split()
        check = json.loads(self.expect("CHECK", 120)[0].split(" ", 2)[2])
        self.proc.stdin.write("next\n")
        self.proc.stdin.flush()
        return {"run": int(k), "signal": int(sig), "exit": int(code), "ended_after_s": when - sent, **check}

    def close(self) -> None:
        try:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
            self.proc.wait(30)
        except (OSError, subprocess.TimeoutExpired):
            pass
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(10)


def test_runs_interrupted_at_random_instants_end_cleanly_with_agreeing_logs(tmp_path):
    scenario = tmp_path / "interrupt-me.toml"
    scenario.write_text(SCENARIO)
    drivers = [_Driver(tmp_path / f"logs{d}", scenario, seed=d) for d in range(DRIVERS)]
    results, errors, lock = [], [], threading.Lock()

    def enough() -> bool:
        with lock:
            return len(results) >= MAX_RUNS or sum(r["status"] == "interrupted" for r in results) >= INTERRUPTS

    def drive(driver: _Driver) -> None:
        try:
            while not enough():
                result = driver.one_run()
                with lock:
                    results.append(result)
        except BaseException as exc:  # reported on the test's thread
            errors.append(exc)

    started = time.monotonic()
    threads = [threading.Thread(target=drive, args=(d,)) for d in drivers]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(600)
    finally:
        for d in drivers:
            d.close()
    elapsed = time.monotonic() - started
    assert not errors, errors[0]
    interrupted = [r for r in results if r["status"] == "interrupted"]
    print(f"\n{len(results)} runs in {elapsed:.1f} s, {len(interrupted)} interrupted "
          f"({sum(r['run'] % 2 == 0 for r in interrupted)} lockstep, {sum(r['run'] % 2 for r in interrupted)} "
          f"realtime); longest end after a signal {max(r['ended_after_s'] for r in results):.2f} s")
    for r in results:
        if r["status"] == "not started":  # the signal came while the CLI was parsing: no run, no folder
            assert r["exit"] == 128 + r["signal"] and r["run_dirs"] == 0, r
            continue
        where = f"run {r['run']} ({r['run_dir']})"
        assert r["ended_after_s"] < END_BOUND_S, where
        assert r["asc_complete"], f"{where}: {r['asc_problem']}"  # read to its end marker
        assert r["asc_frames"] == r["blf_frames"] == r["metrics_frames"], where
        assert r["asc_equals_blf"], where  # frame for frame: time, id, payload
        if r["status"] == "interrupted":
            assert r["exit"] == 128 + r["signal"], where
        else:  # the signal came after the run had finished: it is judged as usual
            assert r["status"] == "completed" and r["exit"] in (0, 1), (where, r["status"], r["error"])
    assert len(interrupted) >= INTERRUPTS
    assert {r["run"] % 2 for r in interrupted} == {0, 1}  # both clocks were interrupted
