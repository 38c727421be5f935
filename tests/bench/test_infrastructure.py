"""Infrastructure is not a verdict: a bus that cannot be opened, a node that does not start, an
output that cannot be written end with exit status 3 and a JUnit ``<error>``, never a failure;
and node processes get the bench's whole bus configuration."""

from __future__ import annotations

import json
import subprocess
import sys

import can
import pytest

import bench.node_host as node_host_module
import bench.orchestrator as orchestrator_module
from bench.cli import main, parse_args
from bench.commands.common import EXIT_TABLE
from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict
from hil_common.bus import BusSettings, embedded_settings, open_bus, settings_from_namespace, settings_to_json
from hil_common.errors import BusError, ConfigError

SHORT = {"name": "short", "lead_in": 0.02, "shift": [{"command": "full", "T": 0.25, "dwell": 0.02}]}


def _junit(run_dir) -> str:
    return (run_dir / "junit.xml").read_text()


def test_a_bus_that_cannot_be_opened_is_an_infrastructure_error_not_a_failed_run(tmp_path):
    logs = tmp_path / "logs"
    out = subprocess.run([sys.executable, "-m", "bench.cli", "run", "demo", "--interface", "socketcan", "--channel",
                          "no-such-can9", "--logs", str(logs), "--no-dashboard"], capture_output=True, text=True,
                         stdin=subprocess.DEVNULL, timeout=300)
    assert out.returncode == 3, out.stderr
    assert "infrastructure error: cannot open the bus" in out.stderr
    assert "check that interface no-such-can9 exists" in out.stderr or "no SocketCAN" in out.stderr  # what to fix
    assert "Traceback" not in out.stderr
    run_dir = next(logs.iterdir())
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["run"]["status"] == "error" and not metrics["passed"]
    junit = _junit(run_dir)
    assert 'errors="1"' in junit and 'failures="0"' in junit and "<failure" not in junit  # never a verdict
    assert out.stdout.splitlines()[0].startswith("demo: ERROR")


def test_a_failing_ecu_stays_exit_status_1(tmp_path, capsys):
    strict = tmp_path / "strict.toml"
    strict.write_text('[thresholds]\nrms_error = 1e-9\n[[shift]]\ncommand = "full"\nT = 0.25\ndwell = 0.02\n')
    assert main(["run", str(strict), "--logs", str(tmp_path / "logs"), "--no-dashboard"]) == 1
    junit = _junit(next((tmp_path / "logs").iterdir()))
    assert "<failure" in junit and 'errors="0"' in junit


def _shared_bus_settings() -> BusSettings:
    timing = can.BitTiming(f_clock=8_000_000, brp=1, tseg1=5, tseg2=2, sjw=1)
    return BusSettings({"interface": "socketcan", "channel": "no-such-can9", "fd": True, "timing": timing,
                        "bitrate": 500_000, "receive_own_messages": False}, "command line")


def test_a_loaded_bus_with_a_real_bitrate_is_refused_with_the_figure_before_anything_is_written(tmp_path):
    """500 kbit/s cannot carry the default scenario's 1 ms frames (120%): exit 2 unless forced."""
    with pytest.raises(ConfigError, match=r"the bus would be loaded 120\.2% at 500 kbit/s \(--bitrate\), limit 70%"):
        Orchestrator(from_dict(SHORT), _shared_bus_settings(), RunOptions(logs_dir=tmp_path))
    assert not any(tmp_path.iterdir())
    with pytest.raises(ConfigError, match="limit 100%"):  # not even a saturated bus carries it
        Orchestrator(from_dict(SHORT), _shared_bus_settings(), RunOptions(logs_dir=tmp_path, bus_load_limit=1.0))
    slow = {**SHORT, "plant": {"sensor_period": 0.005, "truth_period": 0.005}, "ecu": {"Ts": 0.005,
                                                                                      "status_period": 0.005}}
    assert Orchestrator(from_dict(slow), _shared_bus_settings(), RunOptions(logs_dir=tmp_path)).bus_load["total"] < 0.3
    forced = Orchestrator(from_dict(SHORT), _shared_bus_settings(), RunOptions(logs_dir=tmp_path, force_bus_load=True))
    assert forced.bus_load["forced"] and forced.bus_load["total"] == pytest.approx(1.202, abs=1e-3)


def test_a_node_that_does_not_start_is_an_infrastructure_error(tmp_path, monkeypatch):
    """The bench's own handle is a virtual bus; the plant process, given the shared bus, cannot open it."""
    channel = embedded_settings()
    monkeypatch.setattr(orchestrator_module, "open_bus", lambda settings, **kw: open_bus(channel, **kw))
    result = Orchestrator(from_dict(SHORT), _shared_bus_settings(), RunOptions(logs_dir=tmp_path, force_bus_load=True)).run()
    assert result.status == "error" and "PLANT did not start" in result.error and "plant.log" in result.error
    assert "exited with status 3" in result.error  # the plant process said: infrastructure
    assert "<error" in _junit(result.run_dir) and "<failure" not in _junit(result.run_dir)


def test_node_processes_get_the_whole_resolved_bus_configuration(tmp_path, monkeypatch):
    """--fd, --timing, --bus-kwargs and what a config file added reach the node process whole."""
    channel = embedded_settings()
    monkeypatch.setattr(orchestrator_module, "open_bus", lambda settings, **kw: open_bus(channel, **kw))
    started = []

    class FakeProcess:
        def __init__(self, role, argv, log_path, *, stall_timeout_s):
            started.append(argv)
            self.name, self.summary = role.upper(), None

        def wait_ready(self, limit_s, stop):
            from hil_common.errors import NodeStartError
            raise NodeStartError("not started in this test")

        def stop(self, grace_s):
            pass

    monkeypatch.setattr(node_host_module, "NodeProcess", FakeProcess)
    settings = _shared_bus_settings()
    orchestrator = Orchestrator(from_dict(SHORT), settings, RunOptions(logs_dir=tmp_path, force_bus_load=True))
    result = orchestrator.run()
    assert result.status == "error" and started
    assert not orchestrator.accumulator.compiled  # no node in this process: no numba for the figures' chunks
    argv = started[0]
    bus_json = argv[argv.index("--bus-json") + 1]
    # what the node process's own command line makes of it: the very configuration the bench resolved
    child = settings_from_namespace(parse_args(["plant", *argv]))
    assert child.config == settings.config
    assert isinstance(child.config["timing"], can.BitTiming) and child.config["fd"] is True
    assert json.loads(open(bus_json).read())["config"]["receive_own_messages"] is False


def test_a_can_config_file_reaches_the_node_process(tmp_path):
    ini = tmp_path / "can.ini"
    ini.write_text("[default]\ninterface = socketcan\nchannel = vcan7\nbitrate = 250000\nfd = True\n")
    parent = settings_from_namespace(parse_args(["run", "demo", "--can-config", str(ini), "--bus-kwargs",
                                                 "receive_own_messages=True"]))
    assert parent.config["bitrate"] == 250000 and parent.config["receive_own_messages"] is True
    handed = tmp_path / "bus.json"
    handed.write_text(settings_to_json(parent))
    child = settings_from_namespace(parse_args(["ecu", "--bus-json", str(handed)]))
    assert child.config == parent.config


def test_an_output_that_cannot_be_written_is_an_infrastructure_error(tmp_path, monkeypatch, capsys):
    real = orchestrator_module.Orchestrator._finish

    def plots_in_the_way(self, *args):  # before the plots are asked for (they are drawn while the MF4 is written)
        (self.run_dir / "plots").write_text("a file where the plots folder goes")
        return real(self, *args)

    monkeypatch.setattr(orchestrator_module.Orchestrator, "_finish", plots_in_the_way)
    scenario = tmp_path / "s.toml"
    scenario.write_text('[[shift]]\ncommand = "full"\nT = 0.25\ndwell = 0.02\n')
    assert main(["run", str(scenario), "--logs", str(tmp_path / "logs"), "--no-dashboard"]) == 3
    assert "cannot write the report" in capsys.readouterr().err


def test_open_bus_says_what_to_fix():
    with pytest.raises(BusError, match="--channel|interface|CAN"):
        open_bus(BusSettings({"interface": "socketcan"}, "test"))


def test_the_exit_status_table_is_in_the_help(capsys):
    with pytest.raises(SystemExit):
        parse_args(["--help"])
    text = capsys.readouterr().out
    assert "exit status:" in text and EXIT_TABLE.splitlines()[1].strip() in text
    for code in ("0", "1", "2", "3", "4", "130", "143"):
        assert f"  {code} " in text
