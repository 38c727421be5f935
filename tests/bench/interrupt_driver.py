"""Runs ``clutch-bench run`` again and again in one process, for the random-interrupt test.

The test sends SIGINT or SIGTERM to this process at random instants; each signal must end the
run that is going on at that moment. The signals are turned into the CLI's flag once for the
whole process (``signals_as_flag`` nests), so a signal landing between two runs is never an
exception either. Protocol, one line each way::

    driver -> test   START <k>                 the CLI is about to be called
    driver -> test   END <k> <exit status> <seconds in main()>
    driver -> test   CHECK <k> <json>          what the logs of run k say (see check_run_folder)
    test -> driver   next | quit

Usage: ``python interrupt_driver.py LOGS_DIR SCENARIO_FILE``; the clock alternates per run.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import can

from bench.cli import main
from log_readers import blf_relative
from bench.interrupts import signals_as_flag
from bench.recorder import read_bus_log


def check_run_folder(run_dir: Path) -> dict:
    """Read the run's logs to their ends with python-can's readers; do they agree frame for frame?"""
    asc = [(m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in can.ASCReader(str(run_dir / "bus.asc"))]
    blf_path = run_dir / "bus.blf"
    blf = [(m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in blf_relative(blf_path)] \
        if blf_path.is_file() else None
    metrics = json.loads((run_dir / "metrics.json").read_text())
    reading = read_bus_log(run_dir / "bus.asc")
    return {"run_dir": str(run_dir), "asc_frames": len(asc), "blf_frames": None if blf is None else len(blf),
            "metrics_frames": metrics["frames"], "asc_equals_blf": _same(asc, blf), "asc_complete": reading.complete,
            "asc_problem": reading.problem, "status": metrics["run"]["status"], "error": metrics["run"]["error"]}


def _same(asc: list, blf: list | None) -> bool:
    """Frame for frame: id, payload and direction equal, times equal to the ASC's microsecond."""
    return blf is not None and len(asc) == len(blf) and all(
        a[1:] == b[1:] and abs(a[0] - b[0]) <= 1e-6 for a, b in zip(asc, blf))


def main_loop(logs: Path, scenario: str) -> None:
    with signals_as_flag() as flag:
        k = 0
        while True:
            clock = ("lockstep", "realtime")[k % 2]
            before = set(logs.glob("*")) if logs.exists() else set()
            print(f"START {k}", flush=True)
            t0 = time.monotonic()
            argv = ["run", scenario, "--clock", clock, "--logs", str(logs), "--no-dashboard"]
            if clock == "lockstep":
                argv += ["--pace", "1"]
            code = main(argv)
            print(f"END {k} {code} {time.monotonic() - t0:.3f}", flush=True)
            new = sorted(set(logs.glob("*")) - before)
            print(f"CHECK {k} " + json.dumps(check_run_folder(new[0]) if len(new) == 1 else
                                                {"run_dirs": len(new), "status": "not started" if not new else "?"}),
                  flush=True)
            if sys.stdin.readline().strip() != "next":
                return
            time.sleep(0.05)  # a signal sent just before END has surely been relayed by now
            flag.clear()
            k += 1


if __name__ == "__main__":
    main_loop(Path(sys.argv[1]), sys.argv[2])
