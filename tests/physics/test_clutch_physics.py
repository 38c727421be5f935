"""The shared physics package: nominal data sheets, the orifice law, tables; the ECU's independence."""

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clutch_physics import nominal
from clutch_physics.orifice import flow_coefficient, orifice_flow, orifice_series
from clutch_physics.tables import interp, interp_clamped

ROOT = Path(__file__).resolve().parents[2]


def test_nominal_tables_are_model_md_3_3_and_3_4():
    assert nominal.AF_TABLE[1][-1] == pytest.approx(2.0e-6) and nominal.AF_TABLE[0][0] == pytest.approx(0.85e-3)
    assert nominal.AD_TABLE[1][0] == pytest.approx(2.0e-6) and nominal.AD_TABLE[0][-1] == pytest.approx(0.70e-3)
    assert max(nominal.F0_TABLE[1]) == 1830.0
    assert all(fc == pytest.approx(0.8 * f0) for f0, fc in zip(nominal.F0_TABLE[1], nominal.FC_TABLE[1]))
    assert nominal.NOMINAL["A"] == 665e-6 and nominal.NOMINAL["ps"] == 5.0e6


def test_line_presets_and_their_constants_match_model_md_4_1():
    assert nominal.LINE_PRESETS["long-flexible"] == (1.3, 75e6)
    assert nominal.canonical_preset("sr") == "short-rigid"
    rl, w1 = nominal.line_constants(*nominal.LINE_PRESETS["long-flexible"])
    assert rl == pytest.approx(2.376e9, rel=1e-3) and w1 == pytest.approx(358.5, rel=1e-3)
    with pytest.raises(ValueError, match="expected one of"):
        nominal.canonical_preset("medium")


@settings(max_examples=200, deadline=None)
@given(K=st.floats(1e-9, 1e-6), R=st.floats(0.0, 3e9), delta=st.floats(-6e6, 6e6).filter(lambda d: abs(d) > 1e-6))
def test_series_orifice_solves_q_equals_k_sqrt_of_the_remaining_drop(K, R, delta):
    q = orifice_series(K, R, delta)
    remaining = delta - R * q
    assert q == pytest.approx(orifice_flow(K, remaining), rel=1e-9, abs=1e-18)
    assert (q > 0) == (delta > 0) or q == 0.0


def test_series_orifice_limits():
    K = flow_coefficient(0.61, 852.0) * 2e-6
    assert orifice_series(K, 0.0, 2e6) == pytest.approx(8.36e-5, rel=2e-3)  # docs/model.md 4.4
    assert orifice_series(K, 1e9, 1.0) == pytest.approx(1e-9, rel=1e-3)  # tends to delta/R
    assert orifice_series(0.0, 1e9, 1e6) == 0.0 and orifice_series(K, 1e9, 0.0) == 0.0


def test_compiled_and_plain_tables_agree():
    import numpy as np

    xs, ys = nominal.F0_TABLE
    tab = np.array(xs + ys)
    for x in np.linspace(-1e-3, 13e-3, 301):
        assert interp(tab, 0, len(xs), x) == interp_clamped(xs, ys, x)


def test_the_soft_ecu_imports_nothing_from_the_plant_emulator():
    code = ("import sys, soft_ecu.node, soft_ecu.ecu_logic, soft_ecu.reduced_model, soft_ecu.control_kernel; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'plant_emulator'); "
            "print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    import re

    for path in (ROOT / "soft_ecu").glob("*.py"):
        assert not re.search(r"^\s*(from|import)\s+plant_emulator", path.read_text(), re.M), path.name
