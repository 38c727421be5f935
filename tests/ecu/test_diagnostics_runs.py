"""Each diagnostic of the soft ECU trips on its fault within its deadline, with its reaction, in a
short lockstep run on the embedded bus; and none trips without a fault (soft_ecu.diagnostics).

The runs are whole bench runs (plant, soft ECU and bench nodes, a scenario with a [[fault]]); the
timeline is read back from the run's bus log, as a user would read it.
"""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict
from hil_common.bus import embedded_settings
from hil_common.codec import Codec
from hil_common.enums import EcuState, FaultCode
from soft_ecu.diagnostics import DIAGNOSTICS, LATENT, LATENT_FRACTION, UNOBSERVABLE, Reaction

CODEC = Codec()
OPEN_AT = 0.35  #: the clutch is open (8 mm) and held from about here on
ENGAGED_AT = 0.04  #: the clutch is engaged at rest, before the shift


def _run(tmp_path: Path, fault: dict | None, shifts: list | None = None, Ts: float = 0.002) -> dict:
    data = {"name": "diag", "lead_in": 0.05, "plant": {"pipeline": "short-rigid"}, "ecu": {"Ts": Ts},
            "thresholds": {"timeouts": 1000, "e2e_errors": 1000},
            "shift": shifts or [{"command": "open", "T": 0.4, "dwell": 0.35}]}
    if fault is not None:
        data["fault"] = [fault]
    result = Orchestrator(from_dict(data), embedded_settings(), RunOptions(logs_dir=tmp_path)).run()
    assert result.status == "completed"
    return _timeline(result.run_dir / "bus.blf")


def _timeline(path: Path) -> dict:
    """Per message name: [(t, decoded signals)] from the run's log."""
    out: dict[str, list] = {}
    frames = list(can.BLFReader(str(path)))
    t0 = frames[0].timestamp
    for m in frames:
        mc = CODEC.by_id.get(m.arbitration_id)
        if mc is None or mc.name.startswith("LOCKSTEP"):
            continue
        try:
            values = mc.decode(bytes(m.data))
        except Exception:  # an invalid raw or a corrupted frame decodes or not: not what these tests read
            continue
        out.setdefault(mc.name, []).append((m.timestamp - t0, values))
    return out


def _first(timeline: dict, message: str, test, after: float = 0.0) -> tuple[float, dict] | None:
    return next(((t, v) for t, v in timeline.get(message, []) if t >= after and test(v)), None)


def _detection(timeline: dict, code: str) -> tuple[float, float, dict]:
    """(injection time, detection time, the first ECU_STATUS with ``code``)."""
    injected = timeline["PLANT_FAULT"][0][0]
    hit = _first(timeline, "ECU_STATUS", lambda v: v["FaultCode"] == FaultCode[code], injected)
    assert hit is not None, f"{code} never reported; codes seen: " \
                            f"{sorted({int(v['FaultCode']) for _, v in timeline['ECU_STATUS']})}"
    return injected, hit[0], hit[1]


def _driver_off_and_closing(timeline: dict, t_detect: float) -> None:
    """DRIVER_OFF: FAULT, the driver disabled at once, and the spring closes the clutch."""
    command = _first(timeline, "VALVE_COMMAND", lambda v: True, t_detect)[1]
    assert command["DriverEnable"] == 0 and command["CurrentDemand"] == 0.0
    later = [v for t, v in timeline["PLANT_TRUTH_1"] if t >= t_detect + 0.15]
    assert later and later[0]["TruePosition"] < 0.5e-3
    assert all(v["EcuState"] == EcuState.FAULT for t, v in timeline["ECU_STATUS"] if t >= t_detect)


#: code -> (the [[fault]] table, the instant it becomes visible if not the injection, [s])
CASES = {
    "SENSOR_TIMEOUT": ({"at": OPEN_AT, "type": "SENSOR_FRAME_MISSING", "channel": "CHAMBER_PRESSURE",
                        "duration": 0.1}, None),
    "SENSOR_E2E": ({"at": OPEN_AT, "type": "SENSOR_CRC_CORRUPT", "duration": 0.1}, None),
    "SENSOR_INVALID": ({"at": OPEN_AT, "type": "SENSOR_INVALID", "channel": "POSITION", "duration": 0.1}, None),
    "SUPPLY_LOW": ({"at": OPEN_AT, "type": "SUPPLY_STEP", "value": 2.0e6}, None),
    "POSITION_RANGE": ({"at": ENGAGED_AT, "type": "SENSOR_STUCK", "channel": "POSITION", "value": -0.8e-3}, None),
    "CHAMBER_PRESSURE_RANGE": ({"at": OPEN_AT, "type": "SENSOR_STUCK", "channel": "CHAMBER_PRESSURE",
                                "value": 6.5e6}, None),
    "POSITION_RATE": ({"at": OPEN_AT, "type": "SENSOR_OFFSET", "channel": "POSITION", "value": 2.5e-3}, None),
    "POSITION_PRESSURE_IMPLAUSIBLE": ({"at": OPEN_AT, "type": "SENSOR_OFFSET", "channel": "CHAMBER_PRESSURE",
                                       "value": 1.2e6}, None),
    "CURRENT_MISMATCH": ({"at": OPEN_AT, "type": "COIL_OPEN"}, None),
}


@pytest.mark.parametrize("code", sorted(CASES))
def test_a_driver_off_diagnostic_trips_within_its_deadline_and_the_clutch_closes(tmp_path, code):
    fault, _ = CASES[code]
    row = DIAGNOSTICS[code]
    assert row.reaction is Reaction.DRIVER_OFF and row.latched
    timeline = _run(tmp_path, fault)
    injected, detected, status = _detection(timeline, code)
    assert detected - injected <= row.deadline_s, f"{code}: {detected - injected:.4f} s > {row.deadline_s} s"
    before = [v for t, v in timeline["ECU_STATUS"] if t < injected]
    assert all(v["FaultCode"] == 0 for v in before)  # nothing before the fault
    _driver_off_and_closing(timeline, detected)


def test_pressure_tracking_trips_when_a_blocked_line_keeps_the_chamber_from_the_command(tmp_path):
    row = DIAGNOSTICS["PRESSURE_TRACKING"]
    timeline = _run(tmp_path, {"at": ENGAGED_AT, "type": "LINE_BLOCKED", "value": 1e-6})
    # the chamber must follow the command from the shift's request on: the deadline counts from there
    request = timeline["SHIFT_REQUEST"][0][0]
    _, detected, _ = _detection(timeline, "PRESSURE_TRACKING")
    assert detected - request <= row.deadline_s + 0.05  # the reference needs ~50 ms to ask for 1.5 MPa more
    command = _first(timeline, "VALVE_COMMAND", lambda v: True, detected)[1]
    assert command["DriverEnable"] == 0


@pytest.mark.parametrize("fault", ["COMMAND_IGNORED", "SENSOR_STUCK_LAST:POSITION"])
def test_a_latent_fault_trips_at_the_next_shift_within_its_deadline(tmp_path, fault):
    code = LATENT[fault]
    kind, _, channel = fault.partition(":")
    shifts = [{"command": "open", "T": 0.4, "dwell": 0.35}, {"command": "close", "T": 0.4, "dwell": 0.3}]
    timeline = _run(tmp_path, {"at": OPEN_AT, "type": kind, **({"channel": channel} if channel else {})}, shifts)
    injected, detected, _ = _detection(timeline, code)
    request = timeline["SHIFT_REQUEST"][1][0]
    assert request < detected <= request + LATENT_FRACTION * 0.4 + DIAGNOSTICS[code].deadline_s
    assert all(v["FaultCode"] == 0 for t, v in timeline["ECU_STATUS"] if t < request)
    if fault != "COMMAND_IGNORED":
        _driver_off_and_closing(timeline, detected)
        return
    # the ECU reacts (FAULT, driver disabled), but a plant that ignores commands ignores that one too:
    # the clutch stays where the last command left it (no hardware shut-off path in the model)
    command = _first(timeline, "VALVE_COMMAND", lambda v: True, detected)[1]
    assert command["DriverEnable"] == 0
    assert min(v["TruePosition"] for t, v in timeline["PLANT_TRUTH_1"] if t >= detected) > 7e-3


def test_supply_high_closes_the_clutch_under_control_refuses_shifts_and_recovers(tmp_path):
    row = DIAGNOSTICS["SUPPLY_HIGH"]
    shifts = [{"command": "open", "T": 0.4, "dwell": 0.8}, {"command": "close", "T": 0.4, "dwell": 0.1},
              {"command": "full", "T": 0.5, "dwell": 0.1}]
    timeline = _run(tmp_path, {"at": OPEN_AT, "type": "SENSOR_OFFSET", "channel": "SUPPLY_PRESSURE",
                               "value": 3.0e6, "duration": 0.5}, shifts)
    injected, detected, _ = _detection(timeline, "SUPPLY_HIGH")
    assert detected - injected <= row.deadline_s
    # controlled closing: the driver stays on, the ECU closes along its reference
    assert all(v["DriverEnable"] == 1 for t, v in timeline["VALVE_COMMAND"] if t >= detected)
    assert _first(timeline, "ECU_STATUS", lambda v: v["EcuState"] == EcuState.CLOSING, detected)[0] < detected + 0.01
    closed = [v["TruePosition"] for t, v in timeline["PLANT_TRUTH_1"] if injected + 0.45 <= t < injected + 0.5]
    assert closed and max(closed) < 0.3e-3
    # the CLOSE request (asked while degraded, the clutch already engaged) is refused, and once the supply reads
    # right again the fault code clears by itself and the FULL_SHIFT is served
    cleared = _first(timeline, "ECU_STATUS", lambda v: v["FaultCode"] == 0, injected + 0.5)
    assert cleared is not None and cleared[0] < injected + 0.5 + 0.01
    full_at = timeline["SHIFT_REQUEST"][2][0]
    assert _first(timeline, "ECU_STATUS", lambda v: v["EcuState"] == EcuState.OPENING, full_at) is not None


def test_current_range_degrades_new_shifts_without_cutting_the_driver(tmp_path):
    row = DIAGNOSTICS["CURRENT_RANGE"]
    shifts = [{"command": "full", "T": 0.3, "dwell": 0.1}]
    timeline = _run(tmp_path, {"at": ENGAGED_AT, "type": "SENSOR_STUCK", "channel": "VALVE_CURRENT",
                               "value": 3.2}, shifts)
    injected, detected, _ = _detection(timeline, "CURRENT_RANGE")
    assert detected - injected <= row.deadline_s
    assert all(v["DriverEnable"] == 1 for t, v in timeline["VALVE_COMMAND"])
    assert all(v["EcuState"] == EcuState.ENGAGED for t, v in timeline["ECU_STATUS"] if t >= detected)
    assert max(v["TruePosition"] for _, v in timeline["PLANT_TRUTH_1"]) < 0.5e-3  # the shift was refused


@pytest.mark.parametrize("Ts", [0.001, 0.002])
def test_no_diagnostic_trips_on_fault_free_shifts(tmp_path, Ts):
    shifts = [{"command": "full", "T": 0.25, "dwell": 0.1}, {"command": "open", "T": 0.3, "dwell": 0.1},
              {"command": "close", "T": 0.3, "dwell": 0.1}]
    timeline = _run(tmp_path, None, shifts, Ts)
    assert {int(v["FaultCode"]) for _, v in timeline["ECU_STATUS"]} == {0}


def test_a_latched_fault_stays_until_clear_fault_and_is_refused_while_its_condition_persists():
    from soft_ecu.design_model import DesignModel
    from soft_ecu.ecu_logic import ClutchEcu
    from hil_common.enums import ShiftCommand

    app = ClutchEcu(DesignModel(), 0.002)
    app.sample(0.0, 0.0, 4e5, 5e6)
    app.sample(0.002, 0.0, 4e5, 5e6, FaultCode.POSITION_RANGE)
    assert (app.state, app.fault, app.driver_enable) == (EcuState.FAULT, FaultCode.POSITION_RANGE, False)
    app.request(ShiftCommand.CLEAR_FAULT, 0.0, 7)
    app.sample(0.004, 0.0, 4e5, 5e6, FaultCode.POSITION_RANGE)  # the condition still holds: refused
    assert app.state == EcuState.FAULT
    app.sample(0.006, 0.0, 4e5, 5e6)  # the condition is gone; still latched
    assert app.state == EcuState.FAULT
    app.request(ShiftCommand.CLEAR_FAULT, 0.0, 8)
    app.sample(0.008, 0.0, 4e5, 5e6)
    assert (app.state, app.fault, app.driver_enable) == (EcuState.ENGAGED, FaultCode.NONE, True)


def test_the_table_covers_every_fault_code_and_names_what_the_ecu_cannot_see():
    assert set(DIAGNOSTICS) == {c.name for c in FaultCode if c != FaultCode.NONE}
    for row in DIAGNOSTICS.values():
        assert row.deadline_s > 0 and row.detects and row.recovery
        assert row.latched == (row.reaction is Reaction.DRIVER_OFF)
    assert "AIR_IN_LINE" in UNOBSERVABLE and "CHAMBER_LEAK" in UNOBSERVABLE
    named = {f for row in DIAGNOSTICS.values() for f in row.faults}
    assert set(LATENT) <= named and not set(UNOBSERVABLE) & named
    assert all(LATENT[f] == code for code, row in DIAGNOSTICS.items() for f in row.faults if f in LATENT)


def test_the_readme_table_is_the_diagnostics_table():
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    rows = {cells[1].strip(): cells for cells in (line.split("|") for line in readme.splitlines())
            if len(cells) > 4 and cells[1].strip() in DIAGNOSTICS}
    assert set(rows) == set(DIAGNOSTICS)
    for code, cells in rows.items():
        row = DIAGNOSTICS[code]
        assert (float(cells[3]), cells[4].strip(), cells[5].strip()) == (
            row.deadline_s, row.reaction.value, "yes" if row.latched else "no"), code


def test_a_catalogue_without_a_code_gets_its_other_value():
    """The supplier's DiagCode has no POSITION_RANGE: the soft ECU sends its INTERNAL (OTHER) value."""
    from hil_common.binding import UNMAPPED
    from hil_common.mapping import load_mapping
    from soft_ecu.node import _fault_codes_carried

    mapping = load_mapping(Path(__file__).resolve().parents[2] / "dbc" / "mappings" / "supplier_ecu.toml")
    out = _fault_codes_carried(mapping)
    assert out[FaultCode.SENSOR_TIMEOUT] == FaultCode.SENSOR_TIMEOUT and out[FaultCode.POSITION_RANGE] == UNMAPPED
    b = mapping.binding("fault_code")
    encoder = mapping.encoder(b.message)
    values = {q: 0 for q in encoder.quantities}
    values.update({"fault_code": out[FaultCode.POSITION_RANGE], "ecu_state": EcuState.FAULT})
    decoded = {}
    for page in encoder.pages or (None,):
        decoded.update(mapping.decoder(b.message).values(encoder.encode_clipped(values, page)[0]))
    assert decoded["fault_code"] == UNMAPPED  # read back as a code the bench has no name for
