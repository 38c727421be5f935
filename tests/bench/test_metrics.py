"""Metrics and verdicts on a synthetic log whose figures are known by construction."""

import pytest

from bench.metrics import evaluate
from bench.recorder import Recorder, read_log

import synthetic_logs as syn

QUANT = 2.5e-7  # PLANT_TRUTH_1 / ECU_STATUS position resolution


@pytest.fixture(scope="module")
def metrics():
    return evaluate(syn.frames(), syn.scenario())


def test_tracking_error_known_by_construction(metrics):
    shift = metrics["shifts"][0]
    assert shift["kind"] == "full" and shift["T"] == pytest.approx(syn.T)
    assert shift["rms_error"] == pytest.approx(syn.RMS, abs=QUANT)
    assert shift["max_error"] == pytest.approx(syn.OFFSET, abs=QUANT)


def test_shift_timings_known_by_construction(metrics):
    shift = metrics["shifts"][0]
    assert shift["opening_time"] == pytest.approx(syn.OPENING, abs=1e-5)
    assert shift["closing_time"] == pytest.approx(syn.CLOSING, abs=1e-5)
    assert shift["traction_interruption"] == pytest.approx(syn.TRACTION, abs=1e-5)


def test_timeouts_and_e2e_errors_counted(metrics):
    truth = metrics["messages"]["PLANT_TRUTH_1"]
    assert truth["timeouts"] == 1
    assert metrics["messages"]["ECU_STATUS"]["timeouts"] == 0
    e2e = metrics["messages"]["SENSOR_FRAME"]["e2e"]
    assert (e2e["crc_errors"], e2e["repeated"], e2e["jumps"]) == (1, 0, 0)
    assert metrics["messages"]["ECU_STATUS"]["cycle_mean_s"] == pytest.approx(1e-3)
    assert metrics["messages"]["ECU_STATUS"]["rate_hz"] == pytest.approx(1000.0)


def test_verdicts_against_thresholds(metrics):
    verdicts = {v["name"]: v["passed"] for v in metrics["shifts"][0]["verdicts"]}
    assert verdicts == {"rms_error": True, "max_error": True, "opening_time": True, "closing_time": True,
                        "traction_interruption": True}
    assert metrics["passed"]
    strict = evaluate(syn.frames(), syn.scenario(rms_error=0.05e-3, opening_time=0.05, timeouts=0, e2e_errors=0))
    shift = {v["name"]: v["passed"] for v in strict["shifts"][0]["verdicts"]}
    assert not shift["rms_error"] and not shift["opening_time"] and shift["closing_time"]
    run = {v["name"]: v["passed"] for v in strict["verdicts"]}
    assert not run["timeouts"] and not run["e2e_errors"] and not run["all shifts served"]
    assert not strict["passed"]


def test_missing_shift_fails_the_run():
    frames = [f for f in syn.frames() if f.arbitration_id != syn.CODEC["SHIFT_REQUEST"].frame_id]
    result = evaluate(frames, syn.scenario())
    assert result["shifts"] == [] and not result["passed"]


def test_metrics_from_the_written_log_are_the_same(tmp_path):
    frames = syn.frames()
    rec = Recorder(tmp_path, lockstep=True)
    for f in frames:
        import can

        rec.record(can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False), f.t, True)
    rec.close()
    again = evaluate(read_log(tmp_path / "bus.asc"), syn.scenario())
    direct = evaluate(frames, syn.scenario())
    assert again["shifts"][0]["rms_error"] == pytest.approx(direct["shifts"][0]["rms_error"], rel=1e-9)
    for name, m in direct["messages"].items():
        assert again["messages"][name]["frames"] == m["frames"] and again["messages"][name]["timeouts"] == m["timeouts"]
        assert again["messages"][name].get("e2e") == m.get("e2e")
    assert again["passed"] == direct["passed"]
