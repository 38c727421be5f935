"""PlantConfig: spec defaults, derived figures of docs/model.md 4.1, presets and validation."""

import math

import pytest

from plant_emulator.config import PIPELINE_PRESETS, PlantConfig

# docs/model.md 4.1: Z0, Dn, Rl, Cl, Il, w1 per preset (4 significant figures, Il 3).
TABLE_41 = {
    "sr": (2.155e10, 3.182e-3, 5.484e8, 1.659e-14, 7.70e6, 4394.0),
    "lr": (2.155e10, 1.379e-2, 2.376e9, 7.190e-14, 3.34e7, 1014.0),
    "sf": (7.618e9, 8.999e-3, 5.484e8, 1.327e-13, 7.70e6, 1553.5),
    "lf": (7.618e9, 3.899e-2, 2.376e9, 5.752e-13, 3.34e7, 358.5),
}


@pytest.mark.parametrize("name", sorted(TABLE_41))
def test_derived_line_constants_match_table_41(name):
    cfg = PlantConfig.from_preset(name)
    for got, want in zip((cfg.Z0, cfg.Dn, cfg.Rl, cfg.Cl, cfg.Il, cfg.w1), TABLE_41[name]):
        assert got == pytest.approx(want, rel=2e-3)
    assert -4 * cfg.w_nu == pytest.approx(-35.6, abs=0.05)
    assert cfg.Rc == pytest.approx(0.050402 * cfg.Rl, rel=1e-5)
    assert cfg.d_ff == pytest.approx(0.0784171, rel=1e-6)


def test_other_derived_values():
    cfg = PlantConfig()
    assert cfg.KB == pytest.approx(0.4285, abs=1e-4)
    assert cfg.Kpi == pytest.approx(84.0)
    assert cfg.Kii == pytest.approx(5400.0)
    assert cfg.p2_rest == pytest.approx(0.406e6, rel=1e-3)
    assert cfg.i_rest == pytest.approx(0.998, abs=1e-3)
    assert cfg.f_bar(0.0) == pytest.approx(270.0)
    assert cfg.f_bar(6.5e-3) == pytest.approx(0.5 * (1620.0 + 1647.0))
    xs, ys = cfg.f_bar_table
    assert ys[7] == pytest.approx(1647.0)


def test_presets_and_aliases():
    for long, short in (("short-rigid", "sr"), ("long-rigid", "lr"),
                        ("short-flexible", "sf"), ("long-flexible", "lf")):
        assert PlantConfig.from_preset(long) == PlantConfig.from_preset(short)
    lf = PlantConfig.from_preset("lf", ps=4.5e6)
    assert (lf.l, lf.beta_e, lf.ps) == (1.3, 75e6, 4.5e6)
    assert set(PIPELINE_PRESETS) >= {"sr", "lr", "sf", "lf"}


def test_unknown_preset_names_input_and_lists_valid():
    with pytest.raises(ValueError, match="'medium'.*|.*short-rigid") as info:
        PlantConfig.from_preset("medium")
    assert "medium" in str(info.value) and "long-flexible" in str(info.value)


@pytest.mark.parametrize("field,value", [
    ("l", 0.0), ("l", -1.0), ("m", 0.0), ("A", -1e-6), ("V0", 0.0), ("beta", 0.0),
    ("beta_e", -1.0), ("nu0", 0.0), ("rho0", 0.0), ("r0", 0.0), ("mv", 0.0), ("k", 0.0),
    ("L", 0.0), ("r_coil", -1.0), ("h", 0.0), ("h", -1e-5), ("b", -1.0), ("bv", -1.0),
    ("Cd", 1.5), ("theta_deg", 120.0), ("ps", -1.0), ("x_max", 0.0), ("Vmax", 0.0),
    ("n_modes", 0), ("n_modes", 2.5), ("m", float("nan")), ("h", float("inf")),
])
def test_impossible_scalars_rejected_naming_field(field, value):
    with pytest.raises(ValueError, match=rf"PlantConfig\.{field}: expected"):
        PlantConfig(**{field: value})


def test_dead_zone_and_travel_ordering():
    with pytest.raises(ValueError, match=r"PlantConfig\.xvd: expected xvd < xvf"):
        PlantConfig(xvd=0.9e-3, xvf=0.85e-3)
    with pytest.raises(ValueError, match=r"PlantConfig\.xvd: expected xvd < xvf"):
        PlantConfig(xvd=0.85e-3, xvf=0.85e-3)
    with pytest.raises(ValueError, match=r"PlantConfig\.xv_max: expected xv_max > xvf"):
        PlantConfig(xv_max=0.85e-3)
    with pytest.raises(ValueError, match=r"PlantConfig\.xvd: expected >= 0"):
        PlantConfig(xvd=-1e-4)


@pytest.mark.parametrize("table,msg", [
    (((), ()), "at least 2 points"),
    (((0.0,), (1.0,)), "at least 2 points"),
    (((0.0, 1e-3, 2e-3), (0.0, 1e-6)), "equal length"),
    (((0.0, 2e-3, 1e-3), (0.0, 1e-6, 2e-6)), "strictly increasing"),
    (((0.0, 0.0, 1e-3), (0.0, 1e-6, 2e-6)), "strictly increasing"),
    (((0.0, 1e-3), (0.0, -1e-6)), "areas >= 0"),
    ("not a table", "expected"),
])
def test_bad_area_tables_rejected(table, msg):
    for name in ("Af_table", "Ad_table"):
        with pytest.raises(ValueError, match=rf"PlantConfig\.{name}: .*{msg}"):
            PlantConfig(**{name: table})


def test_inverted_hysteresis_rejected():
    f0 = PlantConfig().f0_table
    with pytest.raises(ValueError, match=r"PlantConfig\.fc_table: expected fc\(x\) <= f0\(x\)"):
        PlantConfig(fc_table=(f0[0], tuple(1.1 * f for f in f0[1])))


def test_user_tables_of_other_lengths_accepted():
    cfg = PlantConfig(Af_table=((0.85e-3, 1.6e-3), (0.0, 3e-6)),
                      f0_table=((0.0, 5e-3, 12e-3), (200.0, 1500.0, 1400.0)),
                      fc_table=((0.0, 12e-3), (150.0, 1100.0)))
    assert cfg.f_bar(0.0) == pytest.approx(175.0)


def test_frame_period_check():
    cfg = PlantConfig()
    assert cfg.check_frame_period(0.2e-3) == 20
    assert cfg.check_frame_period(10e-3) == 1000
    assert cfg.check_frame_period(1e-5) == 1
    for bad in (0.15e-4, 5e-6, 0.0, -1e-3, math.nan):
        with pytest.raises(ValueError, match="period_s: expected"):
            cfg.check_frame_period(bad)
