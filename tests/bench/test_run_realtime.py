"""A realtime run on the embedded bus: the same nodes on the wall clock, in threads.

Nothing here depends on the machine's speed: the tests assert the machinery (the threads run,
frames flow every way, the request reaches the ECU, the run ends and writes agreeing logs), and
the one wall-clock bound that could decide a run, the silence watchdog, is set by the tests
themselves far beyond any stall of a loaded machine. How well a loaded machine tracks the
reference is not asserted.
"""

import threading

import can
import pytest

from bench.orchestrator import Orchestrator, RunOptions, build_ecu_node
from bench.recorder import read_bus_log
from bench.scenario import from_dict
from hil_common.bus import embedded_settings, open_bus
from hil_common.clock import RealtimeRunner
from hil_common.errors import ConfigError

OWN_SILENCE_BOUND_S = 60.0
LOOSE = {"rms_error": 5e-3, "max_error": 10e-3, "timeouts": 1000, "e2e_errors": 1000, "opening_time": 2.0,
         "closing_time": 2.0, "traction_interruption": 2.0}


def _options(tmp_path, **kw) -> RunOptions:
    return RunOptions(logs_dir=tmp_path, silence_limit_s=OWN_SILENCE_BOUND_S, **kw)


def _assert_logs_agree(run_dir, metrics):
    reading = read_bus_log(run_dir / "bus.asc")
    blf = list(can.BLFReader(str(run_dir / "bus.blf")))
    assert reading.complete and len(reading.frames) == len(blf) == metrics["frames"]
    assert [(f.arbitration_id, f.data) for f in reading.frames] == [(m.arbitration_id, bytes(m.data)) for m in blf]


def test_realtime_run_closes_the_loop_and_reports(tmp_path):
    scenario = from_dict({"name": "rt", "clock": "realtime", "lead_in": 0.1, "ecu": {"Ts": 0.002},
                          "thresholds": LOOSE, "shift": [{"command": "full", "T": 0.7, "dwell": 0.1}]})
    result = Orchestrator(scenario, embedded_settings(), _options(tmp_path)).run()
    assert result.status == "completed", result.error
    messages = result.metrics["messages"]
    for name in ("SENSOR_FRAME", "VALVE_COMMAND", "ECU_STATUS", "PLANT_TRUTH_1", "PLANT_STATUS"):
        assert messages[name]["frames"] > 0, name  # every node sent, the bench heard it
    nodes = result.metrics["run"]["nodes"]
    assert nodes["ECU"]["messages"]["SHIFT_REQUEST"]["frames"] == 1  # the request reached the ECU
    assert nodes["ECU"]["messages"]["SENSOR_FRAME"]["frames"] > 0 and nodes["PLANT"]["messages"]["VALVE_COMMAND"][
        "frames"] > 0  # the loop is closed: sensors to the ECU, commands to the plant
    loop = result.metrics["run"]["realtime"]["nodes"]
    assert set(loop) == {"BENCH", "PLANT", "ECU"}  # every hosted node on the bench's one loop
    for stats in loop.values():
        assert stats["steps"] > 0 and stats["lateness"]["count"] == stats["steps"] == stats["compute"]["count"]
        assert stats["lateness"]["p50_s"] <= stats["lateness"]["p99_s"] <= stats["lateness"]["max_s"]
        assert sum(stats["lateness"]["histogram"].values()) == stats["steps"]
    assert result.metrics["log"]["backward_steps"] == 0  # one clock stamps every frame
    assert result.passed == all(v["passed"] for v in result.metrics["verdicts"])
    _assert_logs_agree(result.run_dir, result.metrics)
    assert (result.run_dir / "summary.md").is_file() and (result.run_dir / "junit.xml").is_file()


def test_an_ecu_the_bench_did_not_start_takes_the_soft_ecus_place(tmp_path):
    """--real-ecu: the bench starts only the plant; any ECU on the bus (here the soft ECU run as a
    stranger in its own thread, as a production ECU would be) is judged the same way."""
    scenario = from_dict({"name": "real-ecu", "clock": "realtime", "lead_in": 0.2, "ecu": {"Ts": 0.002},
                          "thresholds": LOOSE, "shift": [{"command": "full", "T": 0.5, "dwell": 0.1}]})
    settings = embedded_settings()
    ecu_bus = open_bus(settings)
    stop = threading.Event()
    ecu = build_ecu_node(ecu_bus, scenario)
    thread = threading.Thread(target=RealtimeRunner(ecu, 0.001).run, args=(stop,), daemon=True)
    thread.start()
    try:
        result = Orchestrator(scenario, settings, _options(tmp_path, real_ecu=True)).run()
    finally:
        stop.set()
        thread.join(5)
        ecu_bus.shutdown()
    assert result.status == "completed", result.error
    assert result.metrics["run"]["real_ecu"] is True and "ECU" not in result.metrics["run"]["nodes"]
    assert ecu.monitors["SHIFT_REQUEST"].frames == 1 and ecu.monitors["SENSOR_FRAME"].frames > 0
    assert result.metrics["run"]["nodes"]["PLANT"]["messages"]["VALVE_COMMAND"]["frames"] > 0
    assert result.metrics["messages"]["ECU_STATUS"]["frames"] > 0
    _assert_logs_agree(result.run_dir, result.metrics)


def test_real_ecu_refuses_lockstep(tmp_path):
    scenario = from_dict({"name": "x", "shift": [{"command": "full", "T": 0.5}]})
    with pytest.raises(ConfigError, match="lockstep"):
        Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path, real_ecu=True, clock="lockstep"))
    assert not list(tmp_path.iterdir())  # refused before anything was written
