"""Lockstep runs with the bus's timing (``--bus-timing``): wire times in the log, delays in metrics.json,
an overloaded bus as late and missed frames, the same bytes on a repeat."""

from __future__ import annotations

from datetime import datetime, timezone

import pytest

from bench.orchestrator import Orchestrator, RunOptions
from bench.recorder import read_log
from bench.scenario import from_dict
from hil_common.bus import embedded_settings
from hil_common.codec import Codec
from hil_common.errors import ConfigError

CODEC = Codec()
EPOCH = datetime(2000, 1, 1, tzinfo=timezone.utc)
US = 1e-6


def _settings(bitrate=1_000_000):
    s = embedded_settings()
    return type(s)({**s.config, "bitrate": bitrate}, s.source)


def _scenario(Ts=0.002, period=0.001, dwell=0.05):
    return from_dict({"name": "timed", "lead_in": 0.02, "ecu": {"Ts": Ts, "status_period": 0.001},
                      "plant": {"sensor_period": period, "truth_period": 0.001},
                      "shift": [{"command": "open", "T": 0.25, "dwell": dwell}]})


def _run(tmp_path, scenario, scope="ecu", bitrate=1_000_000, force_bus_load=False):
    return Orchestrator(scenario, _settings(bitrate), RunOptions(logs_dir=tmp_path, bus_timing=scope, log_epoch=EPOCH,
                                                                force_bus_load=force_bus_load)).run()


def test_frames_arrive_after_their_wire_time_and_repeat_bit_identically(tmp_path):
    first, again = _run(tmp_path / "a", _scenario()), _run(tmp_path / "b", _scenario())
    assert first.status == "completed" and first.passed, first.metrics["verdicts"]
    assert (first.run_dir / "bus.asc").read_bytes() == (again.run_dir / "bus.asc").read_bytes()
    frames = read_log(first.run_dir / "bus.asc")
    sensor = [f.t for f in frames if f.arbitration_id == CODEC["SENSOR_FRAME"].frame_id]
    command = [f.t for f in frames if f.arbitration_id == CODEC["VALVE_COMMAND"].frame_id]
    # released at each 1 ms tick, first on the idle wire: 135 us (8 bytes); the command follows it (95 us)
    assert sensor[:3] == pytest.approx([135 * US, 1135 * US, 2135 * US], abs=1e-9)
    assert command[:2] == pytest.approx([230 * US, 2230 * US], abs=1e-9)
    timing = first.metrics["bus_timing"]["messages"]
    assert timing["SENSOR_FRAME"]["latency_max_s"] == pytest.approx(135 * US)
    assert timing["VALVE_COMMAND"]["delay_max_s"] == pytest.approx(135 * US)  # waits for the sensor frame
    assert all(t["missed"] == 0 and t["late"] == 0 for t in timing.values())
    assert "PLANT_TRUTH_1" not in timing  # the bench's own instrumentation: not on the ECU's wire
    assert "## Bus timing (1000 kbit/s" in (first.run_dir / "summary.md").read_text()


def test_the_ecu_acts_on_the_frame_that_has_arrived_a_tick_later(tmp_path):
    ideal = Orchestrator(_scenario(), embedded_settings(), RunOptions(logs_dir=tmp_path / "i")).run()
    timed = _run(tmp_path / "t", _scenario())
    a, b = ideal.metrics["shifts"][0], timed.metrics["shifts"][0]
    assert a["opening_time"] != b["opening_time"]  # the loop itself changed: the delay is in it
    assert b["rms_error"] == pytest.approx(a["rms_error"], rel=0.5)  # ... and still closes


def test_an_overloaded_bus_shows_late_and_missed_frames(tmp_path):
    # Ts = 0.2 ms on classic CAN at 1 Mbit/s: sensors (135 us) and commands (95 us) every 200 us are 115 %
    with pytest.raises(ConfigError, match="--force-bus-load"):  # refused before anything runs, unless forced
        _run(tmp_path, _scenario(Ts=0.0002, period=0.0002, dwell=0.02))
    result = _run(tmp_path, _scenario(Ts=0.0002, period=0.0002, dwell=0.02), force_bus_load=True)
    timing = result.metrics["bus_timing"]["messages"]
    assert result.status == "completed" and not result.passed
    assert timing["SENSOR_FRAME"]["late"] > 0 and timing["VALVE_COMMAND"]["missed"] > 0
    assert timing["SHIFT_REQUEST"]["delivered"] == 0  # starved by the higher-priority loop frames
    assert any(not v["passed"] for v in result.metrics["verdicts"])


@pytest.mark.parametrize(("settings", "options", "needs"), [
    (embedded_settings(), {"bus_timing": "ecu"}, "--bitrate"),
    (None, {"bus_timing": "ecu", "clock": "realtime"}, "lockstep"),
    (None, {"bus_timing": "sometimes"}, "one of"),
])
def test_bus_timing_needs_a_bitrate_lockstep_and_the_embedded_bus(tmp_path, settings, options, needs):
    with pytest.raises(ConfigError, match=needs):
        Orchestrator(_scenario(), settings or _settings(), RunOptions(logs_dir=tmp_path, **options))
