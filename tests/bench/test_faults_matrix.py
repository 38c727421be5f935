"""``clutch-bench faults``: a small matrix end to end, its files, and verdicts that can fail.

The cases run serially in this process (``--jobs 1``), so a test can break the soft ECU's reaction
and see the matrix fail it.
"""

from __future__ import annotations

import csv
import xml.etree.ElementTree as ET

import pytest

from bench.cli import main
from bench.faults.cases import builtin_cases, load_matrix, select
from hil_common.errors import ConfigError
from soft_ecu.ecu_logic import ClutchEcu, EcuState


def run_matrix(tmp_path, *names, extra=()):
    out = tmp_path / "matrix"
    code = main(["faults", *names, "--jobs", "1", "--out", str(out), *extra])
    rows = {r["fault"]: r for r in csv.DictReader((out / "faults.csv").open(encoding="utf-8"))}
    return code, out, rows


def test_a_small_matrix_runs_end_to_end_and_its_files_parse(tmp_path):
    code, out, rows = run_matrix(tmp_path, "bus.sensor_frame.bad_crc", "plant.supply_step",
                                 "bus.sensor_frame.delay_small")
    assert code == 0
    # the healthy baseline first, then the matrix's order (plant cases before bus cases)
    assert list(rows) == ["healthy", "plant.supply_step", "bus.sensor_frame.delay_small", "bus.sensor_frame.bad_crc"]
    crc = rows["bus.sensor_frame.bad_crc"]
    assert crc["verdict"] == "pass" and crc["expected"] == crc["detected"] == "SENSOR_E2E"
    assert 0 <= float(crc["t_detect_ms"]) <= float(crc["deadline_ms"]) == pytest.approx(6.0)
    assert crc["reaction"].startswith("DRIVER_OFF: driver off")
    supply = rows["plant.supply_step"]
    assert supply["detected"] == "SUPPLY_LOW" and supply["verdict"] == "pass"
    assert rows["healthy"]["verdict"] == "pass" and rows["healthy"]["detected"] == ""
    # the healthy run is every case's baseline: the deviation is zero for itself, not for a fault
    assert float(crc["degradation_rms_mm"]) > 0.5
    suite = ET.parse(out / "faults.junit.xml").getroot()
    assert suite.get("tests") == "4" and suite.get("failures") == "0" and suite.get("skipped") == "1"
    names = {c.get("name"): c for c in suite.iter("testcase")}
    assert names["bus.sensor_frame.delay_small"].find("skipped") is not None
    text = (out / "faults.md").read_text(encoding="utf-8")
    assert "| bus.sensor_frame.bad_crc | SENSOR_E2E | SENSOR_E2E |" in text
    assert "## Not observable by the ECU" in text and "bus.sensor_frame.delay_small" in text


def test_a_fault_the_ecu_cannot_observe_is_reported_as_such_not_as_a_failure(tmp_path):
    code, out, rows = run_matrix(tmp_path, "bus.sensor_frame.drop_rate")
    row = rows["bus.sensor_frame.drop_rate"]
    assert code == 0
    assert row["verdict"] == "not observable" and row["detected"] == "" and row["expected"] == ""
    assert "OKSOMELOST" in row["expectation_source"]


def test_a_bad_reaction_fails_its_verdict(tmp_path, monkeypatch):
    """An ECU that reports the fault but keeps driving the valve open fails the matrix (exit 1)."""
    honest = ClutchEcu.sample

    def keeps_driving(self, *args, **kwargs):
        current = honest(self, *args, **kwargs)
        if self.state == EcuState.FAULT:
            self.driver_enable, self.i_out = True, 1.2
            return 1.2
        return current

    monkeypatch.setattr(ClutchEcu, "sample", keeps_driving)
    code, out, rows = run_matrix(tmp_path, "bus.sensor_frame.drop_all")
    row = rows["bus.sensor_frame.drop_all"]
    assert code == 1
    assert row["detected"] == "SENSOR_TIMEOUT" and row["verdict"] == "fail"
    assert "expected off" in row["reasons"]
    suite = ET.parse(out / "faults.junit.xml").getroot()
    failed = [c.get("name") for c in suite.iter("testcase") if c.find("failure") is not None]
    assert failed == ["bus.sensor_frame.drop_all"]


def test_a_wrong_code_fails_its_verdict(tmp_path):
    matrix = tmp_path / "m.toml"
    matrix.write_text('[[case]]\nname = "mislabelled"\nbus_fault = { kind = "bad_crc", message = "SENSOR_FRAME" }\n'
                      'expect = "SENSOR_TIMEOUT"\n', encoding="utf-8")
    code, out, rows = run_matrix(tmp_path, extra=("--matrix", str(matrix)))
    assert code == 1
    assert rows["mislabelled"]["reasons"].startswith("code SENSOR_E2E, expected SENSOR_TIMEOUT")


def test_the_builtin_matrix_has_at_least_25_faults_plant_and_bus():
    cases = builtin_cases()
    injected = [c for c in cases if c.injected]
    assert len(injected) >= 25
    assert {c.group for c in injected} >= {"sensor", "plant", "bus"}
    assert len({c.name for c in cases}) == len(cases)
    kinds = {c.bus_fault["kind"] for c in injected if c.bus_fault}
    assert kinds == {"drop", "drop_burst", "delay", "bad_crc", "counter_freeze", "counter_jump", "wrong_length",
                     "reorder", "silent", "babble"}


def test_subsets_by_glob_and_bad_names(tmp_path):
    cases = builtin_cases()
    assert [c.name for c in select(cases, ["bus.sensor_frame.drop_*"])] == [
        "bus.sensor_frame.drop_burst", "bus.sensor_frame.drop_all", "bus.sensor_frame.drop_rate"]
    with pytest.raises(ConfigError, match="nope"):
        select(cases, ["nope.*"])
    bad = tmp_path / "bad.toml"
    bad.write_text('[[case]]\nname = "x"\nbus_fault = { kind = "drop", message = "SENSOR_FRAME" }\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"case\[0\]\.expect"):
        load_matrix(str(bad))


def test_bad_input_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "never"
    assert main(["faults", "no-such-case", "--out", str(out)]) == 2
    assert main(["faults", "--jobs", "0", "--out", str(out)]) == 2
    assert not out.exists()


def _mapping_with(tmp_path, table: str):
    from hil_common.mapping import mappings_dir

    text = (mappings_dir() / "clutch.toml").read_text(encoding="utf-8")
    path = tmp_path / "ecu.toml"
    dbc = (mappings_dir() / "clutch.toml").parent.parent / "clutch.dbc"
    path.write_text(text.replace('catalogue = "../clutch.dbc"', f'catalogue = "{dbc.as_posix()}"') + "\n" + table,
                    encoding="utf-8")
    return path


def test_a_mapping_carries_the_ecus_fault_codes(tmp_path):
    from bench.commands.faults_cmd import fault_codes_of
    from hil_common.mapping import MappingError, load_mapping

    path = _mapping_with(tmp_path, '[fault_codes]\nSUPPLY_STEP = 0x21\n"bus.sensor_frame.drop_all" = 16\n')
    assert load_mapping(path).fault_codes == {"SUPPLY_STEP": 0x21, "bus.sensor_frame.drop_all": 16}
    assert fault_codes_of(builtin_cases(), {"mapping": str(path)}) == {"SUPPLY_STEP": 33, "bus.sensor_frame.drop_all": 16}
    bad = _mapping_with(tmp_path, '[fault_codes]\nSUPPLY_STEP = -1\n')
    with pytest.raises(MappingError, match=r"\[fault_codes\] SUPPLY_STEP"):
        load_mapping(bad)
    unknown = _mapping_with(tmp_path, '[fault_codes]\nNO_SUCH_FAULT = 3\n')
    with pytest.raises(ConfigError, match="NO_SUCH_FAULT"):
        fault_codes_of(builtin_cases(), {"mapping": str(unknown)})


def test_real_ecu_expectations_come_from_the_fault_codes():
    from bench.faults.expect import real_ecu, soft_ecu
    from bench.scenario import from_dict

    case = select(builtin_cases(), ["plant.supply_step"])[0]
    scenario = from_dict(case.scenario())
    got = real_ecu(case, scenario, {"SUPPLY_STEP": 0x21})
    assert got.code_value == 0x21 and got.deadline_s == soft_ecu(case, scenario).deadline_s
    assert real_ecu(case, scenario, {}).code is None  # not listed: not observable for that ECU


def test_a_production_ecus_codes_are_read_as_its_signal_values():
    from bench.faults.judge import _detection, fault_codes
    from bench.metrics import decode_frames
    from bench.recorder import Frame
    from hil_common.enums import FaultCode
    from hil_common.mapping import project_mapping

    mapping = project_mapping()
    encoder = mapping.encoder("ECU_STATUS")
    fid = mapping.messages["ECU_STATUS"].frame_id
    base = {"ecu_state": 1, "position_ref": 0.0, "pressure_ref": 0.0, "status_request_id": 1, "valve_saturated": 0}
    frames = [Frame(k * 1e-3, fid, encoder.encode({**base, "fault_code": FaultCode.SENSOR_TIMEOUT if k >= 3 else 0}))
              for k in range(6)]
    t, codes = fault_codes(decode_frames(frames, mapping=mapping), frames, mapping, raw=True)
    assert codes == ["NONE"] * 3 + [int(FaultCode.SENSOR_TIMEOUT)] * 3
    assert _detection((t, codes), 0.001, True) == (None, int(FaultCode.SENSOR_TIMEOUT), pytest.approx(0.002))
