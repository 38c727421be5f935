"""Realtime runs that hold their deadlines (issue 10): ``demo --clock realtime`` N times beside a bare loop.

Each run is the demo on the embedded bus with every node on the one realtime loop (the
orchestrator, in this process, as ``clutch-bench run demo --clock realtime --no-dashboard`` does
it). Its pass count and every node's step lateness (start minus deadline), pooled over the runs to
the microsecond, are printed beside a **bare deadline loop** measured in the same benchmark
between the runs: sleep to an absolute 1 ms deadline, then nothing (the machine's own limit).
Both use the same bench-PC options: SCHED_FIFO and mlockall where permitted (as root), as
``--rt-priority`` and ``--mlockall`` give them.

Then the dashboard's cost: the same command through the CLI on an 80x24 pseudo-terminal, with the
live dashboard and with ``--no-dashboard``, alternately: overruns, worst lateness, and the 1 ms
messages' rates, per run, and the cost of the loop's progress task: with the dashboard one piece
of a snapshot a call (bench.dashboard.PIECES), its runs, and how many ran forced (without the
slack for them).

The machine is shared: the load while measuring is printed (load average, and the CPU time
other processes used, from /proc/stat minus this benchmark's own).

Floors (issue 10, quiet machine): 20 of 20 runs pass; each node's p99 lateness within 2x of the
bare loop's.

Run: .venv/bin/python benchmarks/bench_realtime.py [--runs 20] [--dashboard-runs 3]
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import pty
import resource
import struct
import subprocess
import sys
import tempfile
import termios
import time
from pathlib import Path

from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import load
from hil_common.bus import embedded_settings
from hil_common.clock import CycleTimes
from hil_common.realtime_gc import no_gc_pauses
from hil_common.realtime_os import RealtimeOptions, apply, restore

PERIOD_NS = 1_000_000
FLOOR_P99_RATIO = 2.0
REPO = Path(__file__).resolve().parents[1]
QUANTILES = (("p50", 0.5), ("p99", 0.99), ("p99.9", 0.999))


# -- the machine ------------------------------------------------------------------------------
class Load:
    """CPU used by everything but this benchmark (and its children) between start and stop."""

    def __init__(self):
        self.load_start = os.getloadavg()
        self._busy0, self._wall0, self._own0 = self._busy_s(), time.monotonic(), self._own_s()

    @staticmethod
    def _busy_s() -> float:
        fields = [int(x) for x in open("/proc/stat").readline().split()[1:]]
        idle = fields[3] + fields[4]  # idle + iowait
        return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")

    @staticmethod
    def _own_s() -> float:
        r = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
        return sum(x.ru_utime + x.ru_stime for x in r)

    def line(self) -> str:
        wall = time.monotonic() - self._wall0
        others = max(0.0, (self._busy_s() - self._busy0) - (self._own_s() - self._own0)) / wall
        end = os.getloadavg()
        return (f"load while measuring: other processes used {others:.2f} of {os.cpu_count()} cores on average "
                f"over {wall:.0f} s; 1-min load average {self.load_start[0]:.2f} at the start, {end[0]:.2f} "
                f"at the end (this benchmark included)")


def permitted_options(spin_us: float, want_fifo: bool, want_lock: bool, priority: int) -> tuple[RealtimeOptions, list]:
    """The requested bench-PC options that this system permits (the others dropped, with the reasons)."""
    wanted = RealtimeOptions(priority=priority if want_fifo else None, lock_memory=want_lock, spin_s=spin_us * 1e-6)
    applied = apply(wanted)
    restore(applied)
    notes = list(applied.notes)
    priority_ok = want_fifo and not any(n.startswith("--rt-priority") for n in notes)
    lock_ok = want_lock and not any(n.startswith("--mlockall") for n in notes)
    return RealtimeOptions(priority=priority if priority_ok else None, lock_memory=lock_ok,
                           spin_s=spin_us * 1e-6), notes


def describe(options: RealtimeOptions) -> str:
    parts = [f"SCHED_FIFO {options.priority}" if options.priority else "normal scheduling"]
    parts += ["mlockall"] if options.lock_memory else []
    parts += [f"spin {options.spin_s * 1e6:g} us"] if options.spin_s else []
    return ", ".join(parts)


# -- the bare loop ----------------------------------------------------------------------------
def bare_loop(seconds: float, options: RealtimeOptions, into: CycleTimes) -> None:
    """Sleep to absolute 1 ms deadlines for ``seconds`` (then spin the spin finish); record each lateness."""
    spin_ns = int(options.spin_s * 1e9)
    applied = apply(options)
    try:
        with no_gc_pauses():
            t0 = time.monotonic_ns()
            for k in range(1, int(seconds * 1e9 / PERIOD_NS) + 1):
                deadline = t0 + k * PERIOD_NS
                remaining = deadline - time.monotonic_ns()
                if remaining > spin_ns:
                    time.sleep((remaining - spin_ns) * 1e-9)
                while (now := time.monotonic_ns()) < deadline:
                    pass
                into.add(now - deadline)
    finally:
        restore(applied)


# -- the runs ---------------------------------------------------------------------------------
def pooled_into(pool: dict[str, CycleTimes], stats: dict) -> None:
    for name, s in stats.items():
        into = pool.setdefault(name, CycleTimes())
        into.counts = [a + b for a, b in zip(into.counts, s.lateness.counts)]
        into.blocks = [a + b for a, b in zip(into.blocks, s.lateness.blocks)]
        into.n += s.lateness.n
        into.total_ns += s.lateness.total_ns
        into.max_ns = max(into.max_ns, s.lateness.max_ns)


def one_run(options: RealtimeOptions, logs: Path) -> tuple[bool, dict, str]:
    """One realtime demo run in this process: (passed, per-node RealtimeStats, failed verdicts)."""
    orchestrator = Orchestrator(load("demo"), embedded_settings(),
                                RunOptions(clock="realtime", logs_dir=logs, realtime=options))
    result = orchestrator.run()
    failed = ", ".join(f"{v['name']} {v['value']}" for v in result.metrics.get("verdicts", []) if not v["passed"])
    return result.passed, orchestrator.driver.runner.all_stats(), failed or (result.error or "")


def us(ns) -> str:
    return "-" if ns is None else f"{ns / 1e3:.0f}"


def repeat(runs: int, options: RealtimeOptions, bare_s: float) -> None:
    load = Load()
    pool: dict[str, CycleTimes] = {}
    bare = CycleTimes()
    passed, overruns, failures = 0, {}, []
    with tempfile.TemporaryDirectory(prefix="bench-realtime-") as tmp:
        for i in range(runs):
            if i % 5 == 0:
                bare_loop(bare_s, options, bare)
            ok, stats, why = one_run(options, Path(tmp))
            passed += ok
            if not ok:
                failures.append(f"run {i + 1}: {why}")
            pooled_into(pool, stats)
            for name, s in stats.items():
                overruns.setdefault(name, []).append(s.overruns)
        bare_loop(bare_s, options, bare)
    print(f"demo --clock realtime, {runs} runs, every node on one loop; options: {describe(options)} "
          "(the bare loop the same)")
    print(load.line())
    verdict = "MET" if passed == runs else "NOT MET"
    print(f"pass: {passed}/{runs} (floor {runs}/{runs}): {verdict}")
    for line in failures:
        print(f"  {line}")
    print(f"\nstep lateness [us], pooled over the runs   {'count':>7} {'p50':>6} {'p99':>6} {'p99.9':>6} {'max':>7}"
          f"  {'overruns/run':>14}  p99 vs bare (floor <= {FLOOR_P99_RATIO:g}x)")
    bare_p99 = bare.quantile_ns(0.99)
    print(f"  {'bare 1 ms deadline loop':<40} {bare.n:7d} " + " ".join(f"{us(bare.quantile_ns(q)):>6}" for _, q in QUANTILES)
          + f" {us(bare.max_ns):>7}")
    for name, dist in pool.items():
        ratio = dist.quantile_ns(0.99) / max(bare_p99, 1)
        per_run = overruns[name]
        print(f"  {name:<40} {dist.n:7d} " + " ".join(f"{us(dist.quantile_ns(q)):>6}" for _, q in QUANTILES)
              + f" {us(dist.max_ns):>7}  {min(per_run):>4}..{max(per_run):<4} mean {sum(per_run) / len(per_run):<4.1f}"
              + f"  {ratio:4.2f}x {'MET' if ratio <= FLOOR_P99_RATIO else 'NOT MET'}")


# -- the dashboard's cost ---------------------------------------------------------------------
def cli_on_a_pty(argv: list[str]) -> int:
    """Run the CLI with its terminal an 80x24 pseudo-terminal (what it draws is read and dropped)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, cwd=REPO,
                            env={**os.environ, "TERM": "xterm"})
    os.close(slave)
    while True:
        try:
            if not os.read(master, 1 << 16):
                break
        except OSError:
            break
    os.close(master)
    return proc.wait()


def dashboard_cost(runs: int, options: RealtimeOptions) -> None:
    exe = Path(sys.executable).with_name("clutch-bench")
    rt = (["--rt-priority", str(options.priority)] if options.priority else []) + (
        ["--mlockall"] if options.lock_memory else []) + (["--spin-us", f"{options.spin_s * 1e6:g}"] if options.spin_s else [])
    load = Load()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-realtime-dash-") as tmp:
        for i in range(runs):
            for dash in (True, False):
                logs = Path(tmp) / f"{i}-{dash}"
                code = cli_on_a_pty([str(exe), "run", "demo", "--clock", "realtime", "--logs", str(logs), *rt,
                                     *([] if dash else ["--no-dashboard"])])
                metrics = json.loads(next(logs.glob("*/metrics.json")).read_text())
                rows.append((dash, code, metrics))
    print(f"\nthe dashboard's cost: `clutch-bench run demo --clock realtime` on an 80x24 terminal, {describe(options)}, "
          f"{runs} runs each way, alternately")
    print(load.line())
    print(f"  {'dashboard':<10} {'exit':>4} {'overruns B/P/E':>15} {'max late ms':>11} {'p99 late ms':>11} "
          f"{'1 ms msgs Hz (min)':>18} {'progress task us (mean/max)':>28} {'runs (forced)':>13}")
    for dash, code, m in rows:
        nodes = m["run"]["realtime"]["nodes"]
        over = "/".join(str(nodes[n]["overruns"]) for n in ("BENCH", "PLANT", "ECU") if n in nodes)
        late = max(s["max_lateness_s"] for s in nodes.values()) * 1e3
        p99 = max(s["lateness"]["p99_s"] for s in nodes.values()) * 1e3
        rates = [v["rate_hz"] for v in m["messages"].values() if v.get("period_s") == 0.001 and v.get("rate_hz")]
        task = m["run"]["realtime"].get("housekeeping", {}).get("progress", {})
        cost = (f"{task['cost_mean_s'] * 1e6:.0f}/{task['cost_max_s'] * 1e6:.0f}"
                if task.get("cost_mean_s") is not None else "-")
        runs = f"{task['runs']} ({task['forced']})" if "runs" in task else "-"
        print(f"  {'on' if dash else 'off':<10} {code:>4} {over:>15} {late:>11.2f} {p99:>11.2f} {min(rates):>18.1f} "
              f"{cost:>28} {runs:>13}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="realtime demo runs (default 20)")
    parser.add_argument("--dashboard-runs", type=int, default=3, help="runs with and without the dashboard "
                        "(each; default 3, 0: skip)")
    parser.add_argument("--bare-s", type=float, default=2.0, help="seconds of bare loop before every 5th run")
    parser.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority where permitted (default 50)")
    parser.add_argument("--no-fifo", action="store_true", help="normal scheduling for both loops")
    parser.add_argument("--no-mlockall", action="store_true", help="pageable memory for both loops")
    parser.add_argument("--spin-us", type=float, default=0.0, help="spin finish before each deadline (both loops)")
    args = parser.parse_args()
    if args.runs < 1 or args.dashboard_runs < 0:
        parser.error("--runs must be >= 1 and --dashboard-runs >= 0")
    options, notes = permitted_options(args.spin_us, not args.no_fifo, not args.no_mlockall, args.priority)
    for note in notes:
        print(f"not permitted here, left out of both loops: {note}")
    repeat(args.runs, options, args.bare_s)
    if args.dashboard_runs:
        dashboard_cost(args.dashboard_runs, options)


if __name__ == "__main__":
    main()
