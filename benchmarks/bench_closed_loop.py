"""The paper's benchmark (docs/model.md 8.1-8.3) on the full-order plant, offline: rms tracking error for the
four pipelines, T = 0.25/0.7/1.3 s and Ts = 0.2/2/5/10 ms, the headline pair and the timings at T = 0.7 s,
computed by the batch closed loop (``bench.closed_loop``, one compiled call per shift); then the speed
figures beside their floors (issue 13): the batch loop against the per-sample loop, the 48-case grid on
the local cores, and the compiled controller's cost per sample as the ECU calls it (issue 10: 25 us).

Run: .venv/bin/python benchmarks/bench_closed_loop.py
"""

from __future__ import annotations

import os
import statistics
import time

from bench.closed_loop import batch_benchmark_shift
from bench.offline import benchmark_shift
from plant_emulator.config import PlantConfig
from soft_ecu.design_model import DesignModel
from soft_ecu.ecu_logic import ClutchEcu, ShiftCommand

PIPELINES = ("short-rigid", "long-rigid", "short-flexible", "long-flexible")
SHIFT_TIMES = (0.25, 0.7, 1.3)
SAMPLING = (0.2e-3, 2e-3, 5e-3, 10e-3)
PAPER_HEADLINE_MM = 0.55
FLOOR_X_REAL_TIME = 150.0
FLOOR_GRID_S = 0.5
ECU_BUDGET_US = 25.0


def grid_point(case):
    pipe, Ts, T = case
    return case, batch_benchmark_shift(PlantConfig.from_preset(pipe), Ts, T)


def grid_figures(case):
    """What a worker sends back: the indexes, not the 0.1 ms trace."""
    _, r = grid_point(case)
    return case, r.shifts[0], r.saturated_fraction, r.peaks


def print_tables(results) -> None:
    print("rms tracking error [mm] over [t0, t0+T] (max |e| in brackets), full-order plant, gains of docs/model.md 7.8")
    print(f"{'pipeline':<15} {'Ts [ms]':>7} " + " ".join(f"{'T=' + str(T) + ' s':>16}" for T in SHIFT_TIMES))
    for pipe in PIPELINES:
        for Ts in SAMPLING:
            cells = []
            for T in SHIFT_TIMES:
                s = results[pipe, Ts, T].shifts[0]
                cells.append(f"{s.rms_error * 1e3:7.3f} ({s.max_error * 1e3:5.2f})")
            print(f"{pipe:<15} {Ts * 1e3:7.1f} " + " ".join(f"{c:>16}" for c in cells))
    lf = results["long-flexible", 0.2e-3, 0.7].shifts[0].rms_error * 1e3
    sr = results["short-rigid", 10e-3, 0.7].shifts[0].rms_error * 1e3
    print(f"\nheadline (paper: both about {PAPER_HEADLINE_MM} mm): long-flexible Ts=0.2 ms {lf:.3f} mm "
          f"({(lf / PAPER_HEADLINE_MM - 1):+.0%}), short-rigid Ts=10 ms {sr:.3f} mm ({(sr / PAPER_HEADLINE_MM - 1):+.0%})")
    print("\ntimings at T = 0.7 s [s]: opening / closing / traction interruption; saturated fraction; peaks")
    for pipe in PIPELINES:
        for Ts in SAMPLING:
            r = results[pipe, Ts, 0.7]
            s = r.shifts[0]
            print(f"{pipe:<15} Ts={Ts * 1e3:4.1f} ms  t_open {s.opening_time:.3f}  t_close {s.closing_time:.3f}  "
                  f"t_TI {s.traction_interruption:.3f}  sat {r.saturated_fraction[0]:.3f}  "
                  f"p1max {r.peaks['p1'] / 1e6:.2f} MPa  p2max {r.peaks['p2'] / 1e6:.2f} MPa  imax {r.peaks['i']:.3f} A")
    print("\ntraction interruption at T = 0.25 s (target < 0.3 s):")
    for pipe in PIPELINES:
        cells = [f"Ts={Ts * 1e3:g} ms {results[pipe, Ts, 0.25].shifts[0].traction_interruption:.3f} s" for Ts in SAMPLING]
        print(f"  {pipe:<15} " + ", ".join(cells))


def best_of(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def floor_line(name: str, value: str, floor: str, ok: bool) -> None:
    print(f"  {name:<58} {value:>14}   floor {floor:<10} {'met' if ok else 'NOT MET'}")


def speed_figures(cases) -> None:
    cfg = PlantConfig.from_preset("short-rigid")
    simulated = 0.05 + 0.7 + 0.15
    batch = best_of(lambda: batch_benchmark_shift(cfg, 0.2e-3, 0.7), 7)
    batch_enhanced = best_of(lambda: batch_benchmark_shift(cfg, 0.2e-3, 0.7, controller="enhanced"), 7)
    per_sample = best_of(lambda: benchmark_shift(cfg, 0.2e-3, 0.7), 5)
    print("\nspeed (best of repeated runs; the machine is shared, so take the best as the machine's figure)")
    floor_line("batch closed loop, Ts = 0.2 ms, one core [x real time]", f"{simulated / batch:.0f}x",
               f">= {FLOOR_X_REAL_TIME:.0f}x", simulated / batch >= FLOOR_X_REAL_TIME)
    floor_line("batch closed loop, enhanced law, same shift [x real time]", f"{simulated / batch_enhanced:.0f}x",
               f">= {FLOOR_X_REAL_TIME:.0f}x", simulated / batch_enhanced >= FLOOR_X_REAL_TIME)
    print(f"  {'per-sample loop (Plant.advance + ClutchEcu.sample), same shift':<58} {simulated / per_sample:>13.1f}x"
          f"   batch / per-sample = {per_sample / batch:.1f}x")
    serial = best_of(lambda: [grid_point(c) for c in cases], 3)
    print(f"  {'48-case grid, batch loop, serial in this process [s]':<58} {serial:>14.3f}")
    grid_on_cores(cases)


def grid_on_cores(cases) -> None:
    import concurrent.futures as cf
    import multiprocessing

    from bench.sweep.executors import one_blas_thread

    one_blas_thread()
    workers = os.cpu_count() or 1
    with cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
        list(pool.map(grid_figures, cases[:workers]))  # workers forked after the kernels loaded, now started
        walls = []
        for _ in range(5):
            t = time.perf_counter()
            list(pool.map(grid_figures, cases, chunksize=4))
            walls.append(time.perf_counter() - t)
    best = min(walls)
    floor_line(f"48-case grid on {workers} cores, warm forked pool [s] (median {statistics.median(walls):.3f})",
               f"{best:.3f}", f"<= {FLOOR_GRID_S:g} s", best <= FLOOR_GRID_S)


def controller_cost() -> None:
    """Per sample, as the ECU node calls it during a shift, for each registered law (best of 5)."""
    for law in ("paper", "enhanced"):
        n, best_ecu, best_law = 4000, float("inf"), float("inf")
        for _ in range(5):
            ecu = ClutchEcu(DesignModel.for_preset_numbers("short-rigid"), 0.2e-3, controller=law)
            ecu.request(ShiftCommand.FULL_SHIFT, 0.7, 1)
            ecu.sample(0.0, 0.0, 4e5, 5e6)
            t = time.perf_counter()
            for k in range(1, n):
                ecu.sample(k * 0.2e-3, 2e-3, 1.2e6, 5e6)
            best_ecu = min(best_ecu, (time.perf_counter() - t) / (n - 1) * 1e6)
            c, rows = ecu.controller, ecu.shift.reference.xvaj
            t = time.perf_counter()
            for k in range(n):
                c.step_at(rows, k, 2e-3, 1.2e6, 5e6)
            best_law = min(best_law, (time.perf_counter() - t) / n * 1e6)
        floor_line(f"ClutchEcu.sample (state machine, reference, {law} law) [us]", f"{best_ecu:.2f}",
                   f"<= {ECU_BUDGET_US:g} us", best_ecu <= ECU_BUDGET_US)
        print(f"  {'  of which the compiled law, ClutchController.step_at [us]':<58} {best_law:>14.2f}")


def main() -> None:
    cases = [(p, Ts, T) for p in PIPELINES for Ts in SAMPLING for T in SHIFT_TIMES]
    results = dict(grid_point(c) for c in cases)
    print_tables(results)
    speed_figures(cases)
    controller_cost()


if __name__ == "__main__":
    main()
