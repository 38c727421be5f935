"""pytest plugin for an ECU team's own bench tests: the ``clutch_bench`` fixture.

Registered as the ``pytest11`` entry point ``clutch_bench``, so it loads in every pytest run
where the bench is installed: importing this module imports nothing but pytest; the bench is
imported inside the fixture. Options (all prefixed ``--clutch-bench-`` to stay clear of pytest's
own and other plugins')::

    --clutch-bench-interface IFACE   python-can interface (default: embedded virtual bus)
    --clutch-bench-channel CHANNEL   python-can channel
    --clutch-bench-clock CLOCK       lockstep (default) or realtime
    --clutch-bench-logs DIR          keep run folders under DIR (default: the test's tmp_path)
    --clutch-bench-real-ecu          a production ECU is on the bus: do not start the soft ECU

Example::

    def test_full_shift_is_fast_enough(clutch_bench):
        shift = clutch_bench.shift("full", T=0.7, thresholds={"opening_time": 0.3})
        shift.assert_passed()
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

_GROUP = "clutch-bench"


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup(_GROUP, "clutch-bench HIL bench (the clutch_bench fixture)")
    group.addoption("--clutch-bench-interface", default=None, metavar="IFACE",
                    help="python-can interface of the bench bus (default: embedded virtual bus)")
    group.addoption("--clutch-bench-channel", default=None, metavar="CHANNEL", help="python-can channel")
    group.addoption("--clutch-bench-clock", default=None, choices=("lockstep", "realtime"),
                    help="clock of every run (default: lockstep, or realtime with --clutch-bench-real-ecu)")
    group.addoption("--clutch-bench-logs", default=None, type=Path, metavar="DIR",
                    help="folder for run folders (default: each test's tmp_path)")
    group.addoption("--clutch-bench-real-ecu", action="store_true", default=False,
                    help="a production ECU is on the bus: the soft ECU is not started (realtime only)")


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


@dataclass
class BenchRun:
    """The outcome of one run: metrics, every verdict, the run folder."""

    run_dir: Path
    metrics: dict
    status: str  #: completed, failed or interrupted
    error: str | None
    passed: bool

    @property
    def shifts(self) -> list[dict]:
        """Per-shift figures (docs/model.md 8.2 indexes, verdicts), in request order."""
        return self.metrics.get("shifts", [])

    @property
    def verdicts(self) -> list[dict]:
        """Every verdict, each named ``shift N <index>`` or ``run <name>``."""
        out = []
        for s in self.shifts:
            out += [{**v, "name": f"shift {s['index'] + 1} {v['name']}"} for v in s.get("verdicts", [])]
        out += [{**v, "name": f"run {v['name']}"} for v in self.metrics.get("verdicts", [])]
        return out

    @property
    def failures(self) -> list[str]:
        """One readable line per failed verdict (and the run's error, if any)."""
        lines = []
        for v in self.verdicts:
            if v["passed"]:
                continue
            if v["name"] == "run all shifts served":
                lines.append(f"{v['name']}: {v['value']} of {v['limit']} shifts passed")
            else:
                lines.append(f"{v['name']}: {_fmt(v['value'])} (limit {_fmt(v['limit'])})")
        if self.status != "completed":
            lines.insert(0, f"run {self.status}: {self.error}")
        return lines

    def explain(self) -> str:
        verdict = "PASS" if self.passed else "FAIL"
        body = "\n".join(f"  - {line}" for line in self.failures)
        return f"bench run {self.metrics.get('scenario', '?')}: {verdict} (run folder {self.run_dir})" + (
            "\n" + body if body else "")

    def assert_passed(self) -> None:
        """Raise AssertionError listing every failed verdict."""
        __tracebackhide__ = True
        if not self.passed:
            raise AssertionError(self.explain())


@dataclass
class ShiftOutcome:
    """One shift of a run: its figures (indexes in SI units) and verdicts."""

    run: BenchRun
    figures: dict = field(default_factory=dict)

    @property
    def verdicts(self) -> list[dict]:
        return self.figures.get("verdicts", [])

    @property
    def passed(self) -> bool:
        return self.run.passed and bool(self.figures.get("passed"))

    def __getitem__(self, key: str):
        """A figure by name, e.g. ``shift["opening_time"]``."""
        return self.figures[key]

    def explain(self) -> str:
        return self.run.explain()

    def assert_passed(self) -> None:
        """Raise AssertionError listing every failed verdict of the run."""
        __tracebackhide__ = True
        self.run.assert_passed()
        if not self.passed:
            raise AssertionError(self.explain())


class ClutchBench:
    """Runs scenarios on the bench configured by the command line (see the module docstring)."""

    def __init__(self, *, interface: str | None, channel: str | None, clock: str | None, logs_dir: Path,
                 real_ecu: bool = False):
        self.interface, self.channel = interface, channel
        self.clock = clock or ("realtime" if real_ecu else None)
        self.logs_dir = Path(logs_dir)
        self.real_ecu = real_ecu
        self.runs: list[BenchRun] = []

    def _settings(self):
        from hil_common.bus import embedded_settings, resolve_settings

        if self.interface is None:  # never python-can's environment: a test run must be reproducible
            return embedded_settings(self.channel)
        explicit = {"interface": self.interface}
        if self.channel is not None:
            explicit["channel"] = self.channel
        return resolve_settings(explicit)

    def scenario(self, scenario: str | Path | dict | None = None, **overrides):
        """A validated :class:`bench.scenario.Scenario`; ``overrides`` merge into its tables."""
        from bench import scenario as scenarios

        if isinstance(scenario, dict):
            return scenarios.from_dict(scenarios._merge(scenario, overrides), "<pytest dict>")
        return scenarios.load(None if scenario is None else str(scenario), overrides)

    def run_scenario(self, scenario: str | Path | dict | None = None, **overrides) -> BenchRun:
        """Run a built-in scenario (by name), a TOML file or a dict; e.g. ``thresholds={...}``."""
        from bench.orchestrator import Orchestrator, RunOptions

        sc = self.scenario(scenario, **overrides)
        options = RunOptions(clock=self.clock, logs_dir=self.logs_dir, real_ecu=self.real_ecu,
                             argv=["pytest", "clutch_bench"])
        result = Orchestrator(sc, self._settings(), options).run()
        run = BenchRun(result.run_dir, result.metrics, result.status, result.error, result.passed)
        self.runs.append(run)
        return run

    def shift(self, command: str = "full", T: float = 0.7, *, pipeline: str = "short-rigid", Ts: float = 0.002,
              thresholds: dict[str, float] | None = None, dwell: float = 0.1, **overrides) -> ShiftOutcome:
        """One shift request on a fresh bench; the shift's figures and verdicts."""
        data = {"name": f"{command}-T{T:g}", "plant": {"pipeline": pipeline}, "ecu": {"Ts": Ts},
                "shift": [{"command": command, "T": T, "dwell": dwell}]}
        if thresholds:
            data["thresholds"] = dict(thresholds)
        run = self.run_scenario(data, **overrides)
        return ShiftOutcome(run, run.shifts[0] if run.shifts else {"passed": False, "verdicts": []})


@pytest.fixture
def clutch_bench(request: pytest.FixtureRequest, tmp_path: Path) -> ClutchBench:
    """A handle on the bench; each ``run_scenario``/``shift`` call is one complete run."""
    opt = request.config.getoption
    logs = opt("--clutch-bench-logs")
    return ClutchBench(interface=opt("--clutch-bench-interface"), channel=opt("--clutch-bench-channel"),
                       clock=opt("--clutch-bench-clock"), logs_dir=logs if logs is not None else tmp_path / "runs",
                       real_ecu=opt("--clutch-bench-real-ecu"))


def pytest_report_header(config: pytest.Config) -> list[str] | None:
    interface = config.getoption("--clutch-bench-interface", None)
    clock = config.getoption("--clutch-bench-clock", None)
    if interface is None and clock is None and not config.getoption("--clutch-bench-real-ecu", False):
        return None  # silent in runs that do not configure the bench
    return [f"clutch-bench: interface={interface or 'embedded virtual'} clock={clock or 'scenario'}"]

