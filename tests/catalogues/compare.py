"""Test support: the catalogues' paths and how far one scenario's figures may differ between the
project's catalogue (dbc/clutch.dbc) and the supplier's (dbc/examples/supplier_ecu.dbc), from the
signals' resolutions alone (used by tests/bench/test_run_catalogues.py and the vcan tier).
"""

from __future__ import annotations

from pathlib import Path

import can
import cantools
import numpy as np

from bench.indexes import CLOSED_THRESHOLD, KISS_THRESHOLD, OPEN_TOLERANCE, X_OPEN
from hil_common.shift import CLOSING_COMMAND_FRACTION

ROOT = Path(__file__).resolve().parents[2]
PROJECT_DBC = ROOT / "dbc" / "clutch.dbc"
FD_DBC = ROOT / "dbc" / "clutch_fd.dbc"
SUPPLIER_DBC = ROOT / "dbc" / "examples" / "supplier_ecu.dbc"
SUPPLIER_ARXML = ROOT / "dbc" / "examples" / "supplier_ecu.arxml"
SUPPLIER_MAPPING = ROOT / "dbc" / "mappings" / "supplier_ecu.toml"

#: the figures of a full shift compared between catalogues
FIGURES = ("rms_error", "max_error", "rms_error_vs_expected", "max_error_vs_expected", "opening_time",
           "closing_time", "traction_interruption")


def _signal(db, message: str, signal: str):
    return db.get_message_by_name(message).get_signal_by_name(signal)


def _grid(db, message: str, signal: str, si: float = 1.0) -> tuple[float, float]:
    """(step, offset modulo the step) of a signal in SI units: two signals with the same grid
    quantise every value alike."""
    s = _signal(db, message, signal)
    step = float(s.scale) * si
    return round(step, 12), round((float(s.offset) * si) % step, 12)


def quantisation_bound() -> tuple[float, float]:
    """How far the figures of the two catalogues may differ, from their signals' resolutions.

    * Of the quantities the loop feeds back, only the position sensor has another grid: 1 um in
      dbc/clutch.dbc, 0.5 um on the supplier's (ActStroke, 0.0005 mm); chamber and supply
      pressure, the current demand and the shift time quantise alike (asserted here). A sample's
      measured position differs by at most the two half steps, ``d_sensor``. The loop holds the
      measured position on the reference (the tracking band has unit gain), so the true positions
      differ by no more than that; the truth frames (the bench's own, 0.25 um) round two such
      positions at most one step further apart: ``d_truth = d_sensor + q_truth``.
    * The ECU's x* is reported at 0.25 um (PositionRef) against 1 um (PosTarget): half of each,
      ``d_ref``, on top for the figures against x*.
    * A crossing time moves by the position difference over the speed at the crossing
      (:func:`crossing_speeds`).

    Returns:
        (d_truth, d_ref) in m.
    """
    project, supplier = (cantools.database.load_file(str(p), strict=True) for p in (PROJECT_DBC, SUPPLIER_DBC))
    assert _grid(project, "SENSOR_FRAME", "ChamberPressure") == _grid(supplier, "CSC_PosPress", "ChmbPress", 1e5)
    assert _grid(project, "SENSOR_FRAME", "SupplyPressure") == _grid(supplier, "CSC_SupplyCoil", "SupplyPress", 1e3)
    assert _grid(project, "VALVE_COMMAND", "CurrentDemand") == _grid(supplier, "CSC_ValveCmd", "VlvCurrReq", 1e-3)
    assert _grid(project, "SHIFT_REQUEST", "ShiftTime") == _grid(supplier, "TCU_ClutchReq", "ShiftDur", 1e-3)
    d_sensor = (_signal(project, "SENSOR_FRAME", "ClutchPosition").scale
                + _signal(supplier, "CSC_PosPress", "ActStroke").scale * 1e-3) / 2
    q_truth = _signal(project, "PLANT_TRUTH_1", "TruePosition").scale
    d_ref = (_signal(project, "ECU_STATUS", "PositionRef").scale + _signal(supplier, "CSC_Status", "PosTarget").scale
             * 1e-6) / 2
    return d_sensor + q_truth, d_ref


def truth_position(frames: list[can.Message]) -> tuple[np.ndarray, np.ndarray]:
    """(t from the first frame, true position) of the PLANT_TRUTH_1 frames, decoded with cantools."""
    m = cantools.database.load_file(str(PROJECT_DBC)).get_message_by_name("PLANT_TRUTH_1")
    mine = [f for f in frames if f.arbitration_id == m.frame_id and not f.is_extended_id]
    t0 = frames[0].timestamp
    return (np.array([f.timestamp - t0 for f in mine]), np.array([m.decode(f.data)["TruePosition"] for f in mine]))


def _speed_at(t: np.ndarray, x: np.ndarray, t_cross: float) -> float:
    """|dx/dt| of the truth segment holding ``t_cross`` (the slope the crossing is interpolated on)."""
    k = int(np.clip(np.searchsorted(t, t_cross), 1, t.size - 1))
    return abs(x[k] - x[k - 1]) / (t[k] - t[k - 1])


def crossing_speeds(frames: list[can.Message], shift: dict) -> dict[str, float]:
    """The speed at the crossings that make each time figure of a full shift (the slowest of the
    kiss-threshold crossings, and how many there are)."""
    t, x = truth_position(frames)
    t_open = shift["t_request"] + shift["opening_time"]
    t_close = shift["t_request"] + CLOSING_COMMAND_FRACTION["full"] * shift["T"] + shift["closing_time"]
    after = t >= shift["t_request"]
    edges = np.flatnonzero(np.diff((x[after] > KISS_THRESHOLD).astype(int)) != 0)
    kiss = [_speed_at(t, x, t[after][k] + 1e-9) for k in edges]
    assert len(kiss) >= 2
    assert abs(np.interp(t_open, t, x) - (X_OPEN - OPEN_TOLERANCE)) < 1e-6
    assert abs(np.interp(t_close, t, x) - CLOSED_THRESHOLD) < 1e-6
    return {"opening_time": _speed_at(t, x, t_open), "closing_time": _speed_at(t, x, t_close),
            "traction_interruption": min(kiss), "kiss_crossings": len(kiss)}


def figure_bounds(project_frames: list[can.Message], shift: dict) -> dict[str, float]:
    """Per figure of a full shift, the largest difference quantisation explains (m or s)."""
    d_truth, d_ref = quantisation_bound()
    speeds = crossing_speeds(project_frames, shift)
    return {"rms_error_vs_expected": d_truth, "max_error_vs_expected": d_truth,
            "rms_error": d_truth + d_ref, "max_error": d_truth + d_ref,
            "opening_time": d_truth / speeds["opening_time"], "closing_time": d_truth / speeds["closing_time"],
            # time above the kiss threshold: each of its crossings moves by at most d_truth / speed
            "traction_interruption": speeds["kiss_crossings"] * d_truth / speeds["traction_interruption"]}


def differences_beyond_quantisation(project_shifts: list[dict], supplier_shifts: list[dict],
                                    project_frames: list[can.Message]) -> list[str]:
    """The figures that differ by more than :func:`figure_bounds` allows (empty: none)."""
    out = []
    if len(project_shifts) != len(supplier_shifts):
        return [f"{len(project_shifts)} shifts against {len(supplier_shifts)}"]
    for ours, theirs in zip(project_shifts, supplier_shifts):
        bounds = figure_bounds(project_frames, ours)
        for name in FIGURES:
            delta = abs(ours[name] - theirs[name])
            if not delta <= bounds[name]:
                out.append(f"shift {ours['index'] + 1} {name}: {ours[name]:.6g} against {theirs[name]:.6g}, "
                           f"|difference| {delta:.3g} > {bounds[name]:.3g}")
    return out
