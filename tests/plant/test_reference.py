"""Fixed-step plant against the solve_ivp reference on open-loop current profiles.

The profiles imitate the paper's Figs. 4 and 5 (docs/model.md 8.3): from rest (0.998 A) a
current step up that opens the clutch by several mm, then a step down that closes it.
Fig. 4 is short-rigid, Fig. 5 long-flexible.

Stated accuracy at h = 10 us (max abs error over the 0.6 s run, samples every 1 ms):
x <= 0.004 mm, p1 and p2 <= 0.006 MPa. Observed: about 0.0015 mm and 1-3 kPa.
"""

import numpy as np
import pytest

from plant_emulator.config import PlantConfig
from plant_emulator.plant import Plant
from plant_emulator.reference_ivp import simulate_reference

T_END = 0.6
SWITCH = (0.0, 0.05, 0.27)
CURRENT_UP, CURRENT_DOWN = 1.4, 0.65
T_EVAL = np.round(np.arange(0.0, T_END + 1e-9, 1e-3), 9)


def _currents(cfg):
    return (cfg.i_rest, CURRENT_UP, CURRENT_DOWN)


def _profile(cfg):
    cs = _currents(cfg)
    return lambda t: cs[int(np.searchsorted(SWITCH, t + 1e-9, side="right")) - 1]


@pytest.fixture(scope="module", params=["sr", "lf"])
def case(request):
    cfg = PlantConfig.from_preset(request.param)
    ref = simulate_reference(cfg, SWITCH, _currents(cfg), T_END, T_EVAL, rtol=1e-9, atol_scale=1e-9)
    return cfg, ref


def _errors(cfg, ref, h):
    plant = Plant(cfg.with_(h=h))
    r = plant.simulate(_profile(cfg), T_END, 1e-3)
    assert np.allclose(r.t, ref.t)
    return (np.abs(r.col("x") - ref.x).max(), np.abs(r.col("p1") - ref.p1).max(),
            np.abs(r.col("p2") - ref.p2).max())


def test_reference_run_is_a_real_stroke(case):
    cfg, ref = case
    assert ref.t[-1] == pytest.approx(T_END)
    assert 4e-3 < ref.x.max() < cfg.x_max       # opens by several mm ...
    assert ref.x[-1] < 0.3 * ref.x.max()         # ... and comes back
    assert 2.0e6 < ref.p2.max() < cfg.ps
    assert ref.n_events >= 4                     # stick/slip and valve-region restarts happened


def test_fixed_step_matches_reference(case):
    cfg, ref = case
    ex, e1, e2 = _errors(cfg, ref, 10e-6)
    assert ex < 0.004e-3
    assert e1 < 0.006e6
    assert e2 < 0.006e6


def test_step_size_study_converges(case):
    cfg, ref = case
    errs = [_errors(cfg, ref, h) for h in (10e-6, 5e-6, 2e-6)]
    for k in range(3):  # x, p1, p2
        e = [row[k] for row in errs]
        assert e[0] > e[1] > e[2]
        assert e[2] < 0.6 * e[0]
