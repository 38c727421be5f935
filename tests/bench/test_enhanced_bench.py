"""The enhanced controller on the bench: selection (scenario, CLI), over the bus, and the robustness study."""

import math

import numpy as np
import pytest

from bench import scenario as scenarios
from bench.cli import main, parse_args
from bench.commands.node_cmds import build_node, load_node_scenario
from bench.offline import ShiftRequest, benchmark_shift, run_closed_loop
from bench.orchestrator import Orchestrator, RunOptions
from bench.sweep.figures import robustness_table
from bench.sweep.mismatch import MISMATCHES, apply_mismatch
from bench.sweep.point import run_point, sensor_config
from bench.sweep.spec import builtin_studies, from_dict, load
from hil_common.bus import embedded_settings, open_bus
from hil_common.errors import ConfigError
from plant_emulator.config import PlantConfig
from soft_ecu.ecu_logic import ShiftCommand


# -- selection --------------------------------------------------------------------------------
def test_paper_is_the_default_and_enhanced_headline_selects_the_enhanced_law():
    assert scenarios.load("paper-headline").ecu["controller"] == "paper"
    assert scenarios.load("demo").ecu["controller"] == "paper"
    sc = scenarios.load("enhanced-headline")
    assert sc.ecu["controller"] == "enhanced" and sc.plant["pipeline"] == "long-flexible" and sc.Ts == 0.2e-3


def test_unknown_controller_in_a_scenario_is_an_error_naming_the_key(tmp_path):
    """The soft ECU names its laws (the bench does not import it): building the run refuses the scenario."""
    from bench.orchestrator import Orchestrator, RunOptions

    scenario = scenarios.from_dict({"ecu": {"controller": "pid"}, "shift": [{"command": "full", "T": 0.7}]})
    with pytest.raises(ConfigError, match="ecu.controller"):
        Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path))
    assert not any(tmp_path.iterdir())  # refused before anything was written
    with pytest.raises(ConfigError, match="ecu.controller"):
        scenarios.from_dict({"ecu": {"controller": 3}, "shift": [{"command": "full", "T": 0.7}]})


def test_ecu_command_takes_the_controller_option_over_the_scenario():
    args = parse_args(["ecu", "--scenario", "paper-headline", "--controller", "enhanced"])
    sc = load_node_scenario(args)
    assert sc.ecu["controller"] == "enhanced"
    assert load_node_scenario(parse_args(["ecu", "--scenario", "enhanced-headline"])).ecu["controller"] == "enhanced"
    bus = open_bus(embedded_settings())
    try:
        node = build_node("ecu", bus, sc, "lockstep")
        assert node.app.controller_name == "enhanced" and node.app.controller.law.name == "enhanced"
    finally:
        bus.shutdown()


def test_run_command_takes_the_controller_option_over_the_scenario(capsys):
    from bench.commands.common import load_scenario

    assert load_scenario(parse_args(["run", "paper-headline", "--controller", "enhanced"])).ecu["controller"] == "enhanced"
    sc = load_scenario(parse_args(["run", "enhanced-headline", "--controller", "paper", "--ts", "1e-3"]))
    assert sc.ecu["controller"] == "paper" and sc.Ts == 1e-3
    assert load_scenario(parse_args(["run", "enhanced-headline"])).ecu["controller"] == "enhanced"
    with pytest.raises(SystemExit) as exit_:
        main(["run", "demo", "--controller", "pid"])
    assert exit_.value.code == 2 and "--controller" in capsys.readouterr().err


def test_bad_controller_option_exits_2_naming_it(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["ecu", "--controller", "pid"])
    assert exit_.value.code == 2 and "--controller" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_args(["plant", "--controller", "enhanced"])  # the plant has no controller


# -- over the bus -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def headline_run(tmp_path_factory):
    sc = scenarios.load("enhanced-headline")
    return sc, Orchestrator(sc, embedded_settings(), RunOptions(logs_dir=tmp_path_factory.mktemp("logs"))).run()


def test_enhanced_headline_on_the_bus_equals_the_offline_benchmark_within_1_percent(headline_run):
    """The shift time as the scenario writes it (0.7 s), though the wire's ShiftTime decodes as 0.7000000000000001."""
    sc, result = headline_run
    assert result.status == "completed" and result.passed
    bus = result.metrics["shifts"][0]
    T = sc.shifts[0].T
    assert T == 0.7
    quantised = run_closed_loop(sc.plant_config(), sc.Ts, [ShiftRequest(sc.lead_in, ShiftCommand.FULL_SHIFT, T)],
                                sc.duration, quantise_sensors=True, controller="enhanced",
                                record_period_s=sc.plant["truth_period"]).shifts[0]
    plain = benchmark_shift(sc.plant_config(), sc.Ts, T, controller="enhanced").shifts[0]
    for offline in (quantised, plain):
        for name in ("rms_error", "max_error", "opening_time", "closing_time", "traction_interruption"):
            assert bus[name] == pytest.approx(getattr(offline, name), rel=0.01), name
    assert bus["rms_error"] == pytest.approx(quantised.rms_error, rel=3e-3)
    assert bus["rms_error"] < 0.03e-3 and bus["max_error"] < 0.1e-3


# -- the robustness study ---------------------------------------------------------------------
def test_robustness_study_is_a_sweep_study_covering_the_issues_mismatch_set():
    assert "robustness" in builtin_studies()
    spec = load("robustness")
    points = spec.points()
    assert {(p["pipeline"], p["Ts"], p["controller"]) for p in points} == {
        ("long-flexible", 0.2e-3, "paper"), ("long-flexible", 0.2e-3, "enhanced"),
        ("short-rigid", 10e-3, "paper"), ("short-rigid", 10e-3, "enhanced")}
    assert len(points) == 4 * len(spec.cases) and all(p["T"] == 0.7 for p in points)
    used = {k for _, values in spec.cases for k in values}
    assert used == {f"mismatch.{n}" for n in MISMATCHES} | {"plant.ps", "x_noise", "p2_noise", "noise_seed",
                                                          "quantise"}
    assert any(len(values) > 3 for _, values in spec.cases)  # combinations too
    noisy = dict(spec.cases)["noise + quantisation"]
    assert (noisy["x_noise"], noisy["p2_noise"], noisy["quantise"]) == (5e-6, 20e3, True)


@pytest.mark.parametrize("case, needle", [
    ({"name": "a", "mismatch.Cd": 3.0}, r"case\[0\].mismatch.Cd: expected a number in \[0.5, 1.6\]"),
    ({"name": "a", "mismatch.colour": 1.0}, r"case\[0\].mismatch.colour: unknown parameter"),
    ({"name": "a", "x_noise": -1e-6}, r"case\[0\].x_noise: expected a value >= 0"),
    ({"mismatch.Cd": 0.9}, r"case\[0\].name"),
    ({"name": "a", "Ts": 1e-3}, r"case\[0\].Ts: also a grid axis"),
])
def test_bad_case_is_an_error_naming_the_key(case, needle):
    with pytest.raises(ConfigError, match=needle):
        from_dict({"grid": {"Ts": [2e-4]}, "case": [case]})
    with pytest.raises(ConfigError, match="already the name"):
        from_dict({"case": [{"name": "a"}, {"name": "a"}]})


def test_mismatches_change_the_plant_alone_as_documented():
    nominal = PlantConfig.from_preset("short-rigid")
    p = apply_mismatch(nominal, {"Cd": 0.9, "flow_force": 1.3, "beta_e": 0.7, "viscosity": 2.0,
                                 "spool_slowdown": 1.5, "V0": 1.1, "spring_force": 1.1, "hysteresis_width": 0.3})
    assert p.Cd == pytest.approx(0.9 * nominal.Cd)
    assert p.KB == pytest.approx(1.3 * 0.9 * nominal.KB)  # Cd moves KB with it, flow_force on top
    assert (p.beta_e, p.nu0, p.V0) == pytest.approx((0.7 * 600e6, 2 * nominal.nu0, 1.1 * nominal.V0))
    assert (p.bv, p.L) == pytest.approx((1.5 * nominal.bv, 1.5 * nominal.L))
    assert p.Kpi == pytest.approx(nominal.Kpi)  # the driver keeps its gains: its bandwidth falls with L
    for x in (0.0, 3e-3, 7e-3, 12e-3):
        f0n = float(np.interp(x, *nominal.f0_table))
        up, low = (float(np.interp(x, *t)) for t in (p.f0_table, p.fc_table))
        assert up - low == pytest.approx(1.1 * 0.3 * f0n)  # width 30 % of the nominal force, times 1.1
        assert (up + low) / 2 == pytest.approx(1.1 * nominal.f_bar(x))  # around the nominal mean
    assert sensor_config({}) is None
    s = sensor_config({"x_noise": 5e-6, "p2_noise": 20e3, "noise_seed": 3})
    assert (s.position.noise_std, s.p2.noise_std, s.seed) == (5e-6, 20e3, 3)


def test_a_mismatched_point_keeps_the_ecus_nominal_design_and_both_controllers_run_it():
    case = {"pipeline": "short-rigid", "Ts": 10e-3, "T": 0.7}
    rows = [run_point({**case, "controller": c, "mismatch.hysteresis_width": 0.3}) for c in ("paper", "enhanced")]
    assert all(not r["reason"] and math.isfinite(r["rms_mm"]) for r in rows)
    assert rows[1]["rms_mm"] < 0.2 * rows[0]["rms_mm"]
    nominal = run_point({**case, "controller": "paper"})
    assert rows[0]["rms_mm"] > nominal["rms_mm"]  # the plant really differs from the design model
    # the same change as a bare field is the plant the ECU was designed for: the design follows
    lf = {"pipeline": "long-flexible", "Ts": 0.2e-3, "T": 0.7, "controller": "enhanced"}  # Cl, w1: from beta_e
    designed = run_point({**lf, "beta_e": 0.7 * 75e6})
    mismatched = run_point({**lf, "mismatch.beta_e": 0.7})
    assert designed["beta_e"] == mismatched["beta_e"] and designed["rms_mm"] != mismatched["rms_mm"]


def test_robustness_report_has_a_table_per_controller(tmp_path):
    spec = from_dict({"name": "rob", "study": "robustness", "fixed": {"T": 0.7},
                      "grid": {"pipeline": ["sr"], "Ts": [10e-3], "controller": ["paper", "enhanced"]},
                      "case": [{"name": "nominal"}, {"name": "hysteresis 30%", "mismatch.hysteresis_width": 0.3}]})
    from bench.sweep.executors import make_executor
    from bench.sweep.runner import run_sweep
    from bench.sweep.store import SweepStore
    from bench.sweep.figures import make_outputs
    from bench.sweep.store import records

    store = SweepStore.create(tmp_path / "rob", tmp_path, spec, ["test"])
    executor = make_executor(None, 1)
    result = run_sweep(spec, store, executor)
    executor.close()
    outputs = {p.name for p in make_outputs(spec, result.rows, store.folder)}
    assert outputs == {"rob.png", "rob-paper.csv", "rob-enhanced.csv", "report.md"}
    report = (store.folder / "report.md").read_text()
    assert "## paper" in report and "## enhanced" in report and "| hysteresis 30% |" in report
    header, table = robustness_table(records(result.rows), "enhanced", ["nominal", "hysteresis 30%"])
    assert [line[0] for line in table] == ["nominal", "hysteresis 30%", "worst"]
    csv_rows = (store.folder / "rob-enhanced.csv").read_text().splitlines()
    assert csv_rows[1].startswith("nominal,") and len(csv_rows) == 4
