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
