"""``clutch-bench dbc --dbc FILE --mapping FILE``: the resolved mapping and the message list."""

import json
from pathlib import Path

import pytest

from bench.cli import main

ROOT = Path(__file__).parents[2]
SUPPLIER_MAPPING = str(ROOT / "dbc" / "mappings" / "supplier_ecu.toml")
SUPPLIER_ARXML = str(ROOT / "dbc" / "examples" / "supplier_ecu.arxml")


@pytest.fixture
def wide(monkeypatch):
    monkeypatch.setenv("COLUMNS", "220")


def test_dbc_prints_the_resolved_mapping_and_the_messages(capsys, wide):
    assert main(["dbc", "--dbc", SUPPLIER_ARXML, "--mapping", SUPPLIER_MAPPING]) == 0
    out = capsys.readouterr().out
    assert f"catalogue: {SUPPLIER_ARXML} (ARXML)" in out and f"mapping: {SUPPLIER_MAPPING}" in out
    rows = {line.split("│")[2].strip(): line for line in out.splitlines() if line.count("│") == 7}
    assert "CSC_PosPress.ActStroke" in rows["clutch_position"] and "mm (x-0.001) +0.012 m" in rows["clutch_position"]
    assert "P05" in rows["clutch_position"] and "│ 1 " in rows["clutch_position"]
    assert "(page 0)" in rows["ecu_state"] and "FAULT=6" in rows["ecu_state"]
    assert "absent (the ECU's catalogue does not carry them): pressure_ref" in out
    messages = {line.split("│")[2].strip(): line for line in out.splitlines() if line.count("│") == 11}
    assert "0x0CFF2010x" in messages["CSC_ValveCmd"] and "P11 id 0x0B12 NIBBLE @byte 2 len 8" in messages["CSC_ValveCmd"]
    assert "│ bench │" in messages["LOCKSTEP_SYNC"] and "│ ECU   │" in messages["CSC_Status"]
    loads = {line.split("│")[1].strip(): line for line in out.splitlines() if line.count("│") == 6}
    assert "500 kbit/s" in loads["10"] and "69.5%" in loads["10"] and "fits" in loads["10"]  # the matrix's 500 kbit/s
    assert "OVERLOAD" in loads["1"]


def test_dbc_json_carries_the_resolved_mapping(capsys):
    assert main(["dbc", "--mapping", SUPPLIER_MAPPING, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    resolved = doc["resolved"]
    assert resolved["absent"] == ["pressure_ref"] and doc["data_bitrate"] is None and doc["fd_messages"] == []
    at_1ms = next(row for row in doc["bus_load"] if row["ts_s"] == 0.001)
    assert at_1ms["bitrate"] == 500_000 and set(at_1ms["messages"]) >= {"CSC_PosPress", "CSC_ValveCmd", "PLANT_TRUTH_1"}
    # the loop's messages at Ts: both sensor messages and the command, 29-bit: 160 bits each at 1 ms = 96%
    assert at_1ms["messages"]["CSC_SupplyCoil"]["period_s"] == 0.001 and at_1ms["messages"]["CSC_Status"]["period_s"] == 0.01
    assert at_1ms["sensor_and_command"] == pytest.approx(3 * 160 / 1e-3 / 500e3)
    position = resolved["quantities"]["clutch_position"]
    assert (position["message"], position["signal"], position["gain"], position["offset"]) == (
        "CSC_PosPress", "ActStroke", -0.001, 0.012)
    assert resolved["messages"]["CSC_ValveCmd"]["e2e"]["profile"] == 11
    assert resolved["quantities"]["fault_code"]["decoded"]["64"] == "OTHER"
    names = [m["name"] for m in doc["messages"]]
    assert names[:5] == ["CSC_PosPress", "CSC_SupplyCoil", "CSC_ValveCmd", "CSC_Status", "TCU_ClutchReq"]
    assert {m["name"]: m["from"] for m in doc["messages"]}["PLANT_TRUTH_1"] == "bench" and doc["bitrate"] == 500_000


def test_the_project_catalogue_keeps_its_output_and_bus_load(capsys, wide):
    assert main(["dbc", "--ts", "0.002"]) == 0
    plain = capsys.readouterr().out
    assert "mapping:" not in plain and "SENSOR_FRAME" in plain and "53.3%" in plain
    assert main(["dbc", "--dbc", str(ROOT / "dbc" / "clutch.dbc"), "--ts", "0.002"]) == 0
    out = capsys.readouterr().out
    assert "mapping: " in out and "clutch.toml" in out and "53.3%" in out  # the bus-load table, as before
    assert main(["dbc", "--dbc", str(ROOT / "dbc" / "clutch.dbc"), "--json", "--ts", "0.002"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["attributes"]["DBName"] == "clutch_hil" and doc["bus_load"][0]["total"] == pytest.approx(0.533, abs=1e-3)
    assert doc["resolved"]["quantities"]["clutch_position"]["message"] == "SENSOR_FRAME"


def test_bad_catalogues_and_mappings_are_one_line_errors(tmp_path, capsys):
    assert main(["dbc", "--dbc", str(ROOT / "tests" / "catalogues" / "layouts.dbc")]) == 2
    err = capsys.readouterr().err
    assert "layouts.dbc: no mapping given" in err and err.count("\n") == 1
    notes = tmp_path / "notes.dbc"
    notes.write_text("hello = 1\n")
    assert main(["dbc", "--dbc", str(notes), "--mapping", SUPPLIER_MAPPING]) == 2
    err = capsys.readouterr().err
    assert f"{notes}: not a valid DBC communication matrix" in err and err.count("\n") == 1
    broken = tmp_path / "broken.toml"
    broken.write_text(Path(SUPPLIER_MAPPING).read_text().replace('signal = "CoilCurr"', 'signal = "Coil"')
                      .replace('catalogue = "../examples/supplier_ecu.dbc"', f'catalogue = "{ROOT}/dbc/examples/supplier_ecu.dbc"'))
    assert main(["dbc", "--mapping", str(broken)]) == 2
    err = capsys.readouterr().err
    assert f"{broken}: [sensors] valve_current: message CSC_SupplyCoil" in err and "has no signal Coil" in err
