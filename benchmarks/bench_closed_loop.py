"""The paper's benchmark (MODEL.md 8.1-8.3) on the full-order plant, offline: rms tracking error
for the four pipelines, T = 0.25/0.7/1.3 s and Ts = 0.2/2/5/10 ms, the headline pair, the
timings at T = 0.7 s, and the wall time per run.

Run: .venv/bin/python benchmarks/bench_closed_loop.py
"""

from __future__ import annotations

import time

from bench.offline import benchmark_shift
from plant_emulator.config import PlantConfig

PIPELINES = ("short-rigid", "long-rigid", "short-flexible", "long-flexible")
SHIFT_TIMES = (0.25, 0.7, 1.3)
SAMPLING = (0.2e-3, 2e-3, 5e-3, 10e-3)
PAPER_HEADLINE_MM = 0.55


def main() -> None:
    results, walls = {}, []
    for pipe in PIPELINES:
        cfg = PlantConfig.from_preset(pipe)
        for Ts in SAMPLING:
            for T in SHIFT_TIMES:
                t = time.perf_counter()
                results[pipe, Ts, T] = benchmark_shift(cfg, Ts, T)
                walls.append((time.perf_counter() - t, T))
    print("rms tracking error [mm] over [t0, t0+T] (max |e| in brackets), full-order plant, gains of MODEL.md 7.8")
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
    total = sum(w for w, _ in walls)
    simulated = sum(T + 0.2 for _, T in walls)
    print(f"\n{len(walls)} closed-loop runs in {total:.1f} s wall ({simulated / total:.1f} simulated s per wall s, "
          "recording every 0.1 ms)")


if __name__ == "__main__":
    main()
