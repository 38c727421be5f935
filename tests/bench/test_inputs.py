"""Bad inputs of every class: exit status 2, one line naming the input and what was expected,
no traceback, and nothing written (the run folder's parent is not even created)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from bench.cli import main

SHIFT = '[[shift]]\ncommand = "full"\nT = 0.5\n'


def _scenario(tmp_path: Path, text: str, name: str = "s.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _refused(argv: list[str], capsys, *needles: str, logs: Path | None = None) -> str:
    """Run the CLI in-process; it must exit 2 with one line naming the input; nothing may be written."""
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err
    if logs is not None:
        assert not logs.exists(), f"{logs} was written"
    return err


BOOLEAN_AS_NUMBER = [
    ("[plant]\nps = true\n", "plant.ps"),
    ("[plant]\nh = true\n", "plant.h"),
    ("[plant]\nsensor_period = true\n", "plant.sensor_period"),
    ("[plant]\nn_modes = true\n", "plant.n_modes"),
    ("[plant]\nAf_table = [[0.0, true], [0.0, 1e-6]]\n", "plant.Af_table"),
    ("[ecu]\nTs = true\n", "ecu.Ts"),
    ("[ecu]\nstatus_period = false\n", "ecu.status_period"),
    ("[thresholds]\nrms_error = true\n", "thresholds.rms_error"),
    ("[thresholds]\ntimeouts = true\n", "thresholds.timeouts"),
    ("lead_in = true\n", "lead_in"),
]


@pytest.mark.parametrize(("text", "key"), BOOLEAN_AS_NUMBER)
def test_a_boolean_is_never_a_number(tmp_path, capsys, text, key):
    logs = tmp_path / "logs"
    _refused(["run", _scenario(tmp_path, text + SHIFT), "--logs", str(logs)], capsys, f"`{key}`", "True" if
             "true" in text else "False", logs=logs)


def test_a_boolean_shift_time_names_the_shift(tmp_path, capsys):
    logs = tmp_path / "logs"
    _refused(["run", _scenario(tmp_path, '[[shift]]\ncommand = "full"\nT = true\n'), "--logs", str(logs)], capsys,
             "`shift[0].T`", logs=logs)


@pytest.mark.parametrize(("text", "key"), [
    ("[plant]\nsensor_period = 0.000015\n", "plant.sensor_period"),  # not a multiple of h = 10 us
    ("[plant]\ntruth_period = 0.0010005\n", "plant.truth_period"),  # not whole microseconds
    ("[ecu]\nTs = 0.000025\n", "ecu.Ts"),
    ("[ecu]\nstatus_period = 0.0000155\n", "ecu.status_period"),
    ("[plant]\nh = 3e-6\n", "ecu.Ts"),  # 2 ms is not a multiple of 3 us
    ("[plant]\nh = 3e-6\n[ecu]\nTs = 0.003\nstatus_period = 0.003\n", "the period of message"),  # 1 ms, 10 ms
    ("[plant]\nsensor_period = 0.07\n", "plant.sensor_period"),  # beyond the 16-bit microseconds of the frames
    ("[plant]\nps = 9e6\n", "plant.ps"),  # beyond the supply pressure sensor's range
    ("[plant]\nn_modes = 500\n", "plant.n_modes"),
    ("[plant]\nAf_table = [[1.0, 0.5], [0.0, 1e-6]]\n", "Af_table"),  # not increasing
    ("[plant]\nAf_table = [1.0, 2.0]\n", "plant.Af_table"),
    ("[plant]\npipeline = \"\"\n", "plant.pipeline"),
    ('name = "../../etc"\n', "name"),
    ('name = 5\n', "name"),
    ('base = 5\n', "base"),
    ('[ecu]\nreal = true\n', "ecu.real"),  # a key that did nothing is unknown now
    ('[[fault]]\nat = 0.1\ntype = "SUPPLY_PRESSURE"\nvalue = -1.0\n', "fault[0].value"),
    ('[[fault]]\nat = 0.1\ntype = "POSITION_OFFSET"\nvalue = 1e31\n', "fault[0].value"),
    ('[thresholds]\ntimeouts = 0.5\n', "thresholds.timeouts"),
])
def test_periods_tables_and_combinations_are_checked_before_anything_is_written(tmp_path, capsys, text, key):
    logs = tmp_path / "logs"
    _refused(["run", _scenario(tmp_path, text + SHIFT), "--logs", str(logs)], capsys, key, logs=logs)


@pytest.mark.parametrize("kind", ["binary", "not-utf8", "folder", "fifo", "oversized", "unreadable", "missing"])
@pytest.mark.parametrize("option", ["scenario", "--can-config", "--scenario-json"])
def test_files_that_cannot_be_read_or_decoded(tmp_path, capsys, kind, option):
    path = tmp_path / f"input.{kind}"
    if kind == "binary":
        path.write_bytes(bytes(range(256)) * 4)
    elif kind == "not-utf8":
        path.write_bytes(b'name = "caf\xe9"\n' + SHIFT.encode())
    elif kind == "folder":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "oversized":
        path.write_text("\n".join(f"k{i} = {i}" for i in range(200_000)))  # 2.3 MB of keys
    elif kind == "unreadable":
        path = Path("/proc/self/mem")  # stat says a regular file; reading it fails (OSError), even for root
    logs = tmp_path / "logs"
    if option == "scenario":
        argv = ["run", str(path), "--logs", str(logs)]
    elif option == "--can-config":
        argv = ["run", "demo", "--can-config", str(path), "--logs", str(logs)]
    else:
        argv = ["plant", "--scenario-json", str(path), "--interface", "socketcan", "--channel", "vcan0"]
    name = {"scenario": "`scenario`", "--can-config": "`--can-config`", "--scenario-json": "`--scenario-json`"}[option]
    _refused(argv, capsys, name, logs=logs)


@pytest.mark.parametrize(("make", "needle"), [
    (lambda tmp: tmp / "a-file", "a file"),
    (lambda tmp: Path("/dev/null/logs"), "Not a directory"),
    (lambda tmp: Path("/proc/no-such-folder/logs"), "/proc/no-such-folder"),
])
def test_output_locations_that_cannot_be_written_are_found_before_the_run(tmp_path, capsys, make, needle):
    (tmp_path / "a-file").write_text("in the way")
    logs = make(tmp_path)
    _refused(["run", "demo", "--logs", str(logs)], capsys, "`--logs`", needle)


def test_a_read_only_logs_folder_is_found_before_the_run(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as root: permissions do not stop writing (the /proc case above covers it)")
        _refused(["run", "demo", "--logs", str(ro / "logs")], capsys, "`--logs`")
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize(("argv", "needle"), [
    (["dbc", "--bitrate", "0"], "--bitrate"),
    (["run", "demo", "--interface", "virtual", "--bitrate", "0"], "--bitrate"),
    (["run", "demo", "--channel", ""], "--channel"),
    (["run", ""], "scenario"),
    (["run", "demo", "--pipeline", ""], "plant.pipeline"),
    (["run", "demo", "--ts", "0"], "--ts"),
    (["run", "demo", "--ack-timeout", "-1"], "--ack-timeout"),
])
def test_no_silent_fallback_for_user_values(tmp_path, capsys, argv, needle):
    """``x or default`` would take 0 or an empty string for "not given": every one is an error.

    (An option argparse refuses gets its usage line and then the one error line naming it.)"""
    try:
        code = main(argv + (["--logs", str(tmp_path / "logs")] if argv[0] == "run" else []))
    except SystemExit as exit_:
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2 and needle in err.strip().splitlines()[-1] and "Traceback" not in err, err
    assert not (tmp_path / "logs").exists()


def test_a_bad_python_can_config_file_is_named(tmp_path, capsys):
    bad = tmp_path / "can.ini"
    bad.write_text("interface = socketcan\n")  # no section
    _refused(["run", "demo", "--can-config", str(bad), "--logs", str(tmp_path / "logs")], capsys, "`--can-config`",
             "section")
    bad.write_text("[default]\ninterface = socketcan\nbitrate = fast\n")
    _refused(["run", "demo", "--can-config", str(bad), "--logs", str(tmp_path / "logs")], capsys, "bitrate", "fast")


def test_a_bad_environment_bound_is_named(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CLUTCH_BENCH_ACK_TIMEOUT", "soon")
    _refused(["run", "demo", "--logs", str(tmp_path / "logs")], capsys, "CLUTCH_BENCH_ACK_TIMEOUT", "soon")


def test_an_oversized_file_is_refused_before_it_is_parsed(tmp_path):
    """10 MB of keys once took seconds and 250 MB to refuse; the size is now checked before reading."""
    huge = tmp_path / "huge.toml"
    huge.write_text("\n".join(f"k{i} = {i}" for i in range(900_000)))
    out = subprocess.run([sys.executable, "-m", "bench.cli", "run", str(huge), "--logs", str(tmp_path / "logs")],
                         capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=120)
    assert out.returncode == 2 and "at most 1 MiB" in out.stderr and out.stderr.count("\n") == 1
