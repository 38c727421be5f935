"""The DBC is the contract: these checks fail when it is narrowed or loses what users rely on."""

import math

import pytest

from hil_common import contract
from hil_common.busload import bus_load, frame_bits_worst_case, periods_for_sampling
from hil_common.mapping import project_mapping
from hil_common.quantities import carrying_problems, representable

DB = contract.load_database()

# The physical ranges (docs/model.md sections 2.8, 3.2, 3.5, 4.3, 8.3), the finest resolution the
# project requires (1 um, 1 kPa, 1 mA) and the 5% margin live in hil_common.quantities: the project's
# DBC is checked through its own mapping exactly as any ECU catalogue is (hil_common.mapping).
MAPPING = project_mapping()
REAL = {q: b for q, b in MAPPING.bindings.items() if b.quantity.kind == "real"}


@pytest.mark.parametrize("quantity", sorted(REAL), ids=[f"{b.message}.{b.signal}" for _, b in sorted(REAL.items())])
def test_signal_covers_physical_range_with_margin_and_resolution(quantity):
    b = REAL[quantity]
    sig = DB.get_message_by_name(b.message).get_signal_by_name(b.signal)
    assert (b.conversion.gain, b.conversion.offset) == (1.0, 0.0)  # the DBC's signals are in SI
    assert carrying_problems(sig, b.quantity) == []


def test_every_physical_signal_of_the_contract_is_checked():
    checked = {(b.message, b.signal) for b in REAL.values()}
    assert checked == {
        ("SENSOR_FRAME", "ClutchPosition"), ("SENSOR_FRAME", "ChamberPressure"), ("SENSOR_FRAME", "SupplyPressure"),
        ("SENSOR_FRAME", "ValveCurrent"), ("VALVE_COMMAND", "CurrentDemand"), ("ECU_STATUS", "PositionRef"),
        ("ECU_STATUS", "PressureRef"), ("PLANT_TRUTH_1", "TruePosition"), ("PLANT_TRUTH_1", "TrueVelocity"),
        ("PLANT_TRUTH_1", "LinePressure"), ("PLANT_TRUTH_1", "TrueChamberPressure"), ("PLANT_TRUTH_2", "SpoolPosition"),
        ("PLANT_TRUTH_2", "ValveFlow"), ("PLANT_TRUTH_2", "ActuatorFlow"), ("PLANT_TRUTH_2", "TrueCoilCurrent"),
        ("SHIFT_REQUEST", "ShiftTime")}


def test_the_check_fails_a_narrowed_signal():
    import copy

    sig = copy.deepcopy(DB.get_message_by_name("SENSOR_FRAME").get_signal_by_name("ClutchPosition"))
    sig.maximum = 0.012
    assert any("declared range" in p for p in carrying_problems(sig, REAL["clutch_position"].quantity))


def test_declared_range_fits_in_the_bits():
    for m in DB.messages:
        for s in m.signals:
            if s.is_float:
                continue
            rep_lo, rep_hi = representable(s)
            assert rep_lo - 1e-12 <= s.minimum and s.maximum <= rep_hi + abs(rep_hi) * 1e-9, f"{m.name}.{s.name}"


def test_nodes_bitrate_and_identifiers():
    assert {n.name for n in DB.nodes} == {"BENCH", "ECU", "PLANT"}
    assert contract.bitrate(DB) == 1_000_000
    for m in DB.messages:
        assert not m.is_extended_frame and m.frame_id <= 0x7FF
        assert not m.is_fd and m.length <= 8


#: saturating counts of the status frames (no unit, no value table)
COUNTS = {"CommandTimeouts", "CommandE2EErrors", "PlantFramesRejected", "PlantValuesClipped", "EcuFramesRejected",
          "EcuValuesClipped"}


def test_every_message_and_signal_is_commented_and_enumerations_have_tables():
    for m in DB.messages:
        assert m.comment, m.name
        for s in m.signals:
            assert s.comment, f"{m.name}.{s.name}"
            if s.length <= 4 and not s.name.endswith(("Counter", "Crc")) and s.name not in COUNTS:
                assert s.choices, f"{m.name}.{s.name} looks enumerated but has no value table"
            if s.unit is None or s.unit == "":
                assert s.choices or s.name.endswith(("Counter", "Crc", "Id")) or s.name in COUNTS | {
                    "FaultValue", "FaultSeed", "StatusRequestId", "ShiftRequestId", "SyncPhase", "AckPlantPhase",
                    "AckEcuPhase",
                }, f"{m.name}.{s.name} has neither a unit nor a value table"


def test_periodic_messages_have_cycle_times():
    periodic = {"SENSOR_FRAME", "VALVE_COMMAND", "ECU_STATUS", "PLANT_TRUTH_1", "PLANT_TRUTH_2", "PLANT_STATUS"}
    for m in DB.messages:
        # Vector's GenMsgSendType value list (the one canmatrix maps ARXML timings to)
        assert m.send_type == contract.attribute(m, "GenMsgSendType"), m.name
        if m.name in periodic:
            assert m.cycle_time and m.cycle_time > 0, m.name
            assert m.send_type == "cyclicX", m.name
        else:
            assert not m.cycle_time and m.send_type == "spontanX", m.name


def test_required_directions():
    expect = {
        "SENSOR_FRAME": ("PLANT", "ECU"),
        "VALVE_COMMAND": ("ECU", "PLANT"),
        "SHIFT_REQUEST": ("BENCH", "ECU"),
        "ECU_STATUS": ("ECU", "BENCH"),
        "PLANT_TRUTH_1": ("PLANT", "BENCH"),
        "PLANT_TRUTH_2": ("PLANT", "BENCH"),
        "PLANT_CONFIG": ("BENCH", "PLANT"),
        "PLANT_FAULT": ("BENCH", "PLANT"),
        "LOCKSTEP_SYNC": ("BENCH", "ECU"),
    }
    for name, (sender, receiver) in expect.items():
        m = DB.get_message_by_name(name)
        assert m.senders == [sender], name
        assert any(receiver in s.receivers for s in m.signals), name
    sync = DB.get_message_by_name("LOCKSTEP_SYNC")
    assert all({"ECU", "PLANT"} <= set(s.receivers) for s in sync.signals)


def test_e2e_messages_follow_profile_1_layout():
    for name in ("SENSOR_FRAME", "VALVE_COMMAND"):
        m = DB.get_message_by_name(name)
        assert contract.attribute(m, "E2EProfile") == "P01"
        data_id = contract.attribute(m, "E2EDataID")
        assert 0 < data_id < 65536
        places = {(s.start, s.length) for s in m.signals}
        assert (0, 8) in places and (8, 4) in places
    ids = [contract.attribute(DB.get_message_by_name(n), "E2EDataID") for n in ("SENSOR_FRAME", "VALVE_COMMAND")]
    assert len(set(ids)) == 2


def test_sensor_frame_is_one_tightly_packed_frame():
    m = DB.get_message_by_name("SENSOR_FRAME")
    assert m.length == 8
    assert sum(s.length for s in m.signals) == 64


def test_dbc_is_found_through_the_installed_package(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert contract.dbc_path().is_file()
    contract.load_database.cache_clear()
    assert contract.load_database().get_message_by_name("SENSOR_FRAME")


def test_worst_case_frame_bits():
    assert frame_bits_worst_case(8) == 135
    assert frame_bits_worst_case(0) == 55
    assert frame_bits_worst_case(4) == 95


def test_bus_load_at_one_ms_is_below_saturation_and_scales_with_ts():
    total_1ms = sum(m.load for m in bus_load(periods_for_sampling(1e-3)))
    total_10ms = sum(m.load for m in bus_load(periods_for_sampling(10e-3)))
    assert total_10ms < total_1ms < 1.0
    sensor_cmd = [m for m in bus_load(periods_for_sampling(0.2e-3)) if m.name in ("SENSOR_FRAME", "VALVE_COMMAND")]
    assert math.isclose(sum(m.load for m in sensor_cmd), (135 + 95) / 0.2e-3 / 1e6)
