"""``clutch-bench report`` from any tool's log: the run's own verdicts back, the unusable frames counted.

A finished lockstep run is the reference: its live metrics. Rebuilt from its ASC, BLF and MF4,
and from a ``candump -L`` capture (written in candump's form by python-can's
``CanutilsLogWriter``, at wall-clock times, as candump records a lockstep run), the report must
give the very same figures and verdicts. A capture of another epoch, one with frames the bench
cannot use, one without the bench-only messages, and one cut short are judged as the README
says.
"""

from __future__ import annotations

import json
import shutil

import can
import pytest

from bench.cli import main
from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict
from hil_common.bus import embedded_settings
from hil_common.codec import Codec

import foreign_logs as foreign

CODEC = Codec()
SCENARIO = {"name": "short", "lead_in": 0.05, "ecu": {"Ts": 0.002},
            "shift": [{"command": "full", "T": 0.25, "dwell": 0.05}, {"command": "open", "T": 0.3, "dwell": 0.05}]}
LOCKSTEP_IDS = {CODEC[n].frame_id for n in ("LOCKSTEP_SYNC", "LOCKSTEP_ACK_PLANT", "LOCKSTEP_ACK_ECU")}
TRUTH_IDS = {CODEC[n].frame_id for n in ("PLANT_TRUTH_1", "PLANT_TRUTH_2")}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    frames: list = []
    orchestrator = Orchestrator(from_dict(SCENARIO), embedded_settings(),
                                RunOptions(logs_dir=tmp_path_factory.mktemp("logs"), frame_sinks=(frames.append,)))
    result = orchestrator.run()
    assert result.passed
    result.frames = frames  # the frames as the live metrics were handed them
    result.reference = foreign.with_lockstep_syncs(result.frames, orchestrator.scenario.lockstep_tick_s)
    return result


def _live(run) -> dict:
    return json.loads(json.dumps(run.metrics, default=float))  # as metrics.json holds it


def _report(capsys, *args) -> tuple[int, str, str]:
    code = main(["report", *map(str, args)])
    out = capsys.readouterr()
    return code, out.out, out.err


def _metrics(folder) -> dict:
    return json.loads((folder / "metrics.json").read_text())


def _same_figures(rebuilt: dict, live: dict) -> None:
    assert rebuilt["shifts"] == live["shifts"]
    assert rebuilt["verdicts"] == live["verdicts"] and rebuilt["passed"] == live["passed"] is True
    assert rebuilt["messages"] == live["messages"] and rebuilt["ecu_events"] == live["ecu_events"]


@pytest.mark.parametrize("name", ["bus.asc", "bus.blf", "bus.mf4"])
def test_the_same_verdicts_from_the_runs_asc_blf_and_mf4(run, tmp_path, capsys, name):
    out = tmp_path / "report"
    code, text, err = _report(capsys, "--log", run.run_dir / name, "--scenario", run.run_dir / "scenario.json",
                              "--out", out)
    assert code == 0, err
    rebuilt = _metrics(out)
    _same_figures(rebuilt, _live(run))
    assert rebuilt["log"]["path"] == str(run.run_dir / name) and rebuilt["log"]["complete"]
    assert rebuilt["run"]["status"] == "completed" and rebuilt["run"]["clock"] == "lockstep"
    assert f"{run.run_dir / name} (" in text and "frames not used: none" in text
    assert (out / "plots" / "shift01.png").is_file() and (out / "junit.xml").is_file()


def test_the_run_folder_with_another_of_its_logs(run, tmp_path, capsys):
    copy = tmp_path / "run"
    shutil.copytree(run.run_dir, copy)
    code, _, _ = _report(capsys, copy, "--log", copy / "bus.mf4")
    rebuilt = _metrics(copy)
    assert code == 0 and rebuilt["log"]["path"] == str(copy / "bus.mf4")
    _same_figures(rebuilt, _live(run))


def test_a_candump_capture_of_the_run_gives_its_verdicts(run, tmp_path, capsys):
    capture = foreign.write_candump(tmp_path / "capture.log", foreign.messages(run.reference, foreign.EPOCH,
                                                                               wall_clock=True))
    code, text, err = _report(capsys, "--log", capture, "--scenario", run.run_dir / "scenario.json")
    assert code == 0, err
    out = tmp_path / "capture-report"  # the default: beside the log
    rebuilt = _metrics(out)
    _same_figures(rebuilt, _live(run))
    assert rebuilt["log"]["format"] == "candump -L" and rebuilt["log"]["time_base"] == "lockstep"
    assert rebuilt["run"]["source"] == "log" and "no run.json" in rebuilt["run"]["notes"][0]
    assert "candump -L, channel vcan0" in text and "lockstep ticks" in text
    assert f"report written to {out}" in err


@pytest.mark.parametrize("epoch", [12_345.678901, foreign.EPOCH])
def test_a_capture_of_another_epoch_gives_the_same_verdicts(run, tmp_path, capsys, epoch):
    """A logger filtered to the application's messages (no sync frames) at another epoch: the log's
    own times, on the scenario's tick grid, give the very same figures."""
    frames = [f for f in run.reference if f.arbitration_id not in LOCKSTEP_IDS]
    capture = foreign.write_candump(tmp_path / "capture.log", foreign.messages(frames, epoch))
    code, _, _ = _report(capsys, "--log", capture, "--scenario", run.run_dir / "scenario.json", "--out", tmp_path / "r")
    rebuilt, live = _metrics(tmp_path / "r"), _live(run)
    assert code == 0 and rebuilt["log"]["time_base"] == "lockstep" and rebuilt["run"]["clock"] == "lockstep"
    assert [v["passed"] for v in rebuilt["verdicts"]] == [v["passed"] for v in live["verdicts"]]
    for got, want in zip(rebuilt["shifts"], live["shifts"], strict=True):
        assert [v["passed"] for v in got["verdicts"]] == [v["passed"] for v in want["verdicts"]]
        for key in ("rms_error", "max_error", "opening_time", "closing_time", "rms_error_vs_expected"):
            if want.get(key) is not None:
                assert got[key] == pytest.approx(want[key], rel=1e-9, abs=1e-12), key
    other = tmp_path / "boot.log"  # the same capture at the other epoch: identical to the last digit
    foreign.write_candump(other, foreign.messages(frames, 500.0 if epoch > 10**6 else foreign.EPOCH))
    _report(capsys, "--log", other, "--scenario", run.run_dir / "scenario.json", "--out", tmp_path / "r2")
    assert _metrics(tmp_path / "r2")["shifts"] == rebuilt["shifts"]


def test_frames_the_report_cannot_use_are_counted_in_metrics_and_summary(run, tmp_path, capsys):
    msgs = foreign.messages(run.reference, foreign.EPOCH, wall_clock=True)
    at = msgs[500].timestamp
    junk = [can.Message(timestamp=at, is_error_frame=True), can.Message(timestamp=at, is_error_frame=True),
            can.Message(timestamp=at, arbitration_id=0x200, is_remote_frame=True, is_extended_id=False),
            can.Message(timestamp=at, arbitration_id=0x7AB, data=bytes(8), is_extended_id=False),
            can.Message(timestamp=at, arbitration_id=0x200, data=bytes(3), is_extended_id=False),
            can.Message(timestamp=at, arbitration_id=0x200, data=bytes(8), is_extended_id=True),
            can.Message(timestamp=at, arbitration_id=0x300, data=bytes(8), is_extended_id=False, channel="can1")]
    capture = foreign.write_candump(tmp_path / "capture.log", msgs[:500] + junk + msgs[500:])
    code, _, err = _report(capsys, "--log", capture, "--scenario", run.run_dir / "scenario.json")
    assert code == 2 and "can1 (1 frames), vcan0" in err and "--log-channel" in err
    code, text, _ = _report(capsys, "--log", capture, "--scenario", run.run_dir / "scenario.json", "--log-channel",
                            "vcan0")
    rebuilt = _metrics(tmp_path / "capture-report")
    assert rebuilt["log"]["not_used"] == {"error_frames": 2, "remote_frames": 1, "other_channels": {"can1": 1},
                                          "extended_ids": {"0x00000200": 1}}
    assert {k: v for k, v in rebuilt["bad_frames"].items() if v} == {"unknown_ids": {"0x7ab": 1}, "wrong_length": {"PLANT_TRUTH_1": 1}}
    assert ("frames not used: 2 error frames; 1 remote frames; 1 on other channels (can1: 1); 1 with 29-bit ids "
            "(0x00000200: 1); 1 with ids not in the catalogue (0x7ab: 1); 1 of the wrong length (PLANT_TRUTH_1: 1)"
            ) in text
    assert rebuilt["shifts"] == _live(run)["shifts"] and code == 0


def test_a_capture_without_the_bench_only_frames_says_what_is_missing(run, tmp_path, capsys):
    """A run against a production ECU with another plant: no PLANT_TRUTH frames on the bus."""
    frames = [f for f in run.frames if f.arbitration_id not in TRUTH_IDS]
    capture = foreign.write_candump(tmp_path / "ecu.log", foreign.messages(frames, foreign.EPOCH))
    _report(capsys, "--log", capture, "--scenario", run.run_dir / "scenario.json", "--out", tmp_path / "r")
    rebuilt = _metrics(tmp_path / "r")
    assert rebuilt["log"]["absent_messages"] == ["PLANT_TRUTH_1", "PLANT_TRUTH_2"]
    assert "not in the log: PLANT_TRUTH_1, PLANT_TRUTH_2 (what needs them is not available)" in \
        (tmp_path / "r" / "summary.md").read_text()
    assert not (tmp_path / "r" / "plots").exists()  # nothing drawn from values that are not there


def test_a_foreign_log_cut_short_is_incomplete_and_no_verdict(run, tmp_path, capsys):
    capture = foreign.write_candump(tmp_path / "capture.log", foreign.messages(run.frames, foreign.EPOCH))
    data = capture.read_bytes()
    capture.write_bytes(data[:len(data) * 2 // 3])
    code, text, err = _report(capsys, "--log", capture, "--scenario", run.run_dir / "scenario.json")
    rebuilt = _metrics(tmp_path / "capture-report")
    assert code == 4 and rebuilt["run"]["status"] == "incomplete" and not rebuilt["passed"]
    assert "cut short" in err and "good up to t = " in err and "incomplete" in text
    junit = (tmp_path / "capture-report" / "junit.xml").read_text()
    assert "<error" in junit and "<failure" not in junit


def test_the_scenario_can_be_a_name_or_a_toml_file(run, tmp_path, capsys):
    toml = tmp_path / "short.toml"
    toml.write_text('name = "short"\nlead_in = 0.05\n[ecu]\nTs = 0.002\n[[shift]]\ncommand = "full"\nT = 0.25\n'
                    'dwell = 0.05\n[[shift]]\ncommand = "open"\nT = 0.3\ndwell = 0.05\n')
    code, _, _ = _report(capsys, "--log", run.run_dir / "bus.blf", "--scenario", toml, "--out", tmp_path / "r")
    assert code == 0 and _metrics(tmp_path / "r")["shifts"] == _live(run)["shifts"]
    code, _, _ = _report(capsys, "--log", run.run_dir / "bus.blf", "--scenario", "demo", "--out", tmp_path / "d")
    assert code == 1 and _metrics(tmp_path / "d")["scenario"] == "demo"  # the wrong scenario: its verdicts fail


@pytest.mark.parametrize("args, message", [
    ([], "`RUN_DIR` must be given, or --log FILE"),
    (["--log", "{run}/bus.blf"], "`--scenario` is needed with --log"),
    (["--log", "{run}/scenario.json", "--scenario", "demo"], "`--log` must be a bus log: .asc (Vector ASC)"),
    (["--log", "{run}/nope.log", "--scenario", "demo"], "`--log` must be an existing file"),
    (["--log", "{run}/bus.blf", "--scenario", "nope"], "nope"),
])
def test_bad_report_arguments_are_one_line_and_write_nothing(run, tmp_path, capsys, args, message):
    before = sorted(p.name for p in run.run_dir.parent.rglob("*"))
    code, _, err = _report(capsys, *[a.format(run=run.run_dir) for a in args])
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in run.run_dir.parent.rglob("*")) == before
