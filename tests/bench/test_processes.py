"""Node processes: dead (exited, or alive without using CPU) told apart from slow (alive, working)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from bench.processes import NodeProcess, cpu_seconds
from hil_common.errors import NodeStartError

pytestmark = pytest.mark.skipif(cpu_seconds(1) is None and sys.platform != "linux", reason="needs /proc")


class _Watched(NodeProcess):
    """NodeProcess's liveness on any command (the real one starts clutch-bench)."""

    def __init__(self, code: str, stall_timeout_s: float):
        self.stall_timeout_s = stall_timeout_s
        self._cpu = (None, time.monotonic())
        self.proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                                     stdin=subprocess.DEVNULL)
        assert self.proc.stdout.readline().strip() == "up"  # past its start-up, which uses CPU

    def log_path_name(self):
        return "x.log"

    def close(self):
        self.proc.kill()
        self.proc.wait(10)


class _Log:
    name = "x.log"


def test_an_exited_process_is_dead():
    p = _Watched("print('up', flush=True)", stall_timeout_s=60)
    p.log_path = _Log()
    p.proc.wait(30)
    assert "exited with status 0" in p.liveness(time.monotonic())


def test_a_process_using_no_cpu_for_the_stall_bound_is_dead():
    p = _Watched("print('up', flush=True); import time; time.sleep(120)", stall_timeout_s=0.5)
    p.log_path = _Log()
    try:
        since = time.monotonic()
        assert p.liveness(since) is None  # the first look only takes its CPU time
        time.sleep(1.0)
        assert "used no CPU" in p.liveness(since)
    finally:
        p.close()


def test_a_busy_process_is_slow_not_dead():
    p = _Watched("print('up', flush=True)\nwhile True: pass", stall_timeout_s=5.0)
    p.log_path = _Log()
    try:
        since = time.monotonic()
        for _ in range(15):
            assert p.liveness(since) is None
            time.sleep(0.1)
    finally:
        p.close()


def test_a_node_process_that_exits_before_ready_is_named_with_its_log(tmp_path):
    proc = NodeProcess("plant", ["--scenario-json", str(tmp_path / "missing.json"), "--interface", "socketcan",
                                 "--channel", "vcan0"], tmp_path / "plant.log", stall_timeout_s=60)
    try:
        with pytest.raises(NodeStartError) as info:
            proc.wait_ready(600, None)
    finally:
        proc.stop(grace_s=0)
    text = str(info.value)
    assert "PLANT did not start" in text and "exited with status 2" in text and "--scenario-json" in text


def test_a_node_process_starts_the_console_scripts_way_without_asammdf_or_scipy(tmp_path, monkeypatch):
    """Python's import profile (on the node's stderr, its log) lists what the node process loaded."""
    monkeypatch.setenv("PYTHONPROFILEIMPORTTIME", "1")
    proc = NodeProcess("plant", ["--scenario-json", str(tmp_path / "missing.json"), "--interface", "socketcan",
                                 "--channel", "vcan0"], tmp_path / "plant.log", stall_timeout_s=60)
    try:
        with pytest.raises(NodeStartError, match="exited with status 2"):
            proc.wait_ready(600, None)
    finally:
        proc.stop(grace_s=0)
    imported = {line.rsplit("|", 1)[-1].strip() for line in (tmp_path / "plant.log").read_text().splitlines()
                if line.startswith("import time:")}
    assert {"can", "numba.np.arraymath", "bench.cli"} <= imported  # the node's whole start-up, lean
    # a refused import is profiled too, as the names it asked for: a package that loaded lists the
    # submodules its own __init__ imports (asammdf.blocks, scipy._lib, pandas)
    assert not {name for name in imported if name.startswith(("asammdf.", "scipy._lib", "pandas"))}
