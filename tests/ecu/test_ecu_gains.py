"""Design model (docs/model.md 3, 4.3) and gain rule (7.8), linear error model (7.6)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from soft_ecu.design_model import DesignModel, line_constants
from soft_ecu.gains import Gains, closed_loop_roots, design_gains

# docs/model.md 7.8: config -> {Ts: (w_x, kp, kx)}
GAIN_TABLE = {
    "lf": {2e-4: (51.2, 102.4, 8.91e5), 2e-3: (51.2, 102.4, 8.91e5), 5e-3: (51.2, 102.4, 8.91e5), 1e-2: (50, 100, 8.89e5)},
    "lr": {2e-4: (144.9, 289.7, 1.06e6), 2e-3: (144.9, 289.7, 1.06e6), 5e-3: (100, 200, 9.79e5), 1e-2: (50, 100, 8.89e5)},
    "sf": {2e-4: (221.9, 443.9, 1.20e6), 2e-3: (221.9, 443.9, 1.20e6), 5e-3: (100, 200, 9.79e5), 1e-2: (50, 100, 8.89e5)},
    "sr": {2e-4: (250, 500, 1.25e6), 2e-3: (250, 500, 1.25e6), 5e-3: (100, 200, 9.79e5), 1e-2: (50, 100, 8.89e5)},
}
CASES = [(c, ts, *v) for c, row in GAIN_TABLE.items() for ts, v in row.items()]


@pytest.mark.parametrize("config, Ts, w_x, kp, kx", CASES)
def test_gain_table_from_preset_numbers(config, Ts, w_x, kp, kx):
    g = design_gains(DesignModel.for_preset_numbers(config), Ts)
    assert g.w_x == pytest.approx(w_x, rel=5e-3)
    assert g.kp == pytest.approx(kp, rel=5e-3)
    assert g.kx == pytest.approx(kx, rel=5e-3)


@pytest.mark.parametrize("config, Ts, w_x, kp, kx", CASES)
def test_gain_table_from_plant_config(config, Ts, w_x, kp, kx):
    config_mod = pytest.importorskip("plant_emulator.config")
    design = DesignModel.from_plant_config(config_mod.PlantConfig.from_preset(config))
    assert design == DesignModel.for_preset_numbers(config)
    g = design_gains(design, Ts)
    assert (g.w_x, g.kp, g.kx) == pytest.approx((w_x, kp, kx), rel=5e-3)


def test_line_constants_match_model_tables():
    rl, w1 = line_constants(0.3, 600e6)
    assert rl == pytest.approx(5.484e8, rel=1e-3) and w1 == pytest.approx(4394, rel=1e-3)
    rl, w1 = line_constants(1.3, 75e6)
    assert rl == pytest.approx(2.376e9, rel=1e-3) and w1 == pytest.approx(358.5, rel=1e-3)


def test_design_model_derived_values():
    d = DesignModel()
    assert d.i_d == pytest.approx(0.926, abs=1e-3)
    assert d.i_f == pytest.approx(1.070, abs=1e-3)
    assert d.i_rest == pytest.approx(0.998, abs=1e-3)
    assert d.k_h0 == pytest.approx(1.598e6, rel=1e-3)
    assert d.f_bar(0.0) == pytest.approx(270.0) and d.f_bar(6.5e-3) == pytest.approx(1633.5)
    assert d.f_bar(-1e-3) == 270.0 and d.f_bar(20e-3) == pytest.approx(1458.0)
    slopes = [3.60e5, 3.24e5, 2.61e5, 1.98e5, 1.35e5, 7.2e4, 2.7e4, -1.8e4, -4.5e4, -5.4e4, -4.5e4, -2.7e4]
    for j, s in enumerate(slopes):
        assert d.df_bar((j + 0.5) * 1e-3) == pytest.approx(s)
    assert d.df_bar(0.0) == pytest.approx(3.6e5) and d.df_bar(12e-3) == pytest.approx(-2.7e4)
    assert d.df_bar(-1e-4) == 0.0
    smooth = d.with_(slope_smoothing=0.25e-3)
    assert smooth.df_bar(1e-3) == pytest.approx((3.6e5 + 3.24e5) / 2)
    assert smooth.df_bar(1.5e-3) == pytest.approx(3.24e5)


def test_from_plant_config_duck_typing_and_overrides():
    d0 = DesignModel.for_preset_numbers("sf")
    cfg = SimpleNamespace(
        m=d0.m, A=d0.A, b=d0.b, V0=d0.V0, beta=d0.beta, Cd=d0.Cd, rho0=d0.rho, k=d0.k, F0=d0.F0, Kf=d0.Kf,
        xvd=d0.xvd, xvf=d0.xvf, xv_max=d0.xv_max, Af_table=d0.Af_table, Ad_table=d0.Ad_table,
        f0_table=d0.f0_table, fc_table=d0.fc_table, Rl=d0.Rl, w1=d0.w1, Cl=d0.Cl, KB=d0.KB, extra="ignored")
    assert DesignModel.from_plant_config(cfg) == d0
    assert DesignModel.from_plant_config(cfg, Cd=0.7).Cd == 0.7
    del cfg.w1
    with pytest.raises(ValueError, match="`w1`"):
        DesignModel.from_plant_config(cfg)


def test_from_preset_uses_the_emulator_config():
    pytest.importorskip("plant_emulator.config")
    assert DesignModel.from_preset("long-flexible") == DesignModel.for_preset_numbers("lf")


@pytest.mark.parametrize("field, value", [
    ("m", 0.0), ("A", -1.0), ("beta", math.nan), ("b", -1.0), ("Rl", math.inf), ("w1", 0.0), ("xvf", 0.5e-3),
    ("Af_table", ((0.0, 1.0), (1.0,))), ("Ad_table", ((0.0, 1e-3), (0.0, 1e-6))),
    ("f0_table", ((0.0, 0.0), (1.0, 2.0))), ("i_max", 0.5),
])
def test_design_model_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field.split("_")[0]):
        DesignModel(**{field: value})


def test_gain_overrides_and_validation():
    d = DesignModel()
    g = design_gains(d, 2e-4, w_x=80.0)
    assert g.kp == 160.0 and g.kx == pytest.approx(80.0 * (d.k_h0 + d.b * 160.0) / 160.0)
    g = design_gains(d, 2e-4, w_x=80.0, kp=80.0, kx=1e6)
    assert (g.w_x, g.kp, g.kx) == (80.0, 80.0, 1e6)
    for bad in (0.0, -2e-4, math.nan, math.inf):
        with pytest.raises(ValueError, match="`Ts`"):
            design_gains(d, bad)
    with pytest.raises(ValueError, match="`kx`"):
        Gains(kx=-1.0, kp=1.0, w_x=1.0)


def test_characteristic_roots_match_model_check():
    d = DesignModel()
    g = Gains(kx=8.91e5, kp=102.4, w_x=51.2)
    r = closed_loop_roots(d, g, x=0.0, dfb=0.0)
    assert r[-1].real == pytest.approx(-54.2, rel=2e-3) and abs(r[-1].imag) < 1e-9
    assert r[0].real == pytest.approx(-1216, rel=2e-3) and abs(r[0].imag) == pytest.approx(866, rel=2e-3)
    r = closed_loop_roots(d, g, x=0.0)  # slope at x = 0: 3.6e5 N/m
    assert r[-1].real == pytest.approx(-44.3, rel=2e-3)
    assert r[0].real == pytest.approx(-1221, rel=2e-3) and abs(r[0].imag) == pytest.approx(1113, rel=2e-3)


@pytest.mark.parametrize("config", ["lf", "lr", "sf", "sr"])
@pytest.mark.parametrize("Ts", [2e-4, 2e-3, 5e-3, 1e-2])
def test_dominant_root_near_w_x(config, Ts):
    d = DesignModel.for_preset_numbers(config)
    g = design_gains(d, Ts)
    dominant = closed_loop_roots(d, g, x=0.0, dfb=0.0)[-1]
    # w_x = kx kp/(k_h + b kp) is the low-frequency approximation of the slowest root: the
    # root is real and faster than -w_x, by 6% (w_x = 50) up to 35% (w_x = 250 rad/s)
    assert abs(dominant.imag) < 1e-9
    assert g.w_x < -dominant.real < 1.36 * g.w_x
    assert np.all(closed_loop_roots(d, g, x=12e-3).real < 0)
    exact = design_gains(d, Ts, exact_root=True)
    assert exact.w_x == g.w_x and exact.kp == g.kp and exact.kx < g.kx
    assert closed_loop_roots(d, exact, x=0.0, dfb=0.0)[-1].real == pytest.approx(-g.w_x, rel=1e-9)
