"""The clutch_bench pytest plugin, exercised as an ECU team would: example test files run by pytester."""

from __future__ import annotations

from importlib.metadata import entry_points


# pytester's inline runs drop the modules they imported afterwards, and numpy cannot be
# imported twice in one process: import the bench (numpy, matplotlib, numba) here, once.
import bench.orchestrator  # noqa: F401
import bench.report  # noqa: F401

pytest_plugins = ["pytester"]


def _plugin_args() -> list[str]:
    """Load the plugin explicitly unless its pytest11 entry point is installed (twice would clash)."""
    installed = any(ep.name == "clutch_bench" for ep in entry_points(group="pytest11"))
    return [] if installed else ["-p", "bench.pytest_plugin"]


PASSING = '''
def test_full_shift_meets_the_defaults(clutch_bench):
    shift = clutch_bench.shift("full", T=0.25, dwell=0.05)
    shift.assert_passed()
    assert shift["kind"] == "full"
    assert 0.0 < shift["opening_time"] < 0.25
    assert {v["name"] for v in shift.verdicts} >= {"rms_error", "max_error", "opening_time"}
    assert (shift.run.run_dir / "metrics.json").is_file()


def test_dict_scenario_with_overrides(clutch_bench):
    run = clutch_bench.run_scenario({"name": "mine", "shift": [{"command": "open", "T": 0.25, "dwell": 0.05}]},
                                    thresholds={"opening_time": 0.4})
    assert run.passed, run.explain()
    assert run.metrics["scenario"] == "mine"
    assert [s["kind"] for s in run.shifts] == ["open"]
    assert any(v["name"] == "run timeouts" for v in run.verdicts)
'''

FAILING = '''
def test_unreachable_tracking_error(clutch_bench):
    shift = clutch_bench.shift("full", T=0.25, dwell=0.05, thresholds={"rms_error": 1e-6})
    shift.assert_passed()
'''


def test_example_ecu_tests_pass(pytester):
    pytester.makepyfile(test_my_ecu=PASSING)
    result = pytester.runpytest(*_plugin_args(), "-q")
    result.assert_outcomes(passed=2)


def test_failing_threshold_reads_clearly(pytester):
    pytester.makepyfile(test_my_ecu=FAILING)
    result = pytester.runpytest(*_plugin_args(), "-q")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines([
        "*AssertionError: bench run full-T0.25: FAIL (run folder *)",
        "*- shift 1 rms_error: 0.000* (limit 1e-06)",
        "*- run all shifts served: 0 of 1 shifts passed",
    ])
    result.stdout.fnmatch_lines(["*test_my_ecu.py:3: AssertionError"])  # points at the team's own line
    result.stdout.no_fnmatch_line("*shift 1 max_error*")  # only the failed verdicts are listed


def test_options_configure_the_bench(pytester, tmp_path):
    logs = tmp_path / "kept-runs"
    pytester.makepyfile(test_opts=f'''
from pathlib import Path

def test_options(clutch_bench):
    assert clutch_bench.clock == "lockstep"
    assert clutch_bench.logs_dir == Path({str(logs)!r})
    assert clutch_bench.interface is None and not clutch_bench.real_ecu
    run = clutch_bench.run_scenario({{"name": "opt", "shift": [{{"command": "close", "T": 0.25, "dwell": 0.05}}]}})
    assert run.run_dir.parent == clutch_bench.logs_dir
    assert run.metrics["run"]["clock"] == "lockstep"
''')
    result = pytester.runpytest(*_plugin_args(), "--clutch-bench-clock", "lockstep", "--clutch-bench-logs",
                                str(logs))
    result.assert_outcomes(passed=1)
    assert len(list(logs.iterdir())) == 1
    assert any("clutch-bench: interface=embedded virtual clock=lockstep" in line for line in result.outlines)


def test_real_ecu_implies_realtime(pytester):
    pytester.makepyfile(test_real='''
def test_real(clutch_bench):
    assert clutch_bench.real_ecu and clutch_bench.clock == "realtime"
''')
    pytester.runpytest(*_plugin_args(), "-q", "--clutch-bench-real-ecu").assert_outcomes(passed=1)


def test_help_lists_the_options(pytester):
    result = pytester.runpytest(*_plugin_args(), "--help")
    assert result.ret == 0
    result.stdout.fnmatch_lines(["*clutch-bench*", "*--clutch-bench-interface=IFACE*", "*--clutch-bench-real-ecu*"])


def test_importing_the_plugin_is_cheap():
    import subprocess
    import sys

    code = ("import sys, bench.pytest_plugin; heavy = [m for m in ('can', 'numpy', 'rich', 'cantools', 'numba', "
            "'bench.orchestrator') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
