"""A realtime run on the embedded bus: the same nodes on the wall clock, in threads.

Nothing here asserts on timing (these machines are noisy); only that the loop closes.
"""

from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict
from hil_common.bus import embedded_settings


def test_realtime_run_closes_the_loop_and_reports(tmp_path):
    scenario = from_dict({"name": "rt", "clock": "realtime", "lead_in": 0.1, "ecu": {"Ts": 0.002},
                          "thresholds": {"rms_error": 5e-3, "max_error": 10e-3, "timeouts": 1000,
                                         "opening_time": 2.0, "closing_time": 2.0, "traction_interruption": 2.0},
                          "shift": [{"command": "full", "T": 0.7, "dwell": 0.1}]})
    result = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path)).run()
    assert result.status == "completed", result.error
    shift = result.metrics["shifts"][0]
    assert shift["opening_time"] is not None and shift["closing_time"] is not None  # the clutch opened and closed
    assert result.metrics["messages"]["SENSOR_FRAME"]["frames"] > 100
    assert result.metrics["run"]["realtime"]["BENCH"]["steps"] > 100
    assert (result.run_dir / "bus.asc").is_file() and (result.run_dir / "summary.md").is_file()


def test_an_ecu_the_bench_did_not_start_takes_the_soft_ecus_place(tmp_path):
    """--real-ecu: the bench starts only the plant; any ECU on the bus (here the soft ECU run as a
    stranger in its own thread, as a production ECU would be) is judged the same way."""
    import threading

    from bench.orchestrator import build_ecu_node
    from hil_common.bus import open_bus
    from hil_common.clock import RealtimeRunner

    scenario = from_dict({"name": "real-ecu", "clock": "realtime", "lead_in": 0.2, "ecu": {"Ts": 0.002},
                          "thresholds": {"rms_error": 5e-3, "max_error": 10e-3, "timeouts": 1000,
                                         "opening_time": 2.0, "closing_time": 2.0, "traction_interruption": 2.0},
                          "shift": [{"command": "full", "T": 0.5, "dwell": 0.1}]})
    settings = embedded_settings()
    ecu_bus = open_bus(settings)
    stop = threading.Event()
    ecu = build_ecu_node(ecu_bus, scenario)
    thread = threading.Thread(target=RealtimeRunner(ecu, 0.001).run, args=(stop,), daemon=True)
    thread.start()
    try:
        result = Orchestrator(scenario, settings, RunOptions(logs_dir=tmp_path, real_ecu=True)).run()
    finally:
        stop.set()
        thread.join(5)
        ecu_bus.shutdown()
    assert result.status == "completed", result.error
    assert result.metrics["run"]["real_ecu"] is True
    shift = result.metrics["shifts"][0]
    assert shift["opening_time"] is not None and shift["closing_time"] is not None
    assert result.metrics["messages"]["ECU_STATUS"]["frames"] > 100


def test_real_ecu_refuses_lockstep(tmp_path):
    import pytest

    from hil_common.errors import ConfigError

    scenario = from_dict({"name": "x", "shift": [{"command": "full", "T": 0.5}]})
    with pytest.raises(ConfigError, match="lockstep"):
        Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path, real_ecu=True, clock="lockstep"))
