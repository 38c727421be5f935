"""The console script ends without the interpreter's teardown (bench.entry.console): its status and
everything it printed still arrive, through a pipe as on a terminal."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(sys.executable).with_name("clutch-bench")


def _console(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, cwd=cwd, timeout=300,
                          stdin=subprocess.DEVNULL)


pytestmark = pytest.mark.skipif(not SCRIPT.exists(), reason=f"the console script is not installed ({SCRIPT})")


def test_version_usage_error_and_a_run_keep_their_status_and_output(tmp_path):
    version = _console("--version", cwd=tmp_path)
    assert version.returncode == 0 and version.stdout.startswith("clutch-bench ")
    usage = _console("run", "demo", "--bogus", cwd=tmp_path)
    assert usage.returncode == 2 and "unrecognized arguments: --bogus" in usage.stderr
    run = _console("run", "demo", "--no-dashboard", "--logs", str(tmp_path / "logs"), cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    last = run.stdout.splitlines()[-1]
    assert last.startswith("run folder: ")
    folder = Path(tmp_path, last.removeprefix("run folder: "))
    assert (folder / "summary.md").is_file() and (folder / "bus.mf4").is_file() and (folder / "bus.blf").is_file()
