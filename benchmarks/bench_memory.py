"""Memory and wall time of a lockstep run against its length (issue 10, "cost that does not grow").

Each length runs in a fresh interpreter (its peak RSS is its own): a scenario of repeated full
shifts filling that many simulated seconds, on the embedded bus, lockstep, no dashboard, with
every output of a run (ASC, BLF, MF4 logs, metrics, plots), after a discarded 1-s run that fills
numba's cache (a first run of a checkout compiles the kernels, which costs memory too). Printed
per length: frames, wall
time of the whole run (``Orchestrator.run``) and of its post-run part (closing the logs, the
figures, the report and plots), wall per simulated second, peak RSS (``ru_maxrss``) of the run's
process and of its plot worker, and the RSS before the run (imports). Floors: the longest run's peak within 100 MB of the shortest's, and
wall time linear in run length (per simulated second, the longest run within 1.5x of the
middle one's: the shortest carries the fixed costs).

    python benchmarks/bench_memory.py [--lengths 10,60,600]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PEAK_FLOOR_MB = 100.0
LINEAR_FLOOR = 1.5
SHIFT_T, DWELL = 0.6, 1.8  #: a full shift every 2.4 s or so (at most 255 shifts: 600 s)


def scenario_dict(seconds: float) -> dict:
    """Repeated full shifts filling about ``seconds`` of simulated time."""
    from bench.scenario import from_dict

    shifts, data = [], None
    while True:
        shifts.append({"command": "full", "T": SHIFT_T, "dwell": DWELL})
        data = {"name": f"soak-{seconds:g}s", "clock": "lockstep", "lead_in": 0.1, "ecu": {"Ts": 0.002},
                "plant": {"pipeline": "short-rigid"}, "shift": shifts}
        if from_dict(data).duration >= seconds:
            return data


def one(seconds: float) -> dict:
    """One run in this interpreter; its figures."""
    rss_start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    from bench import orchestrator as orchestrator_module
    from bench.orchestrator import Orchestrator, RunOptions
    from bench.scenario import from_dict
    from hil_common.bus import embedded_settings

    scenario = from_dict(scenario_dict(seconds))
    post = {}
    finish = orchestrator_module.Orchestrator._finish

    def timed_finish(self, *args):
        t = time.perf_counter()
        try:
            return finish(self, *args)
        finally:
            post["s"] = time.perf_counter() - t

    orchestrator_module.Orchestrator._finish = timed_finish
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as logs:
        orchestrator = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=Path(logs)))
        rss_ready = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        t = time.perf_counter()
        result = orchestrator.run()
        wall = time.perf_counter() - t
        sizes = {p.name: p.stat().st_size for p in result.run_dir.glob("bus.*")}
    return {"seconds": scenario.duration, "status": result.status, "passed": result.passed,
            "frames": result.metrics["frames"], "shifts": len(result.metrics["shifts"]), "wall_s": wall,
            "post_run_s": post.get("s"), "rss_start_mb": rss_start, "rss_ready_mb": rss_ready,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "worker_peak_mb": getattr(orchestrator.plotter, "peak_mb", None),
            "log_mb": {k: v / 1e6 for k, v in sizes.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", default="10,60,600", help="simulated seconds per run, comma-separated")
    parser.add_argument("--one", type=float, help=argparse.SUPPRESS)  # the child: one run, JSON out
    args = parser.parse_args()
    if args.one is not None:
        print(json.dumps(one(args.one)))
        return
    lengths = [float(x) for x in args.lengths.split(",")]
    # numba compiles the kernels once per checkout (its cache): a first run pays it in memory too
    warm = subprocess.run([sys.executable, __file__, "--one", "1"], capture_output=True, text=True)
    print(f"warm-up run (1 s, discarded): exit {warm.returncode}", flush=True)
    rows = []
    print(f"{'sim s':>7} {'shifts':>6} {'frames':>9} {'wall s':>8} {'post s':>7} {'wall/sim s':>10} "
          f"{'RSS ready':>9} {'peak MB':>8} {'worker MB':>9} {'asc MB':>7} {'status':>10}")
    for seconds in lengths:
        out = subprocess.run([sys.executable, __file__, "--one", str(seconds)], capture_output=True, text=True)
        if out.returncode != 0:
            print(f"{seconds:7g}: the run failed:\n{out.stderr[-2000:]}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(f"{r['seconds']:7.1f} {r['shifts']:6d} {r['frames']:9d} {r['wall_s']:8.2f} {r['post_run_s']:7.2f} "
              f"{r['wall_s'] / r['seconds']:10.4f} {r['rss_ready_mb']:9.1f} {r['peak_mb']:8.1f} {r['worker_peak_mb'] or float('nan'):9.1f} "
              f"{r['log_mb'].get('bus.asc', 0):7.1f} {r['status'] + ('' if r['passed'] else ' FAIL'):>10}", flush=True)
    if len(rows) < 2:
        return
    short, long_ = rows[0], rows[-1]
    growth = long_["peak_mb"] - short["peak_mb"]
    per_mb_s = growth / (long_["seconds"] - short["seconds"])
    print(f"\npeak RSS, {long_['seconds']:.0f} s run vs {short['seconds']:.0f} s run: {growth:+.1f} MB "
          f"({per_mb_s * 1e3:+.2f} kB per simulated second; before streaming about 5 MB per simulated second); "
          f"floor <= {PEAK_FLOOR_MB:g} MB: {'met' if growth <= PEAK_FLOOR_MB else 'NOT met'}")
    if len(rows) >= 3:
        middle = rows[-2]
        ratio = (long_["wall_s"] / long_["seconds"]) / (middle["wall_s"] / middle["seconds"])
        print(f"wall per simulated second, {long_['seconds']:.0f} s run / {middle['seconds']:.0f} s run: {ratio:.2f}x; "
              f"linear (floor <= {LINEAR_FLOOR:g}x): {'met' if ratio <= LINEAR_FLOOR else 'NOT met'}")


if __name__ == "__main__":
    main()
