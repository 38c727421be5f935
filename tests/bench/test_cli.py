"""The command line: --help everywhere, bad options named with exit status 2."""

import subprocess
import sys

import pytest

from bench.cli import main, parse_args

COMMANDS = ["run", "plant", "ecu", "report", "dbc"]


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "bench.cli", *args], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=120)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_on_every_command(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        parse_args([command, "--help"])
    assert exit_.value.code == 0
    assert "usage: clutch-bench " + command in capsys.readouterr().out


def test_each_command_is_parsed_by_its_own_module_alone():
    import argparse

    from bench.cli import COMMAND_MODULES, build_parser

    def choices(parser):
        return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices

    assert set(choices(build_parser())) == set(COMMAND_MODULES)  # every command has its module named
    for command in COMMAND_MODULES:
        assert command in choices(build_parser(command))


def test_bus_options_are_python_can_spelling():
    args = parse_args(["run", "--interface", "socketcan", "--channel", "vcan0", "--bitrate", "500000", "--fd"])
    assert (args.interface, args.channel, args.bitrate, args.fd) == ("socketcan", "vcan0", 500000, True)
    assert "channel" not in parse_args(["run"])  # unset options stay absent (SUPPRESS)


@pytest.mark.parametrize(("argv", "needle"), [
    (["run", "--clock", "sometimes"], "--clock"),
    (["run", "--interface", "nonsense"], "--interface"),
    (["run", "--ts", "fast"], "--ts"),
    (["dbc", "--ts", "-1"], "--ts"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_options_exit_2_naming_the_option(argv, needle, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    assert needle in capsys.readouterr().err


def test_bad_scenario_values_exit_2_naming_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[ecu]\nTs = "fast"\n[[shift]]\ncommand = "full"\nT = 0.7\n')
    assert main(["run", str(bad), "--logs", str(tmp_path)]) == 2
    assert "ecu.Ts" in capsys.readouterr().err
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('[plant]\npipe = "short"\n[[shift]]\ncommand = "full"\nT = 0.7\n')
    assert main(["run", str(unknown), "--logs", str(tmp_path)]) == 2
    assert "plant.pipe" in capsys.readouterr().err
    assert main(["run", "no-such-scenario", "--logs", str(tmp_path)]) == 2
    assert "no-such-scenario" in capsys.readouterr().err


def test_node_commands_need_a_shared_bus(capsys):
    assert main(["plant"]) == 2
    assert "--interface" in capsys.readouterr().err


def test_report_of_a_missing_folder_is_a_usage_error(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "RUN_DIR" in capsys.readouterr().err


def test_dbc_lists_messages_and_bus_load():
    out = _cli("dbc", "--ts", "0.0002", "--ts", "0.001")
    assert out.returncode == 0, out.stderr
    assert "SENSOR_FRAME" in out.stdout and "OVERLOAD" in out.stdout  # 0.2 ms exceeds 1 Mbit/s
