"""Ctrl-C or SIGTERM at any moment of a command that does not run a loop (report, export, dbc):
never a traceback, the signal's exit status, and nothing left half-written."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time

import pytest

from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict
from hil_common.bus import embedded_settings

ENTRY = "import sys; from bench.entry import main; sys.exit(main())"
DELAYS_S = (0.0, 0.2, 0.5, 0.8, 1.2, 2.0)  # while Python starts, while the commands load, while they work


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    scenario = from_dict({"name": "short", "lead_in": 0.05, "ecu": {"Ts": 0.002},
                          "shift": [{"command": "full", "T": 0.25, "dwell": 0.05}]})
    return Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path_factory.mktemp("logs"))).run().run_dir


@pytest.mark.parametrize("command", [["report"], ["export"], ["dbc"]])
@pytest.mark.parametrize("delay", DELAYS_S)
def test_a_signal_at_any_moment_ends_cleanly(run_dir, tmp_path, command, delay):
    folder = tmp_path / "run"
    shutil.copytree(run_dir, folder)
    argv = command + ([str(folder)] if command[0] != "dbc" else [])
    sig = signal.SIGINT if int(delay * 10) % 2 == 0 else signal.SIGTERM
    proc = subprocess.Popen([sys.executable, "-c", ENTRY, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    time.sleep(delay)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert "Traceback" not in err, err
    assert proc.returncode in (0, 128 + sig, -sig), (proc.returncode, err)
    if proc.returncode == 128 + sig:
        assert "stopped by" in err
    metrics = folder / "metrics.json"
    if metrics.exists():  # whichever report is there is whole
        assert json.loads(metrics.read_text())["frames"] > 0
    signals = folder / "signals" / "signals.json"
    if signals.exists():
        json.loads(signals.read_text())


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_modules_load_stops_the_command_before_it_starts(sig):
    """The signal lands inside an import (sent by an import hook as bench.cli is looked for): it sets
    the flag the command reads, never raises there (where Python can only print it as "Exception
    ignored", and the import goes on), and the command ends with the signal's status."""
    code = ("import os, sys\n"
            "class Hook:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'bench.cli':\n"
            f"            os.kill(os.getpid(), {int(sig)})\n"
            "        return None\n"
            "sys.meta_path.insert(0, Hook())\n"
            "sys.argv = ['clutch-bench', 'dbc']\n"
            "from bench.entry import main\n"
            "sys.exit(main())\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
    assert proc.returncode == 128 + sig, (proc.returncode, proc.stderr)
    assert f"clutch-bench dbc: stopped by {signal.Signals(sig).name} before it started" in proc.stderr
    assert proc.stdout == ""  # the command did not run
