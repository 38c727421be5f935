"""The per-cycle hot path (issue 10): CPU per plant cycle and ECU sample, and the lockstep demo's speed.

Run: ``.venv/bin/python benchmarks/bench_hot_path.py`` (also by ``make bench``). Every figure is
printed beside its floor, followed by where the time goes (cProfile's top entries).

* **Node cycles**, CPU time (``time.thread_time_ns``, so that other processes on a loaded machine
  do not count): the demo's closed loop on the embedded bus, three nodes hosted as in a lockstep
  run (the bench sends the shift requests), at a 1 ms and a 0.2 ms period. A plant cycle is what
  the plant does in one period: receive and check what arrived (the VALVE_COMMAND, E2E and all),
  advance the model over the period, encode, protect and send SENSOR_FRAME (and the truth frames
  when due). An ECU sample: receive and check the SENSOR_FRAME, the control law, encode, protect
  and send VALVE_COMMAND (and ECU_STATUS when due). The loop runs with the garbage collector
  frozen and disabled, as the realtime driver runs its nodes (``no_gc_pauses``). Floors: plant median <= 25 us and p99 <=
  60 us at both periods; ECU median <= 25 us. Beside them, the machine's own spread: one fixed
  piece of Python timed the same way (its p99 over its median is what the machine adds to any
  cycle's tail).
* **Lockstep demo** (``clutch-bench run demo --no-dashboard``, warm): the tick loop's speed in
  real-time multiples (floor 20x), judged on its CPU time (the loop never waits, so on a quiet
  machine its wall time is its CPU time; on a loaded one wall time adds the other processes'),
  its wall time beside it, its CPU per tick by part (each node, the recorder, the rest), the
  run's set-up and post-run work (logs, metrics, report, plots), and the whole command's wall and
  CPU time in a subprocess (floor 1.5 s wall) with the interpreter's start-up and the run
  command's imports (``clutch-bench run --help``) shown apart. Warm means numba's caches and the
  project's bytecode written (:mod:`tools.compile_bytecode`: where ``PYTHONDONTWRITEBYTECODE`` is
  set, as on this project's machines, no run writes it and each would compile the project again).
"""

from __future__ import annotations

import cProfile
import io
import os
import pstats
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import scenario as scenarios  # noqa: E402
from bench.bench_node import BenchNode  # noqa: E402
from bench.metrics import expected_periods  # noqa: E402
from bench.node_host import build_ecu_node, build_plant_node  # noqa: E402
from hil_common.bus import embedded_settings, open_bus  # noqa: E402
from hil_common.codec import Codec  # noqa: E402
from hil_common.embedded_bus import channel_of  # noqa: E402
from hil_common.realtime_gc import no_gc_pauses  # noqa: E402

PLANT_MEDIAN_US, PLANT_P99_US, ECU_MEDIAN_US = 25.0, 60.0, 25.0
DEMO_SPEED_X, DEMO_WALL_S = 20.0, 1.5
SIMULATED_S = 3.0  #: simulated time per node-cycle measurement (the demo's shifts fall within it)
PROFILE_LINES = 14


def _mark(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def _pct(values: list[int], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] / 1e3


class Loop:
    """The demo's closed loop at one period: bench, plant and ECU hosted on one embedded channel,
    stepped tick by tick in their phases (what the lockstep scheduler does), each node's cycle
    timed in CPU nanoseconds."""

    def __init__(self, period_s: float):
        overrides = {"plant": {"sensor_period": period_s}, "ecu": {"Ts": period_s}}
        self.scenario = sc = scenarios.load("demo", overrides)
        settings = embedded_settings()
        codec = Codec()
        self.plant = build_plant_node(open_bus(settings), sc, sc.lockstep_tick_s)
        self.ecu = build_ecu_node(open_bus(settings), sc)
        self.bench = BenchNode(open_bus(settings, receive_own_messages=True), sc, periods=expected_periods(sc, codec),
                               codec=codec)
        self.channel = channel_of(self.bench.bus)
        self.tick_ns = round(sc.lockstep_tick_s * 1e9)
        self.ecu_every = round(sc.Ts * 1e9) // self.tick_ns
        self.plant_ns: list[int] = []
        self.ecu_ns: list[int] = []
        self.bench_ns: list[int] = []
        self.ticks = 0

    def run(self, simulated_s: float, profile: cProfile.Profile | None = None) -> None:
        for node in (self.bench, self.plant, self.ecu):
            node.start(0)
        n = int(round(simulated_s * 1e9 / self.tick_ns))
        with no_gc_pauses():  # as the realtime driver runs its nodes: the collector out of the loop
            self._ticks(n, profile)
        self.ticks = n

    def _ticks(self, n: int, profile: cProfile.Profile | None) -> None:
        clock = time.thread_time_ns
        set_time = self.channel.set_time
        if profile is not None:
            profile.enable()
        for tick in range(n):
            now = tick * self.tick_ns
            set_time(now * 1e-9)
            t0 = clock()
            _drain(self.plant, now)
            self.plant.step(now)
            t1 = clock()
            _drain(self.bench, now)
            self.bench.step(now)
            t2 = clock()
            _drain(self.ecu, now)
            self.ecu.step(now)
            t3 = clock()
            self.plant_ns.append(t1 - t0)
            self.bench_ns.append(t2 - t1)
            if tick % self.ecu_every == 0:
                self.ecu_ns.append(t3 - t2)
        if profile is not None:
            profile.disable()

    def close(self) -> None:
        for node in (self.plant, self.ecu, self.bench):
            node.bus.shutdown()


def _warm(period_s: float) -> None:
    """Every path run once (numba's functions loaded from its cache, the first shift served)."""
    loop = Loop(period_s)
    loop.run(0.6)
    loop.close()


def _drain(node, now: int) -> None:
    bus, handle = node.bus, node.handle_frame
    while (msg := bus.recv(0)) is not None:
        handle(msg, now, now)


def clock_cost_ns(samples: int = 20001) -> float:
    """The median of two back-to-back ``thread_time_ns`` readings: what one timed interval holds
    of the clock itself (a system call on some machines: 1.6 us on a VM here)."""
    clock = time.thread_time_ns
    readings = [clock() for _ in range(samples)]
    return statistics.median(b - a for a, b in zip(readings, readings[1:]))


def fixed_work_spread(cost_ns: float, samples: int = 3000) -> tuple[float, float]:
    """The machine's own spread: (median, p99) in us of one fixed piece of Python (about a plant
    cycle's median), timed as the cycles are. A p99 far above its median is the machine's (a VM's
    exits, interrupts), not the code's: the same code, every time."""
    clock = time.thread_time_ns

    def work():
        s = 0
        for i in range(400):
            s += i * i
        return s

    for _ in range(500):
        work()
    values = []
    with no_gc_pauses():
        for _ in range(samples):
            t0 = clock()
            work()
            values.append(clock() - t0 - cost_ns)
    return _pct(values, 0.5), _pct(values, 0.99)


def node_cycles() -> bool:
    ok = True
    cost = clock_cost_ns()
    print(f"Node cycles, CPU per cycle (thread time), demo closed loop on the embedded bus, {SIMULATED_S:g} s "
          f"simulated per period (load average {_load()})")
    print(f"  (the CPU clock's own cost, {cost / 1e3:.2f} us a reading, is taken off every figure)")
    med, p99 = fixed_work_spread(cost)
    print(f"  (the machine's own spread, a fixed piece of Python timed the same way: median {med:.1f} us, "
          f"p99 {p99:.1f} us = {p99 / med:.2f}x its median)")
    print(f"  {'period':>7}  {'node':<6} {'median':>8} {'p99':>8} {'max':>8}   floor")
    for period in (1e-3, 2e-4):
        _warm(period)
        loop = Loop(period)
        loop.run(SIMULATED_S)
        loop.close()
        if loop.ecu.state.name in ("INIT", "FAULT") or loop.plant.rx_stats.rejected or loop.ecu.rx_stats.rejected:
            print(f"  the loop did not run clean: ECU {loop.ecu.state.name}, rejected plant "
                  f"{loop.plant.rx_stats.as_dict()} ecu {loop.ecu.rx_stats.as_dict()}")
            ok = False
        for name, values, floor in (("plant", loop.plant_ns, (PLANT_MEDIAN_US, PLANT_P99_US)),
                                    ("ecu", loop.ecu_ns, (ECU_MEDIAN_US, None)),
                                    ("bench", loop.bench_ns, None)):
            values = [v - cost for v in values]
            med, p99, top = _pct(values, 0.5), _pct(values, 0.99), max(values) / 1e3
            if floor is None:
                note = "(no floor: the bench's own node, per tick)"
            else:
                met = med <= floor[0] and (floor[1] is None or p99 <= floor[1])
                ok &= met
                note = f"median <= {floor[0]:g} us" + (f", p99 <= {floor[1]:g} us" if floor[1] else "") + \
                       f": {_mark(met)}"
            print(f"  {period * 1e3:5.1f}ms  {name:<6} {med:7.1f}u {p99:7.1f}u {top:7.1f}u   {note}")
    return ok


def node_profile() -> None:
    _warm(1e-3)
    loop = Loop(1e-3)
    profile = cProfile.Profile()
    loop.run(1.0, profile)
    loop.close()
    print(f"\nWhere the time of the nodes goes (1 ms loop, 1 s simulated, cProfile, top {PROFILE_LINES} by own "
          "time):")
    _print_profile(profile)


def _print_profile(profile: cProfile.Profile) -> None:
    out = io.StringIO()
    stats = pstats.Stats(profile, stream=out)
    stats.sort_stats("tottime").print_stats(PROFILE_LINES)
    lines = out.getvalue().splitlines()
    start = next(i for i, line in enumerate(lines) if line.lstrip().startswith("ncalls"))
    for line in lines[start:start + PROFILE_LINES + 1]:
        print("  " + line.replace(str(ROOT) + "/", "").replace(sys.prefix + "/", ""))


def demo_in_process(profile: cProfile.Profile | None = None) -> dict:
    """One lockstep demo run in this process: the tick loop's wall and CPU time, set-up and post-run."""
    from bench.orchestrator import Orchestrator, RunOptions

    scenario = scenarios.load("demo")
    with tempfile.TemporaryDirectory() as logs:
        t0 = time.perf_counter()
        orch = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=Path(logs)))
        finish, timed = orch._finish, {}

        def timed_finish(*args):
            start = time.perf_counter()
            try:
                return finish(*args)
            finally:
                timed["post"] = time.perf_counter() - start

        orch._finish = timed_finish
        driver_execute = None
        if profile is not None:
            from bench.drivers import LockstepDriver
            driver_execute = LockstepDriver.execute

            def profiled(self):
                profile.enable()
                try:
                    driver_execute(self)
                finally:
                    profile.disable()
            LockstepDriver.execute = profiled
        try:
            result = orch.run()
        finally:
            if driver_execute is not None:
                LockstepDriver.execute = driver_execute
        total = time.perf_counter() - t0
    loop = orch.driver.loop_figures
    return {"passed": result.passed, "status": result.status, "duration": scenario.duration, **loop,
            "post_s": timed["post"], "setup_s": total - timed["post"] - loop["wall_s"], "total_s": total}


def demo() -> bool:
    demo_in_process()  # warm: numba's cache, the OS's file cache
    runs = [demo_in_process() for _ in range(3)]
    best = min(runs, key=lambda r: r["cpu_s"])
    speed, speed_wall = best["duration"] / best["cpu_s"], best["duration"] / best["wall_s"]
    ok = speed >= DEMO_SPEED_X and all(r["passed"] for r in runs)
    print(f"\nLockstep demo on the embedded bus ({best['duration']:g} s simulated, {best['ticks']} ticks), "
          f"in-process, best of 3 warm runs (load average {_load()}):")
    print(f"  tick loop          {best['cpu_s']:.3f} s CPU = {speed:.1f}x real time "
          f"({best['cpu_s'] / best['ticks'] * 1e6:.0f} us per tick)   floor >= {DEMO_SPEED_X:g}x: {_mark(speed >= DEMO_SPEED_X)}")
    print(f"                     {best['wall_s']:.3f} s wall = {speed_wall:.1f}x (the loop never waits: wall is CPU "
          "plus the time other processes had the core)")
    print(f"  set-up             {best['setup_s']:.3f} s wall (scenario checks, nodes built, buses opened)")
    print(f"  post-run           {best['post_s']:.3f} s wall (logs closed, metrics, report, plots)")
    if not all(r["passed"] for r in runs):
        print(f"  a run did not pass: {[r['status'] for r in runs]}")
    shares = demo_shares(best["cpu_s"])
    print("  the tick loop's CPU per tick by taker (a run with a timer around each; the timers' own cost is in each figure):")
    for name, us in shares.items():
        print(f"    {name:<46} {us:6.1f} us")
    profile = cProfile.Profile()
    demo_in_process(profile)
    print(f"\nWhere the tick loop's time goes (cProfile, top {PROFILE_LINES} by own time):")
    _print_profile(profile)
    return ok


def demo_shares(untimed_cpu_s: float) -> dict[str, float]:
    """CPU per tick of each part of the lockstep demo's tick loop: the nodes' receive and step, the
    recorder (per frame, and its flushes, which write the ASC lines), and the rest (the scheduler,
    the bus's delivery), from a run with a timer around each part. The timers cost: the timed
    run's total is printed beside ``untimed_cpu_s``, the same loop without them, and a timed
    call's own cost (the clock and the wrapper, on a wrapped no-op) beside them.
    """
    import functools

    from bench.bench_node import BenchNode
    from bench.recorder import Recorder
    from plant_emulator.node import PlantNode
    from soft_ecu.node import EcuNode

    clock, spent, calls, saved = time.thread_time_ns, {}, {}, []

    def wrap(inner, key: str):
        @functools.wraps(inner)  # a node's handle_frame still counts as the original (what it passes over)
        def wrapper(*args, **kwargs):
            start = clock()
            try:
                return inner(*args, **kwargs)
            finally:
                spent[key] = spent.get(key, 0) + clock() - start
                calls[key] = calls.get(key, 0) + 1
        return wrapper

    def timed(cls, method: str, key: str) -> None:
        inner = getattr(cls, method)
        saved.append((cls, method, inner))
        setattr(cls, method, wrap(inner, key))

    noop = wrap(lambda *args: None, "noop")
    for _ in range(20000):
        noop(1, 2, 3)
    per_call = spent.pop("noop") / calls.pop("noop")
    for cls, name in ((PlantNode, "plant"), (EcuNode, "ECU"), (BenchNode, "bench node")):
        timed(cls, "handle_frame", f"{name}: receive and check")
        timed(cls, "step", f"{name}: step (its work, encode, send)")
    timed(Recorder, "on_message_received", "recorder: per frame (bench/recorder.py)")
    timed(Recorder, "flush", "recorder: flushes (ASC lines, to the kernel)")
    try:
        run = demo_in_process()
    finally:
        for cls, method, inner in saved:
            setattr(cls, method, inner)
    ticks = run["ticks"]
    out = {key: ns / ticks / 1e3 for key, ns in sorted(spent.items())}
    out["the rest (scheduler, bus)"] = run["cpu_s"] * 1e6 / ticks - sum(out.values())
    out["total of the timed run"] = run["cpu_s"] * 1e6 / ticks
    out["total of the run without timers"] = untimed_cpu_s * 1e6 / ticks
    out[f"(timed calls per tick: {sum(calls.values()) / ticks:.1f}, each costing about)"] = per_call / 1e3
    return out


def _load() -> str:
    try:
        return " ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def whole_command() -> bool:
    exe = Path(sys.executable).with_name("clutch-bench")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "bench.cli"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}

    def run(args, cwd) -> tuple[float, float]:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(cmd + args, cwd=cwd, env=env, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)

    # warm includes the project's bytecode: a first run writes it, unless PYTHONDONTWRITEBYTECODE is set
    subprocess.run([sys.executable, str(ROOT / "tools" / "compile_bytecode.py")], check=True, stdout=subprocess.DEVNULL)
    with tempfile.TemporaryDirectory() as cwd:
        run(["run", "demo", "--no-dashboard"], cwd)  # warm
        runs = [run(["run", "demo", "--no-dashboard"], cwd) for _ in range(3)]
        starts = [run(["run", "--help"], cwd) for _ in range(3)]
    wall, cpu = min(r[0] for r in runs), min(r[1] for r in runs)
    print(f"\nWhole command `clutch-bench run demo --no-dashboard`, warm, best of 3 (load average {_load()}): "
          f"{wall:.2f} s wall, {cpu:.2f} s CPU   floor <= {DEMO_WALL_S:g} s: {_mark(wall <= DEMO_WALL_S)} "
          f"(by CPU: {_mark(cpu <= DEMO_WALL_S)})")
    print(f"  of which interpreter start-up and the run command's imports (`clutch-bench run --help`): "
          f"{min(r[0] for r in starts):.2f} s wall, {min(r[1] for r in starts):.2f} s CPU")
    print(f"  (the project's bytecode written first by tools/compile_bytecode.py; PYTHONDONTWRITEBYTECODE is "
          f"{'set' if os.environ.get('PYTHONDONTWRITEBYTECODE') else 'not set'} here)")
    return wall <= DEMO_WALL_S


def main() -> None:
    results = {"node cycles": node_cycles()}
    node_profile()
    results["lockstep tick loop"] = demo()
    results["whole command (wall)"] = whole_command()
    print("\nFloors: " + ", ".join(f"{k} {_mark(v)}" for k, v in results.items()))


if __name__ == "__main__":
    main()
