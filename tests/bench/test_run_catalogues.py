"""One scenario, several catalogues, end to end in lockstep on the embedded bus: the project's own
(dbc/clutch.dbc), the supplier's worked example (dbc/examples/supplier_ecu.dbc, and the same matrix
as ARXML, through dbc/mappings/supplier_ecu.toml) and the CAN FD variant (dbc/clutch_fd.dbc).

The frames on the wire are checked against the catalogue with cantools and their E2E protection
with autosar-e2e directly, never through the bench's own codec. The shift metrics agree within
what the catalogues' different quantisation explains (:func:`quantisation_bound` derives it).
"""

from __future__ import annotations

import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from e2e.p05 import e2e_p05_check
from e2e.p11 import E2E_P11_DATAID_NIBBLE, e2e_p11_check

from bench.cli import main
from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict
from hil_common.bus import BusSettings, embedded_settings
from hil_common.errors import ConfigError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the shared catalogue helpers
from catalogues.compare import (FD_DBC, FIGURES, SUPPLIER_ARXML, SUPPLIER_DBC,  # noqa: E402
                                SUPPLIER_MAPPING, differences_beyond_quantisation, quantisation_bound,
                                truth_position)

CATALOGUES = {
    "project": None,
    "supplier-dbc": {"dbc": str(SUPPLIER_DBC), "mapping": str(SUPPLIER_MAPPING)},
    "supplier-arxml": {"dbc": str(SUPPLIER_ARXML), "mapping": str(SUPPLIER_MAPPING)},
}
FD_CATALOGUE = {"dbc": str(FD_DBC)}


def scenario(catalogue: dict | None):
    """The same scenario under every catalogue: every period given, so only the framing differs.

    The supplier's status frame is multiplexed and sends its pages in turn: at a status period of
    0.5 ms its page 0 (x*) goes out every 1 ms, as often as the ECU updates x* (Ts = 1 ms) and the
    truth is sampled, where the project's ECU_STATUS carries x* in every frame; so the bench holds
    the same x* at every truth sample under both catalogues. A slower status period would add a
    hold error the project's catalogue does not have: a difference of sampling, not quantisation.
    """
    data = {"name": "catalogues", "lead_in": 0.02,
            "plant": {"pipeline": "short-rigid", "sensor_period": 0.001, "truth_period": 0.001},
            "ecu": {"Ts": 0.001, "status_period": 0.0005},
            "shift": [{"command": "full", "T": 0.25, "dwell": 0.1}, {"command": "full", "T": 0.7, "dwell": 0.05}]}
    if catalogue is not None:
        data["catalogue"] = dict(catalogue)
    return from_dict(data)


def fd_bus() -> BusSettings:
    return BusSettings({**embedded_settings().config, "fd": True}, source="embedded")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    logs = tmp_path_factory.mktemp("logs")
    out = {name: Orchestrator(scenario(cat), embedded_settings(), RunOptions(logs_dir=logs)).run()
           for name, cat in CATALOGUES.items()}
    out["fd"] = Orchestrator(scenario(FD_CATALOGUE), fd_bus(), RunOptions(logs_dir=logs)).run()
    for name, result in out.items():
        assert result.status == "completed", (name, result.error)
    return out


def wire(result) -> list[can.Message]:
    """The run's frames as python-can reads its BLF log (not the bench's own reader)."""
    return list(can.BLFReader(str(result.run_dir / "bus.blf")))


def truth(result) -> tuple[np.ndarray, np.ndarray]:
    return truth_position(wire(result))


def test_supplier_catalogue_gives_the_project_metrics_within_quantisation(runs):
    """The bound: tests/catalogues/compare.py (quantisation_bound, figure_bounds) says why."""
    d_truth, d_ref = quantisation_bound()
    assert d_truth == pytest.approx(1.0e-6) and d_ref == pytest.approx(0.625e-6)
    project, supplier = runs["project"].metrics["shifts"], runs["supplier-dbc"].metrics["shifts"]
    assert len(project) == len(supplier) == 2
    for ours, theirs in zip(project, supplier):
        assert ours["request_id"] == theirs["request_id"] and ours["T"] == theirs["T"]
        assert ours["passed"] and theirs["passed"]
    assert differences_beyond_quantisation(project, supplier, wire(runs["project"])) == []


def test_the_arxml_matrix_runs_bit_for_bit_as_the_dbc(runs):
    dbc, arxml = wire(runs["supplier-dbc"]), wire(runs["supplier-arxml"])
    assert len(dbc) == len(arxml) > 1000
    assert [(m.timestamp - dbc[0].timestamp, m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in dbc] == \
           [(m.timestamp - arxml[0].timestamp, m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in arxml]
    for ours, theirs in zip(runs["supplier-dbc"].metrics["shifts"], runs["supplier-arxml"].metrics["shifts"]):
        assert {k: ours[k] for k in FIGURES} == {k: theirs[k] for k in FIGURES}


def _frames_of(frames, message) -> list[can.Message]:
    return [f for f in frames if f.arbitration_id == message.frame_id and f.is_extended_id == message.is_extended_frame]


def test_supplier_frames_on_the_wire_are_the_supplier_catalogue(runs):
    db = cantools.database.load_file(str(SUPPLIER_DBC), strict=True)
    frames = wire(runs["supplier-dbc"])
    for m in db.messages:
        mine = _frames_of(frames, m)
        assert m.is_extended_frame and m.frame_id > 0x7FF, m.name
        assert len(mine) > 100 if m.cycle_time else len(mine) == 2, m.name  # TCU_ClutchReq: one per shift
        assert not [f for f in frames if f.arbitration_id == m.frame_id and not f.is_extended_id], m.name
        assert all(len(f.data) == m.length and not f.is_fd for f in mine), m.name
        for f in mine:
            db.decode_message(m.frame_id, f.data)  # strict: a payload the matrix cannot decode raises

    # big-endian: ActStroke is Motorola, start bit 31, 16 bits = bytes 3 (MSB) and 4; x = 12 mm - stroke
    sensors = _frames_of(frames, db.get_message_by_name("CSC_PosPress"))
    t_truth, x_truth = truth(runs["supplier-dbc"])
    t0 = frames[0].timestamp
    stroke_mm = np.array([int.from_bytes(f.data[3:5], "big") * 0.0005 - 2.0 for f in sensors])
    decoded = np.array([db.decode_message(f.arbitration_id, f.data)["ActStroke"] for f in sensors])
    np.testing.assert_allclose(stroke_mm, decoded, atol=1e-9)
    at = np.searchsorted(t_truth, [f.timestamp - t0 for f in sensors])
    keep = at < t_truth.size
    sensed = 12e-3 - stroke_mm[keep] * 1e-3
    # the sensor and the truth frame of a tick sample the same state: half a step of each apart
    assert np.max(np.abs(sensed - x_truth[at[keep]])) <= 0.25e-6 + 0.125e-6 + 1e-12
    assert np.ptp(sensed) > 7e-3  # the shifts moved the clutch through its stroke


def _counter_steps(values: list[int], modulo: int) -> set[int]:
    return {(b - a) % modulo for a, b in zip(values, values[1:])}


def test_supplier_e2e_profile_5_on_the_sensors_and_11_on_the_command(runs):
    db = cantools.database.load_file(str(SUPPLIER_DBC), strict=True)
    frames = wire(runs["supplier-dbc"])
    for name, data_id in (("CSC_PosPress", 0x0A31), ("CSC_SupplyCoil", 0x0A32)):
        mine = _frames_of(frames, db.get_message_by_name(name))
        assert all(e2e_p05_check(bytes(f.data), data_id) for f in mine), name  # CRC-16 over data ID and payload
        assert _counter_steps([f.data[2] for f in mine], 256) == {1}, name     # 8-bit counter in byte 2
        bad = bytearray(mine[10].data)
        bad[5] ^= 0x01
        assert not e2e_p05_check(bytes(bad), data_id)
        assert not e2e_p05_check(bytes(mine[10].data), data_id ^ 1)
    command = _frames_of(frames, db.get_message_by_name("CSC_ValveCmd"))
    assert all(e2e_p11_check(bytearray(f.data), 0x0B12, data_id_mode=E2E_P11_DATAID_NIBBLE, offset=2) for f in command)
    assert {f.data[3] >> 4 for f in command} == {0xB}                           # data ID bits 8-11, NIBBLE mode
    assert _counter_steps([f.data[3] & 0x0F for f in command], 15) == {1}      # counter 0..14 in byte 3
    assert {db.decode_message(f.arbitration_id, f.data, decode_choices=False)["CmdMode"] for f in command} == {0}
    currents = [db.decode_message(f.arbitration_id, f.data)["VlvCurrReq"] for f in command]
    assert max(currents) > 500  # mA: the ECU drove the valve


def test_supplier_status_pages_in_turn_and_requests(runs):
    db = cantools.database.load_file(str(SUPPLIER_DBC), strict=True)
    frames = wire(runs["supplier-dbc"])
    status = [db.decode_message(f.arbitration_id, f.data, decode_choices=False)
              for f in _frames_of(frames, db.get_message_by_name("CSC_Status"))]
    pages = [s["StatPage"] for s in status]
    assert set(pages) == {0, 1} and all(a != b for a, b in zip(pages, pages[1:]))
    page0 = [s for s in status if s["StatPage"] == 0]
    page1 = [s for s in status if s["StatPage"] == 1]
    assert all("PosTarget" in s and "DiagCode" not in s for s in page0)
    assert all(s["DiagCode"] == 0 and s["CoilTemp"] == 25 for s in page1)     # NO_ERR; CoilTemp its start value
    states = [s["OpState"] for s in page0]
    changes = [b for a, b in zip([None] + states, states) if a != b]
    assert changes == [1, 2, 4] * 2 + [1]                                       # READY, DISENGAGING, ENGAGING per shift
    assert max(s["PosTarget"] for s in page0) > 7900                            # um: x* to the open position
    requests = [db.decode_message(f.arbitration_id, f.data)
                for f in _frames_of(frames, db.get_message_by_name("TCU_ClutchReq"))]
    shifts = [r for r in requests if r["ClutchReqCmd"] == "SHIFT_CYCLE"]
    assert [r["ShiftDur"] for r in shifts] == [250, 700] and len({r["ReqId"] for r in shifts}) == 2


def test_absent_quantities_are_not_available_never_invented(runs):
    supplier, project = runs["supplier-dbc"], runs["project"]
    assert supplier.metrics["catalogue"]["absent"] == ["pressure_ref"]
    for shift in supplier.metrics["shifts"]:
        assert shift["rms_pressure_error"] is None and shift["max_pressure_error"] is None
        for figure in ("rms_pressure_error", "max_pressure_error"):
            assert "pressure_ref is absent from the ECU's catalogue" in shift["not_available"][figure]
    for shift in project.metrics["shifts"]:
        assert shift["rms_pressure_error"] > 0 and shift["not_available"] == {}
    summary = (supplier.run_dir / "summary.md").read_text()
    assert "pressure_ref" in summary and "not available" in summary
    assert "not available" not in (project.run_dir / "summary.md").read_text()


def _brs(db, message) -> bool:
    """The catalogue's CANFD_BRS for a message (its own attribute, else the default)."""
    own = message.dbc.attributes.get("CANFD_BRS") if message.dbc is not None else None
    if own is not None:
        return bool(int(own.value))
    return bool(int(db.dbc.attribute_definitions["CANFD_BRS"].default_value))


def test_fd_catalogue_sends_fd_frames_with_bitrate_switch_where_it_says(runs):
    db = cantools.database.load_file(str(FD_DBC), strict=True)
    frames = wire(runs["fd"])
    fd_names = set()
    for m in db.messages:
        mine = _frames_of(frames, m)
        if not mine:
            assert m.cycle_time is None or m.name == "PLANT_STATUS", m.name  # event messages may stay silent
            continue
        assert {f.is_fd for f in mine} == {bool(m.is_fd)}, m.name
        assert {f.bitrate_switch for f in mine} == {bool(m.is_fd) and _brs(db, m)}, m.name
        assert {len(f.data) for f in mine} == {m.length}, m.name
        for f in mine:
            db.decode_message(m.frame_id, f.data)
        if m.is_fd:
            fd_names.add(m.name)
    assert fd_names == {"SENSOR_TRUTH"}
    # same signals and scalings as the project's catalogue: the same loop, to the last bit of the figures
    for ours, theirs in zip(runs["project"].metrics["shifts"], runs["fd"].metrics["shifts"]):
        for name in FIGURES + ("rms_pressure_error",):
            assert theirs[name] == pytest.approx(ours[name], rel=1e-9, abs=1e-12), name


def test_fd_catalogue_refused_on_a_classic_bus_before_anything_starts(tmp_path, capsys):
    for settings in (embedded_settings(), BusSettings({"interface": "socketcan", "channel": "vcan0"}, "command line")):
        with pytest.raises(ConfigError) as refused:
            Orchestrator(scenario(FD_CATALOGUE), settings, RunOptions(logs_dir=tmp_path / "logs"))
        assert "--fd" in str(refused.value) and "SENSOR_TRUTH" in str(refused.value)
        assert "clutch_fd.dbc" in str(refused.value)
    assert not (tmp_path / "logs").exists()
    assert main(["run", "demo", "--dbc", str(FD_DBC), "--logs", str(tmp_path / "cli"), "--no-dashboard"]) == 2
    err = capsys.readouterr().err
    assert "--fd" in err and "SENSOR_TRUTH" in err and err.strip().count("\n") == 0
    assert not (tmp_path / "cli").exists()


def test_bus_timing_times_the_suppliers_frames(tmp_path):
    """--bus-timing ecu on the supplier's catalogue: its 29-bit frames take the wire (a classic frame
    with a 29-bit id and 8 bytes: 67 + 64 bits and at most floor((54 + 64 - 1) / 4) = 29 stuff bits,
    160 bits = 320 us at 500 kbit/s); the bench's own truth frames, on a channel of their own, do not
    load it."""
    data = {"name": "timed", "lead_in": 0.02, "plant": {"pipeline": "short-rigid", "sensor_period": 0.01,
                                                        "truth_period": 0.01},
            "ecu": {"Ts": 0.01, "status_period": 0.005}, "shift": [{"command": "full", "T": 0.25, "dwell": 0.05}],
            "catalogue": CATALOGUES["supplier-dbc"]}
    settings = BusSettings({**embedded_settings().config, "bitrate": 500_000}, source="command line")
    result = Orchestrator(from_dict(data), settings, RunOptions(logs_dir=tmp_path, bus_timing="ecu")).run()
    assert result.passed, result.error
    db = cantools.database.load_file(str(SUPPLIER_DBC), strict=True)
    timing = result.metrics["bus_timing"]
    assert set(timing["timed"]) == {m.frame_id for m in db.messages} | {0x202}  # and the bench's PLANT_STATUS
    for m in db.messages:
        t = timing["messages"][m.name]
        assert t["delivered"] > 0 and t["missed"] == 0, m.name
        assert t["latency_mean_s"] - t["delay_mean_s"] == pytest.approx(160 / 500e3, abs=1e-9), m.name
    load = result.metrics["bus_load"]
    assert "PLANT_TRUTH_1" not in load["messages"] and "CSC_PosPress" in load["messages"]
    assert load["checked"] and "--bus-timing ecu" in load["note"]
    # sensors 2 x 10 ms, command 10 ms, status 5 ms, 160 bits each; PLANT_STATUS 135 bits every 10 ms
    assert load["total"] == pytest.approx((3 * 160 / 0.01 + 160 / 0.005 + 135 / 0.01) / 500e3)
