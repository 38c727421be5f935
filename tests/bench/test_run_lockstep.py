"""Whole runs on the embedded bus in lockstep: offline agreement, determinism, reports, failures."""

import json
from datetime import datetime, timezone

import pytest

from bench.offline import ShiftRequest, run_closed_loop
from bench.orchestrator import Orchestrator, RunOptions
from bench.report import rebuild_report
from bench.scenario import from_dict
from hil_common.bus import embedded_settings
from soft_ecu.ecu_logic import ShiftCommand


def _scenario(**over):
    data = {"name": "one-shift", "lead_in": 0.05, "plant": {"pipeline": "short-rigid"},
            "ecu": {"Ts": 0.001}, "shift": [{"command": "full", "T": 0.7, "dwell": 0.05}]}
    data.update(over)
    return from_dict(data)


EPOCH = datetime(2000, 1, 1, 12, 0, tzinfo=timezone.utc)  #: pinned log start: bit-identical files


def _run(tmp_path, scenario):
    return Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path, log_epoch=EPOCH)).run()


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("logs"), _scenario())


def test_lockstep_run_matches_the_offline_loop_within_1_percent(lockstep_run):
    scenario = _scenario()
    bus = lockstep_run.metrics["shifts"][0]
    offline = run_closed_loop(scenario.plant_config(), scenario.Ts, [ShiftRequest(0.05, ShiftCommand.FULL_SHIFT, 0.7)],
                              scenario.duration, quantise_sensors=True).shifts[0]
    for name in ("rms_error", "max_error", "opening_time", "closing_time", "traction_interruption"):
        assert bus[name] == pytest.approx(getattr(offline, name), rel=0.01), name
    # with the DBC's quantisation applied offline too, and sampled like the bus (1 ms), the loop is the same loop
    same = run_closed_loop(scenario.plant_config(), scenario.Ts, [ShiftRequest(0.05, ShiftCommand.FULL_SHIFT, 0.7)],
                           scenario.duration, quantise_sensors=True, record_period_s=1e-3).shifts[0]
    assert bus["rms_error"] == pytest.approx(same.rms_error, rel=2e-3)


def test_run_passes_and_writes_every_report(lockstep_run):
    assert lockstep_run.status == "completed" and lockstep_run.passed
    d = lockstep_run.run_dir
    import can

    blf = list(can.BLFReader(str(d / "bus.blf")))
    asc = list(can.ASCReader(str(d / "bus.asc")))
    assert len(blf) == len(asc) > 0
    assert [(m.arbitration_id, bytes(m.data)) for m in blf] == [(m.arbitration_id, bytes(m.data)) for m in asc]
    for name in ("bus.asc", "metrics.json", "summary.md", "junit.xml", "run.json", "scenario.json",
                 "plots/shift01.png", "plots/tracking_error.png"):
        assert (d / name).is_file(), name
    metrics = json.loads((d / "metrics.json").read_text())
    assert metrics["messages"]["SENSOR_FRAME"]["e2e"]["errors"] == 0
    assert metrics["messages"]["VALVE_COMMAND"]["frames"] > 900
    assert "PASS" in (d / "summary.md").read_text()
    junit = (d / "junit.xml").read_text()
    assert 'failures="0"' in junit and "shift 1" in junit


def test_repeated_lockstep_runs_give_bit_identical_logs(tmp_path, lockstep_run):
    again = _run(tmp_path, _scenario())
    for name in ("bus.asc", "bus.blf"):
        assert (again.run_dir / name).read_bytes() == (lockstep_run.run_dir / name).read_bytes(), name


def test_report_rebuilt_from_the_log_alone_gives_the_same_figures(tmp_path, lockstep_run):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(lockstep_run.run_dir, copy)
    for name in ("metrics.json", "summary.md", "junit.xml"):
        (copy / name).unlink()
    shutil.rmtree(copy / "plots")
    rebuilt = rebuild_report(copy)
    live = lockstep_run.metrics
    for a, b in zip(rebuilt["shifts"], live["shifts"]):
        for key in ("rms_error", "max_error", "opening_time", "closing_time", "traction_interruption",
                    "rms_error_vs_expected", "rms_pressure_error"):
            assert a[key] == pytest.approx(b[key], rel=1e-6, abs=1e-9), key
    assert rebuilt["messages"].keys() == live["messages"].keys()
    for name, m in live["messages"].items():
        assert rebuilt["messages"][name]["frames"] == m["frames"]
        assert rebuilt["messages"][name]["timeouts"] == m["timeouts"]
    assert rebuilt["passed"] == live["passed"]
    assert (copy / "plots" / "shift01.png").is_file() and (copy / "summary.md").is_file()


def test_sensor_silence_makes_the_ecu_fault_and_close_the_clutch(tmp_path):
    scenario = from_dict({"name": "silence", "lead_in": 0.05, "ecu": {"Ts": 0.002},
                          "thresholds": {"timeouts": 1},
                          "shift": [{"command": "open", "T": 0.5, "dwell": 0.4}],
                          "fault": [{"at": 0.5, "type": "SENSOR_SILENCE", "duration": 0.1,
                                     "expect_fault": "SENSOR_TIMEOUT"}]})
    result = _run(tmp_path, scenario)
    events = result.metrics["ecu_events"]
    fault = [e for e in events if e["state"] == "FAULT"]
    assert fault and fault[0]["fault"] == "SENSOR_TIMEOUT"
    assert 0.5 < fault[0]["t"] <= 0.5 + 0.011 + 0.002  # 10 sensor periods, then the next ECU sample
    assert result.metrics["messages"]["SENSOR_FRAME"]["timeouts"] == 1
    assert result.passed, result.metrics["verdicts"]
    # safe reaction: driver disabled, the springs close the clutch
    from bench.metrics import decode_frames
    from bench.recorder import read_log

    decoded = decode_frames(read_log(result.run_dir / "bus.asc"))
    (t, enable), (_, x) = decoded.quantity("driver_enable"), decoded.quantity("true_position")
    after = t > fault[0]["t"] + 0.003
    assert (enable[after] == 0).all()
    assert x[-1] < 0.2e-3


def test_corrupted_sensor_crc_is_detected_by_the_ecu(tmp_path):
    scenario = from_dict({"name": "crc", "lead_in": 0.05, "ecu": {"Ts": 0.002},
                          "thresholds": {"e2e_errors": 1000, "timeouts": 10},
                          "shift": [{"command": "open", "T": 0.5, "dwell": 0.3}],
                          "fault": [{"at": 0.45, "type": "SENSOR_CRC_CORRUPT", "duration": 0.01,
                                     "expect_fault": "SENSOR_E2E"}]})
    orchestrator = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path, log_epoch=EPOCH))
    result = orchestrator.run()
    assert orchestrator.accumulator.compiled  # the nodes are in this process: the log's E2E counted compiled
    assert result.metrics["messages"]["SENSOR_FRAME"]["e2e"]["crc_errors"] == 10
    assert any(e["fault"] == "SENSOR_E2E" for e in result.metrics["ecu_events"])


@pytest.mark.parametrize(("node", "status", "junit"), [("PLANT", "error", "<error"), ("ECU", "failed", "<failure")])
def test_a_crashing_node_fails_the_run_naming_it_and_still_writes_the_log(tmp_path, monkeypatch, node, status, junit):
    """The ECU crashing is the ECU's failure (a verdict); the plant emulator crashing is the bench's
    (infrastructure: a JUnit error, not a failure)."""
    from plant_emulator.node import PlantNode
    from soft_ecu.node import EcuNode

    cls = PlantNode if node == "PLANT" else EcuNode
    original = cls._tick

    def crash(self, now_ns):
        if now_ns > 300_000_000:
            raise RuntimeError("simulated crash")
        original(self, now_ns)

    monkeypatch.setattr(cls, "_tick", crash)
    result = _run(tmp_path, _scenario())
    assert result.status == status and f"{node} crashed" in result.error
    assert not result.passed
    from bench.recorder import read_bus_log

    log = read_bus_log(result.run_dir / "bus.asc")
    assert log.complete and log.frames[-1].t >= 0.29
    assert status in (result.run_dir / "summary.md").read_text()
    text = (result.run_dir / "junit.xml").read_text()
    assert "completed" in text and junit in text
    if status == "error":
        assert "<failure" not in text  # the verdicts of a run the bench could not judge are not failures


def test_pacing_does_not_change_the_results(tmp_path, lockstep_run):
    paced = Orchestrator(_scenario(), embedded_settings(), RunOptions(logs_dir=tmp_path, pace=50.0,
                                                                     log_epoch=EPOCH)).run()
    assert (paced.run_dir / "bus.asc").read_bytes() == (lockstep_run.run_dir / "bus.asc").read_bytes()


def test_the_tick_loop_leaves_the_garbage_collector_as_it_found_it(tmp_path, monkeypatch):
    """The loop freezes the heap built before it (and only then): thawed after, a caller's own freeze untouched."""
    import gc

    from bench.drivers import LockstepDriver

    seen = []
    tick = LockstepDriver.execute

    def execute(self):
        orig = self.run.bench.step

        def step(now_ns):
            if now_ns == 0:
                seen.append(gc.get_freeze_count())
            orig(now_ns)
        self.run.bench.step = step
        tick(self)
    monkeypatch.setattr(LockstepDriver, "execute", execute)
    scenario = _scenario(lead_in=0.01, shift=[{"command": "open", "T": 0.05, "dwell": 0.01}])
    assert gc.get_freeze_count() == 0 and gc.isenabled()
    _run(tmp_path / "thawed", scenario)
    assert seen[0] > 0 and gc.get_freeze_count() == 0 and gc.isenabled()  # frozen in the loop only
    gc.freeze()
    try:
        mine = gc.get_freeze_count()
        _run(tmp_path / "frozen", scenario)
        # neither frozen further (the run's set-up would have joined) nor thawed (a few of the frozen freed)
        assert 0 < seen[1] <= mine and 0 < gc.get_freeze_count() <= mine
    finally:
        gc.unfreeze()
