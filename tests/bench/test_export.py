"""``clutch-bench export``: the decoded signals read back equal cantools' decoding of the same frames.

The reference is independent of the bench's log layer: the run's ``bus.blf`` read by
python-can's ``can.LogReader`` and decoded frame by frame by cantools with the DBC loaded afresh.
"""

from __future__ import annotations

import csv
import json
import sys

import can
import cantools
import pytest

from bench.cli import main
from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict
from hil_common.bus import embedded_settings
from hil_common.contract import dbc_path

import foreign_logs as foreign

DB = cantools.database.load_file(str(dbc_path()))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    scenario = from_dict({"name": "short", "lead_in": 0.05, "ecu": {"Ts": 0.002},
                          "shift": [{"command": "full", "T": 0.25, "dwell": 0.05}]})
    result = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path_factory.mktemp("logs"))).run()
    assert result.passed
    return result


def _cantools(run, names: bool) -> dict[str, tuple[list[float], list[dict]]]:
    """Per message: frame times from the log's start and cantools' decoding, from python-can's BLF reader."""
    reader = can.LogReader(str(run.run_dir / "bus.blf"))
    reader.start_timestamp = 0.0  # offsets from the header's start, not epoch + offset (0.2 us steps today)
    out: dict[str, tuple[list, list]] = {}
    for msg in reader:
        message = DB.get_message_by_frame_id(msg.arbitration_id)
        times, rows = out.setdefault(message.name, ([], []))
        times.append(msg.timestamp)
        rows.append(message.decode(bytes(msg.data), decode_choices=names))
    return out


def _export(capsys, *args) -> tuple[int, str, str]:
    code = main(["export", *map(str, args)])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("choices", ["names", "numbers"])
def test_csv_export_reads_back_as_cantools_decodes_the_frames(run, tmp_path, capsys, choices):
    code, out, _ = _export(capsys, run.run_dir, "--format", "csv", "--choices", choices, "--out", tmp_path / "x")
    assert code == 0 and "frames not used: none" in out
    reference = _cantools(run, names=choices == "names")
    manifest = json.loads((tmp_path / "x" / "signals.json").read_text())
    assert set(manifest["messages"]) == set(reference) and manifest["layout"].startswith("one file per message")
    for name, (times, rows) in reference.items():
        message = DB.get_message_by_name(name)
        with open(tmp_path / "x" / f"{name}.csv", newline="") as file:
            table = list(csv.reader(file))
        header = [f"{name}.{s.name}" + (f" [{s.unit}]" if s.unit else "") for s in message.signals]
        assert table[0] == ["time [s]"] + header
        assert len(table) - 1 == len(times) == manifest["messages"][name]["rows"]
        for line, t, row in zip(table[1:], times, rows):
            assert float(line[0]) == pytest.approx(t, rel=1e-15, abs=1e-15)  # BLF: whole nanoseconds
            for cell, s in zip(line[1:], message.signals):
                value = row[s.name]
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    assert float(cell) == value, (name, s.name)  # exact: the shortest repr round-trips
                else:
                    assert cell == str(value), (name, s.name)
    status = next(c for c in manifest["messages"]["ECU_STATUS"]["columns"] if c["name"] == "ECU_STATUS.EcuState")
    assert status["choices"]["0"] and status["unit"] == ""
    if choices == "names":
        assert "ENGAGED" in (tmp_path / "x" / "ECU_STATUS.csv").read_text()


def test_parquet_export_reads_back_with_units_in_its_metadata(run, tmp_path, capsys):
    import pyarrow.parquet as pq  # the parquet extra (the test extra holds it)

    code, _, _ = _export(capsys, run.run_dir, "--format", "parquet", "--out", tmp_path / "p")
    assert code == 0
    for name, (times, rows) in _cantools(run, names=True).items():
        table = pq.read_table(tmp_path / "p" / f"{name}.parquet")
        message = DB.get_message_by_name(name)
        assert table.column_names == ["time"] + [f"{name}.{s.name}" for s in message.signals]
        assert table.schema.field("time").metadata == {b"unit": b"s"}
        about = json.loads(table.schema.metadata[b"clutch-bench"])
        assert about["message"] == name and about["frame_id"] == message.frame_id and about["complete"]
        assert table.column("time").to_pylist() == pytest.approx(times, rel=1e-15, abs=1e-15)
        for s in message.signals:
            column = f"{name}.{s.name}"
            assert table.schema.field(column).metadata[b"unit"] == (s.unit or "").encode()
            got = table.column(column).to_pylist()
            want = [row[s.name] for row in rows]
            assert got == [v if isinstance(v, (int, float)) else str(v) for v in want], column


def test_export_of_another_tools_log_and_its_default_folder(run, tmp_path, capsys):
    frames = [f for f in _frames_of(run)]
    capture = foreign.write_candump(tmp_path / "capture.log", foreign.messages(frames, foreign.EPOCH, wall_clock=True))
    code, out, _ = _export(capsys, "--log", capture)
    folder = tmp_path / "capture-signals"
    assert code == 0 and (folder / "SENSOR_FRAME.csv").is_file()
    ours = (run.run_dir / "signals")
    assert _export(capsys, run.run_dir)[0] == 0  # the run folder's default: RUN_DIR/signals
    for name in ("SENSOR_FRAME", "ECU_STATUS", "SHIFT_REQUEST"):  # timed by the lockstep ticks: the run's own table
        assert (folder / f"{name}.csv").read_text() == (ours / f"{name}.csv").read_text()
    manifest = json.loads((folder / "signals.json").read_text())
    assert manifest["source"]["format"] == "candump -L" and manifest["source"]["time_base"] == "lockstep"


def test_an_incomplete_log_is_exported_up_to_where_it_is_good(run, tmp_path, capsys):
    capture = foreign.write_candump(tmp_path / "capture.log", foreign.messages(_frames_of(run), foreign.EPOCH))
    lines = capture.read_text().splitlines()
    capture.write_text("\n".join(lines[:1000]) + "\n" + lines[1000][:12])
    code, _, err = _export(capsys, "--log", capture, "--out", tmp_path / "x")
    manifest = json.loads((tmp_path / "x" / "signals.json").read_text())
    assert code == 4 and "line 1001 is cut short" in err
    assert sum(m["rows"] for m in manifest["messages"].values()) == 1000 and not manifest["source"]["complete"]


def test_unusable_frames_are_counted_in_the_manifest_and_stale_files_removed(run, tmp_path, capsys):
    msgs = foreign.messages(_frames_of(run)[:40], foreign.EPOCH)
    msgs += [can.Message(timestamp=foreign.EPOCH + 1, arbitration_id=0x7AB, data=bytes(2), is_extended_id=False),
             can.Message(timestamp=foreign.EPOCH + 1, arbitration_id=0x100, data=bytes(3), is_extended_id=False)]
    folder = tmp_path / "x"
    folder.mkdir()
    (folder / "PLANT_FAULT.csv").write_text("an earlier export\n")
    capture = foreign.write_candump(tmp_path / "capture.log", msgs)
    code, out, _ = _export(capsys, "--log", capture, "--out", folder)
    manifest = json.loads((folder / "signals.json").read_text())
    assert code == 0 and not (folder / "PLANT_FAULT.csv").exists()
    assert manifest["not_used"]["unknown_ids"] == {"0x7ab": 1} and manifest["not_used"]["wrong_length"] == {
        "SENSOR_FRAME": 1}
    assert "1 with ids not in the catalogue (0x7ab: 1); 1 of the wrong length (SENSOR_FRAME: 1)" in out


def test_parquet_without_pyarrow_is_a_usage_error(run, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    code, _, err = _export(capsys, run.run_dir, "--format", "parquet", "--out", tmp_path / "p")
    assert code == 2 and "needs pyarrow" in err and not (tmp_path / "p").exists()


def _frames_of(run):
    from bench.recorder import read_bus_log

    import foreign_logs
    from bench.report import load_run_scenario

    tick_s = load_run_scenario(run.run_dir).lockstep_tick_s  # as a capture of a run with node processes holds them
    return foreign_logs.with_lockstep_syncs(read_bus_log(run.run_dir / "bus.asc").frames, tick_s)
