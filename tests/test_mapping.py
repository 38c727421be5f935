"""Mapping files: the project's catalogue is one mapping among others, and every way a mapping
can fail to fit its catalogue is one line naming the file, the message and the signal, all at once."""

import re
from pathlib import Path

import pytest

from hil_common import contract
from hil_common.catalogue import CatalogueError
from hil_common.mapping import PLANT_STEP_S, MappingError, default_mapping_path, load_mapping, project_mapping
from hil_common.quantities import ECU_STATES, FAULT_CODES, GROUPS, NO_YES, OFF_ON, QUANTITIES, SHIFT_COMMANDS
from plant_emulator.config import PlantConfig
from soft_ecu.ecu_logic import EcuState, FaultCode, ShiftCommand

ROOT = Path(__file__).parents[1]
SUPPLIER_DBC = ROOT / "dbc" / "examples" / "supplier_ecu.dbc"
SUPPLIER_ARXML = ROOT / "dbc" / "examples" / "supplier_ecu.arxml"
SUPPLIER_MAPPING = (ROOT / "dbc" / "mappings" / "supplier_ecu.toml").read_text()


def _problems(tmp_path, mapping: str = SUPPLIER_MAPPING, catalogue: Path | None = SUPPLIER_DBC, dbc_edit=None):
    """The problem lines of a mapping (and optionally an edited copy of the supplier DBC)."""
    if dbc_edit is not None:
        old, new = dbc_edit
        text = SUPPLIER_DBC.read_text()
        assert old in text, old
        catalogue = tmp_path / "supplier_edited.dbc"
        catalogue.write_text(text.replace(old, new))
    path = tmp_path / "mapping.toml"
    path.write_text(mapping)
    with pytest.raises(MappingError) as err:
        load_mapping(path, catalogue)
    lines = str(err.value).splitlines()
    # each line names the file it is about: the mapping, or the catalogue (frame-level problems)
    assert lines == err.value.problems and all(line.startswith((f"{path}: ", f"{catalogue}: ")) for line in lines)
    return lines


def _edit(old: str, new: str, text: str = SUPPLIER_MAPPING) -> str:
    assert old in text, old
    return text.replace(old, new)


def _one(lines: list[str], *parts: str) -> str:
    hits = [line for line in lines if all(p in line for p in parts)]
    assert len(hits) == 1, (parts, lines)
    return hits[0]


def test_the_project_catalogue_is_one_mapping_among_others():
    m = project_mapping()
    assert m.path == default_mapping_path() and m.catalogue.ecu.path.name == "clutch.dbc"
    assert not m.absent and set(m.bindings) == set(QUANTITIES)
    assert {q: (b.message, b.signal) for q, b in m.bindings.items() if b.quantity.group == "sensors"} == {
        "clutch_position": ("SENSOR_FRAME", "ClutchPosition"), "chamber_pressure": ("SENSOR_FRAME", "ChamberPressure"),
        "supply_pressure": ("SENSOR_FRAME", "SupplyPressure"), "valve_current": ("SENSOR_FRAME", "ValveCurrent")}
    sensors = m.messages["SENSOR_FRAME"]
    assert (sensors.period_s, sensors.e2e.profile, sensors.e2e.data_id, sensors.e2e.source) == (
        1e-3, 1, 0x1100, "the DBC (E2E attributes)")
    assert sensors.e2e_signals == ("SensorCrc", "SensorCounter") and sensors.sender == "PLANT"
    assert m.messages["ECU_STATUS"].alive_counter == ("StatusCounter", 16)
    assert sorted(m.catalogue.own) == ["LOCKSTEP_ACK_ECU", "LOCKSTEP_ACK_PLANT", "LOCKSTEP_SYNC", "PLANT_CONFIG",
                                       "PLANT_FAULT", "PLANT_STATUS"]
    assert [s.name for s in m.sent_by("BENCH")] == ["SHIFT_REQUEST"]
    assert [s.name for s in m.received_by("PLANT")] == ["VALVE_COMMAND"]
    assert [s.name for s in m.received_by("ECU")] == ["SENSOR_FRAME", "SHIFT_REQUEST"]
    assert [s.name for s in m.received_by("BENCH")] == ["SENSOR_FRAME", "VALVE_COMMAND", "ECU_STATUS",
                                                        "PLANT_TRUTH_1", "PLANT_TRUTH_2"]
    for name in m.messages:  # the roles are the project DBC's senders and receivers
        message = contract.load_database().get_message_by_name(name)
        assert {n for n in ("PLANT", "ECU", "BENCH") if name in {x.name for x in m.received_by(n)}} == {
            r for sig in message.signals for r in sig.receivers}, name
        assert [m.messages[name].sender] == message.senders


def test_the_supplier_mapping_resolves_and_says_what_is_absent():
    m = load_mapping(ROOT / "dbc" / "mappings" / "supplier_ecu.toml")
    assert m.absent == {"pressure_ref"} and not m.available("pressure_ref") and m.available("clutch_position")
    with pytest.raises(KeyError, match="pressure_ref.*absent.*supplier_ecu.toml"):
        m.binding("pressure_ref")
    b = m.binding("clutch_position")
    assert (b.message, b.signal, b.conversion.gain, b.conversion.offset) == ("CSC_PosPress", "ActStroke", -1e-3, 0.012)
    assert m.binding("ecu_state").to_bench == {0: 0, 8: 0, 1: 1, 2: 2, 3: 3, 4: 4, 6: 5, 7: 5}
    assert m.binding("fault_code").to_bench[0x40] == -1  # OTHER: INTERNAL has no bench name
    assert m.binding("request_id").modulo == 16 and m.binding("status_request_id").pages == (0,)
    status = m.messages["CSC_Status"]
    assert (status.multiplexer, status.pages, status.constants) == ("StatPage", (0, 1), {"CoilTemp": 25.0})
    cmd = m.messages["CSC_ValveCmd"]
    assert (cmd.e2e.profile, cmd.e2e.offset_bits, cmd.e2e.data_id_mode, cmd.is_extended) == (11, 16, "NIBBLE", True)
    assert cmd.e2e_signals == ("VC_Crc", "VC_AliveCtr", "VC_DataIdNibble")
    assert [s.name for s in m.messages_of("truth")] == ["PLANT_TRUTH_1", "PLANT_TRUTH_2"]  # the bench's own
    assert m.messages["PLANT_TRUTH_1"].file == contract.dbc_path()


def test_the_fd_mapping_puts_sensors_and_truth_in_one_fd_frame():
    m = load_mapping(catalogue=ROOT / "dbc" / "clutch_fd.dbc")
    assert m.path.name == "clutch_fd.toml"
    frame = m.messages["SENSOR_TRUTH"]
    assert (frame.is_fd, frame.bitrate_switch, frame.length, frame.groups) == (True, True, 32, ("sensors", "truth"))
    assert (frame.e2e.profile, frame.e2e.length, frame.e2e.data_id) == (6, 32, 0x1100)
    assert "PLANT_TRUTH_1" not in {x.name for x in m.catalogue.messages}


def test_plant_step_and_enumerations_come_from_one_place():
    assert PLANT_STEP_S == PlantConfig().h
    db = contract.load_database()
    tables = {"ecu_state": ("ECU_STATUS", "EcuState"), "fault_code": ("ECU_STATUS", "FaultCode"),
              "shift_command": ("SHIFT_REQUEST", "ShiftCommand"), "driver_enable": ("VALVE_COMMAND", "DriverEnable"),
              "valve_saturated": ("ECU_STATUS", "ValveSaturated")}
    for q, (message, signal) in tables.items():
        choices = db.get_message_by_name(message).get_signal_by_name(signal).choices
        assert {str(v): int(k) for k, v in choices.items()} == QUANTITIES[q].codes, q
    assert ECU_STATES == {e.name: int(e) for e in EcuState}
    assert FAULT_CODES == {e.name: int(e) for e in FaultCode}
    assert SHIFT_COMMANDS == {e.name: int(e) for e in ShiftCommand}
    assert OFF_ON == {"OFF": 0, "ON": 1} and NO_YES == {"NO": 0, "YES": 1}
    assert set(q.group for q in QUANTITIES.values()) == set(GROUPS)


def test_a_mapped_message_or_signal_missing(tmp_path):
    lines = _problems(tmp_path, _edit('message = "CSC_SupplyCoil", signal = "SupplyPress"',
                                      'message = "CSC_Supply", signal = "SupplyPress"'))
    _one(lines, "[sensors] supply_pressure", "message CSC_Supply ", f"catalogue {SUPPLIER_DBC}")
    lines = _problems(tmp_path, _edit('signal = "CoilCurr"', 'signal = "CoilCurrent"'))
    _one(lines, "[sensors] valve_current", f"message CSC_SupplyCoil of {SUPPLIER_DBC} has no signal CoilCurrent")


def test_a_signal_that_cannot_carry_the_physical_range(tmp_path):
    lines = _problems(tmp_path, dbc_edit=(' SG_ ChmbPress : 47|16@0- (0.01,0) [-50|300] "bar" CSC',
                                          ' SG_ ChmbPress : 47|16@0- (0.1,0) [-50|300] "bar" CSC'))
    _one(lines, "[sensors] chamber_pressure -> message CSC_PosPress signal ChmbPress",
         "resolution 10000 Pa is coarser than the 1000 Pa chamber_pressure needs")
    lines = _problems(tmp_path, dbc_edit=('[-2|30.7675] "mm"', '[0|10] "mm"'))
    line = _one(lines, "[sensors] clutch_position -> message CSC_PosPress signal ActStroke", "declared range")
    assert "[0.002, 0.012] m does not cover [-0.0006, 0.0126] m" in line
    lines = _problems(tmp_path, dbc_edit=(' SG_ VlvCurrReq : 7|16@0+ (0.1,0) [0|3000] "mA" SNS',
                                          ' SG_ VlvCurrReq : 7|14@0+ (0.1,0) [0|1600] "mA" SNS'))
    _one(lines, "[commands] current_demand -> message CSC_ValveCmd signal VlvCurrReq", "declared range")
    _one(lines, "[commands] current_demand -> message CSC_ValveCmd signal VlvCurrReq", "representable range")


def test_a_period_that_does_not_fit_the_plant_step(tmp_path):
    lines = _problems(tmp_path, _edit("[messages.CSC_PosPress]\n", "[messages.CSC_PosPress]\nperiod = 0.000105\n"))
    _one(lines, "message CSC_PosPress", "period 0.000105 s is not a multiple of the plant step 1e-05 s")
    lines = _problems(tmp_path, dbc_edit=('BA_ "GenMsgCycleTime" BO_ 2566852641 10;\n', ""))
    _one(lines, "message CSC_SupplyCoil", "no period")


def test_duplicate_identifiers(tmp_path):
    extra = 'BO_ 2566852640 CSC_Extra: 8 CSC\n SG_ Extra : 0|8@1+ (1,0) [0|255] "" TCU\n\n'
    lines = _problems(tmp_path, dbc_edit=("BO_ 2566852641 CSC_SupplyCoil", extra + "BO_ 2566852641 CSC_SupplyCoil"))
    _one(lines, f"{tmp_path / 'supplier_edited.dbc'}: message CSC_Extra has the identifier 0x18FF1020x of message "
         "CSC_PosPress")


def test_a_quantity_mapped_twice_or_in_the_wrong_table(tmp_path):
    text = _edit("[commands]\n", '[commands]\nclutch_position = { message = "CSC_PosPress", signal = "ActStroke" }\n')
    lines = _problems(tmp_path, text)
    _one(lines, "[commands] clutch_position", "is a sensors quantity: map it under [sensors]")
    _one(lines, "[commands] clutch_position", "mapped twice (also under [sensors])")
    text = _edit('message = "CSC_PosPress", signal = "ChmbPress", unit = "bar"',
                 'message = "CSC_SupplyCoil", signal = "SupplyPress", unit = "kPa"')
    _one(_problems(tmp_path, text), "[sensors] supply_pressure -> message CSC_SupplyCoil signal SupplyPress",
         "the signal already carries chamber_pressure")


def test_value_maps_naming_unknown_states_or_leaving_ecu_values_out(tmp_path):
    lines = _problems(tmp_path, _edit('ENGAGED = "READY"', 'BROKEN = "READY"'))
    _one(lines, "[status] ecu_state -> message CSC_Status signal OpState",
         "value map names 'BROKEN', not one of the bench's")
    _one(lines, "signal OpState", "the ECU's value 1 'READY' has no bench name")
    lines = _problems(tmp_path, _edit('INIT = ["STANDBY", "CALIBRATING"]', 'INIT = ["STANDBY", "CALIBRATION"]'))
    _one(lines, "signal OpState", "INIT = 'CALIBRATION' is not a value of the signal")
    _one(lines, "signal OpState", "the ECU's value 8 'CALIBRATING' has no bench name")
    lines = _problems(tmp_path, _edit('OPEN = "DISENGAGED"', 'OPEN = "READY"'))
    _one(lines, "signal OpState", "ECU value 'READY' is given to both ENGAGED and OPEN")


def test_units_and_signs(tmp_path):
    lines = _problems(tmp_path, _edit('signal = "ChmbPress", unit = "bar"', 'signal = "ChmbPress", unit = "kPa"'))
    _one(lines, "signal ChmbPress", "the mapping says 'kPa' but the catalogue's signal is in 'bar'")
    lines = _problems(tmp_path, _edit('signal = "ChmbPress", unit = "bar"', 'signal = "ChmbPress", unit = "mm"'))
    _one(lines, "signal ChmbPress", "unit 'mm' is not a Pa unit")
    lines = _problems(tmp_path, _edit("sign = -1", "sign = -2"))
    _one(lines, "[sensors] clutch_position", "sign must be 1 or -1")
    text = _edit('signal = "CoilCurr", unit = "mA"', 'signal = "CoilCurr"')
    lines = _problems(tmp_path, text, dbc_edit=('[-3000|3000] "mA" CSC', '[-3000|3000] "milliamps" CSC'))
    _one(lines, "signal CoilCurr", "the signal's unit 'milliamps' is not a A unit the bench knows")


def test_absent_and_missing_quantities(tmp_path):
    lines = _problems(tmp_path, _edit('absent = ["pressure_ref"]', 'absent = ["pressure_ref", "clutch_position"]'))
    _one(lines, "absent", "clutch_position cannot be absent")
    lines = _problems(tmp_path, _edit('absent = ["pressure_ref"]', 'absent = ["pressure_ref", "valve_current"]'))
    _one(lines, "[sensors] valve_current", "mapped and also declared absent")
    lines = _problems(tmp_path, _edit('absent = ["pressure_ref"]', "absent = []"))
    _one(lines, "[status] pressure_ref", "neither mapped nor declared absent")


def test_e2e_mapping_and_catalogue_must_agree(tmp_path):
    text = _edit("data_id = 0x0A31", "data_id = 0x0A33")
    lines = _problems(tmp_path, text, SUPPLIER_ARXML)
    _one(lines, f"message CSC_PosPress ({SUPPLIER_ARXML})",
         "e2e data_id: the mapping says 2611, the ARXML (END-TO-END-PROTECTION) says 2609")
    load_mapping_path = tmp_path / "ok.toml"
    load_mapping_path.write_text(text)
    assert load_mapping(load_mapping_path, SUPPLIER_DBC).messages["CSC_PosPress"].e2e.data_id == 0x0A33  # DBC: silent
    lines = _problems(tmp_path, _edit("{ profile = 5, data_id = 0x0A31 }", "{ profile = 5 }"))
    _one(lines, "message CSC_PosPress", "profile 5 needs a data ID")
    lines = _problems(tmp_path, _edit("{ profile = 5, data_id = 0x0A31 }",
                                      "{ profile = 5, data_id = 0x0A31, offset_bits = 24 }"))
    _one(lines, "message CSC_PosPress", "signal ActStroke: carries clutch_position but lies under the E2E header")
    lines = _problems(tmp_path, _edit('data_id_mode = "NIBBLE", offset_bits = 16',
                                      'data_id_mode = "NIBBLE", offset_bits = 16, counter_offset_bits = 32'))
    _one(lines, "message CSC_ValveCmd", "header offset 16 bits, counter offset 32 bits do not fit")


def test_the_bench_own_messages_cannot_be_mapped(tmp_path):
    text = _edit('valve_current = { message = "CSC_SupplyCoil", signal = "CoilCurr", unit = "mA" }',
                 'valve_current = { message = "PLANT_STATUS", signal = "CommandTimeouts", scale = 0.001 }')
    _one(_problems(tmp_path, text), "[sensors] valve_current", "PLANT_STATUS (one of the bench's own messages)")


def test_counters_constants_and_tables(tmp_path):
    lines = _problems(tmp_path, dbc_edit=(' SG_ ReqEcho m0 : 15|4@0+ (1,0) [0|15] "" TCU',
                                          ' SG_ ReqEcho m0 : 15|4@0+ (1,0) [0|7] "" TCU'))
    _one(lines, "[status] status_request_id -> message CSC_Status signal ReqEcho",
         "the echo wraps at 8 but request_id (TCU_ClutchReq.ReqId) wraps at 16")
    lines = _problems(tmp_path, dbc_edit=(' SG_ PosSnsStat : 63|2@0+ (1,0) [0|3] "" CSC',
                                          ' SG_ PosSnsStat : 63|2@0+ (1,0) [1|3] "" CSC'))
    _one(lines, "message CSC_PosPress", "signal PosSnsStat", "give it a constant")
    lines = _problems(tmp_path, _edit("constants = { CmdMode = 0 }", "constants = { CmdMode = 9, Spare = 1 }"))
    _one(lines, "signal CmdMode", "outside [0, 7]")
    _one(lines, "signal Spare", "a constant for a signal the message does not have")
    lines = _problems(tmp_path, _edit("format = 1\n", "format = 1\nmesages = {}\n[messages.NOPE]\nperiod = 0.001\n"))
    _one(lines, "top level", "unknown keys ['mesages']")
    _one(lines, "[messages.NOPE]", "binds no quantity")


def test_every_problem_at_once(tmp_path):
    text = _edit('signal = "CoilCurr"', 'signal = "CoilCurrent"')
    text = _edit('ENGAGED = "READY"', 'BROKEN = "READY"', text)
    text = _edit("[messages.CSC_PosPress]\n", "[messages.CSC_PosPress]\nperiod = 0.000105\n", text)
    lines = _problems(tmp_path, text)
    assert len(lines) >= 4 and len({re.sub(r"\d", "", line) for line in lines}) == len(lines)


def test_files_that_are_not_a_mapping_or_catalogue(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensors\nclutch")
    with pytest.raises(MappingError) as err:
        load_mapping(bad, SUPPLIER_DBC)
    assert str(err.value).startswith(f"{bad}: not a TOML mapping:") and "\n" not in str(err.value)
    with pytest.raises(MappingError, match="no such mapping file"):
        load_mapping(tmp_path / "nope.toml", SUPPLIER_DBC)
    with pytest.raises(CatalogueError, match="x.dbc: no such file"):  # said before the missing mapping
        load_mapping(None, tmp_path / "x.dbc")
    copy = tmp_path / "copy.dbc"
    copy.write_bytes(Path(SUPPLIER_DBC).read_bytes())
    with pytest.raises(MappingError, match="no mapping given"):  # a catalogue without a packaged mapping
        load_mapping(None, copy)
    notes = tmp_path / "notes.dbc"
    notes.write_text("hello\n")
    good = tmp_path / "good.toml"
    good.write_text(SUPPLIER_MAPPING)
    with pytest.raises(CatalogueError, match="notes.dbc: not a valid DBC"):
        load_mapping(good, notes)
    with pytest.raises(MappingError, match="no catalogue"):
        (tmp_path / "nocat.toml").write_text(_edit('catalogue = "../examples/supplier_ecu.dbc"\n', ""))
        load_mapping(tmp_path / "nocat.toml")
