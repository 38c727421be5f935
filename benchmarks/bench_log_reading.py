"""Cost of reading a demo run's log back in every format, and of ``report`` and ``export`` from it.

The frames are those of a lockstep ``demo`` run (about 30,000), written by the bench (ASC, BLF,
MF4) and by python-can's writers (candump ``-L`` form, TRC). Each figure is the best of a few
reads: checking the log for completeness and reading its frames with python-can
(:func:`bench.logs.read_log`), then python-can's own reader alone for comparison (what the
checks add), then a whole ``report --log`` and ``export --format csv|parquet``.

Run: .venv/bin/python benchmarks/bench_log_reading.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import can

from bench.export import export_signals
from bench.logs import read_log
from bench.orchestrator import Orchestrator, RunOptions
from bench.report import rebuild_report
from bench.scenario import load
from hil_common.bus import embedded_settings

REPEAT = 3


def _best(fn) -> float:
    best = float("inf")
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run = Orchestrator(load("demo"), embedded_settings(), RunOptions(logs_dir=tmp / "logs")).run()
        logs = [run.run_dir / name for name in ("bus.asc", "bus.blf", "bus.mf4")]
        messages = list(can.BLFReader(str(run.run_dir / "bus.blf")))
        for suffix in (".log", ".trc"):
            path = tmp / f"capture{suffix}"
            with can.Logger(str(path)) as writer:
                for m in messages:
                    writer.on_message_received(m)
            logs.append(path)
        frames = len(read_log(logs[0]).frames)
        print(f"demo run: {frames} frames")
        print(f"{'log':<14} {'size':>9} {'read_log':>9} {'python-can alone':>17} {'report --log':>13}")
        for path in logs:
            checked = _best(lambda: read_log(path))
            plain = _best(lambda: list(can.LogReader(str(path))))
            report = _best(lambda: rebuild_report(log=path, scenario=str(run.run_dir / "scenario.json"),
                                                  out=tmp / f"report-{path.name}"))
            print(f"{path.name:<14} {path.stat().st_size / 1e6:>7.2f}MB {checked:>8.2f}s {plain:>16.2f}s "
                  f"{report:>12.2f}s")
        source = read_log(run.run_dir / "bus.blf")
        for fmt in ("csv", "parquet"):
            out = tmp / fmt
            out.mkdir()
            print(f"export --format {fmt} (from bus.blf, decoding included): "
                  f"{_best(lambda: export_signals(source, out, fmt)):.2f} s")


if __name__ == "__main__":
    main()
