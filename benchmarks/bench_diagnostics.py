"""Margins the soft ECU's diagnostics keep on fault-free runs, and their cost per sample.

For each fault-free lockstep run (the built-in scenarios and every pipeline at the fastest
shift, both controllers), the largest value each check saw against its threshold: a ratio
below 1 is a margin (no false detection); the sustained figures are the largest value held for
the check's whole debounce window. Then the cost of :meth:`Diagnostics.sample` per call.
Run: ``.venv/bin/python benchmarks/bench_diagnostics.py``.
"""

from __future__ import annotations

import collections
import tempfile
import time
from pathlib import Path

from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict, load
from hil_common.bus import embedded_settings
from soft_ecu import diagnostics as D
from soft_ecu.design_model import DesignModel


class _Peaks:
    """Wraps Diagnostics.sample to record what each check saw."""

    def __init__(self):
        self.peak = collections.defaultdict(lambda: -float("inf"))
        self._orig = D.Diagnostics.sample
        peaks = self

        def sample(diag, x, p2, ps, i, i_demand, p2_ref, controlling):
            w = getattr(diag, "_windows", None)
            if w is None:
                w = diag._windows = {k: collections.deque(maxlen=n) for k, n in
                                     (("spring", diag._n_plaus), ("tracking", diag._n_track),
                                      ("current", diag._n_current))}
            x_prev = diag.x_prev
            out = peaks._orig(diag, x, p2, ps, i, i_demand, p2_ref, controlling)
            p = peaks.peak
            p["x_max / POSITION_MAX"] = max(p["x_max / POSITION_MAX"], x / D.POSITION_MAX_M)
            p["x_min / POSITION_MIN"] = max(p["x_min / POSITION_MIN"], x / D.POSITION_MIN_M)
            p["(p2 - ps) / P2_ABOVE_PS"] = max(p["(p2 - ps) / P2_ABOVE_PS"], (p2 - ps) / D.P2_ABOVE_PS_PA)
            p["p2_min / P2_MIN"] = max(p["p2_min / P2_MIN"], p2 / D.P2_MIN_PA)
            p["ps / SUPPLY_HIGH"] = max(p["ps / SUPPLY_HIGH"], ps / D.SUPPLY_HIGH_PA)
            if i == i:
                p["i / CURRENT_MAX"] = max(p["i / CURRENT_MAX"], i / D.CURRENT_MAX_A)
            if x_prev == x_prev:
                p["|dx| / jump"] = max(p["|dx| / jump"], abs(x - x_prev) / diag._jump)
            if controlling:
                w["spring"].append(diag.residual(x, p2))
                if len(w["spring"]) == w["spring"].maxlen:
                    p["spring residual held / margin"] = max(p["spring residual held / margin"],
                                                             min(w["spring"]) / D.SPRING_MARGIN_N)
                w["tracking"].append(abs(p2 - p2_ref))
                if len(w["tracking"]) == w["tracking"].maxlen:
                    p["|p2 - p2*| held / TRACKING"] = max(p["|p2 - p2*| held / TRACKING"],
                                                          min(w["tracking"]) / D.TRACKING_PA)
                if i == i:
                    w["current"].append(abs(diag.current_error))
                    if len(w["current"]) == w["current"].maxlen:
                        p["|i - i*| held / CURRENT_ERROR"] = max(p["|i - i*| held / CURRENT_ERROR"],
                                                                 min(w["current"]) / D.CURRENT_ERROR_A)
            return out

        D.Diagnostics.sample = sample

    def restore(self):
        D.Diagnostics.sample = self._orig


def _runs():
    for name in ("demo", "paper-headline", "enhanced-headline"):
        yield name, load(name)
    for pipeline in ("short-rigid", "long-rigid", "short-flexible", "long-flexible"):
        for controller in ("paper", "enhanced"):
            for Ts in (0.001, 0.002):
                yield f"{pipeline} {controller} Ts={Ts:g} T=0.25", from_dict(
                    {"name": "margins", "lead_in": 0.05, "plant": {"pipeline": pipeline},
                     "ecu": {"Ts": Ts, "controller": controller},
                     "shift": [{"command": "full", "T": 0.25, "dwell": 0.1}, {"command": "open", "T": 0.25,
                                                                              "dwell": 0.1},
                               {"command": "close", "T": 0.25, "dwell": 0.1}]})


def margins() -> None:
    worst = collections.defaultdict(lambda: (-float("inf"), ""))
    with tempfile.TemporaryDirectory() as tmp:
        for label, scenario in _runs():
            peaks = _Peaks()
            try:
                result = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=Path(tmp))).run()
            finally:
                peaks.restore()
            top = max(peaks.peak.items(), key=lambda kv: kv[1])
            print(f"{label:40s} passed={result.passed!s:5s} worst: {top[0]} = {top[1]:.2f}", flush=True)
            for k, v in peaks.peak.items():
                if v > worst[k][0]:
                    worst[k] = (v, label)
    print("\nlargest ratio to its threshold over all runs (< 1: no false detection):")
    for k, (v, label) in sorted(worst.items()):
        print(f"  {k:34s} {v:6.2f}   ({label})")


def cost() -> None:
    diag = D.Diagnostics(DesignModel(), 0.002)
    n, best = 50_000, float("inf")
    for _ in range(7):
        t0 = time.perf_counter()
        for k in range(n):
            diag.sample(0.004 + 1e-7 * (k & 7), 2.2e6, 5e6, 1.3, 1.3, 2.2e6, True)
        best = min(best, (time.perf_counter() - t0) / n)
    print(f"\nDiagnostics.sample: {best * 1e6:.2f} us per call, best of 7 x {n} (every check runs, none trips)")


if __name__ == "__main__":
    margins()
    cost()
