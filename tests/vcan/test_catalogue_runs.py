"""Other catalogues on a real SocketCAN bus: the supplier's (29-bit, big-endian, E2E profiles 5 and
11, a multiplexed status) and the CAN FD variant of the project's, each with the plant and the
soft ECU as node processes on vcan0 in lockstep, captured by candump.

vcan0 carries CAN FD frames when its MTU is 72 (CANFD_MTU: vcan's default, and what
tools/vcan_tier.sh sets). Python runs about ten times slower in the tier's virtual machine:
lockstep only, nothing depends on speed. Only this file: ``tools/vcan_tier.sh -k test_catalogue``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import can
import cantools
import pytest
from e2e.p05 import e2e_p05_check
from e2e.p11 import E2E_P11_DATAID_NIBBLE, e2e_p11_check

from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import from_dict
from hil_common.bus import embedded_settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the shared catalogue helpers
from catalogues.compare import (FD_DBC, FIGURES, SUPPLIER_DBC, SUPPLIER_MAPPING,  # noqa: E402
                                differences_beyond_quantisation)
from raw_sockets import wait_until_listening  # noqa: E402

pytestmark = pytest.mark.vcan

SUPPLIER = {"dbc": str(SUPPLIER_DBC), "mapping": str(SUPPLIER_MAPPING)}
FD = {"dbc": str(FD_DBC)}


#: one short shift at slow periods (few lockstep ticks in a slow VM). The status period is half the
#: others: the supplier's multiplexed status then carries x* (page 0) every Ts, as the project's
#: ECU_STATUS does (tests/bench/test_run_catalogues.py says why that matters)
SCENARIO = """
name = "vcan-catalogue"
clock = "lockstep"
lead_in = 0.02
[plant]
pipeline = "short-rigid"
sensor_period = 0.01
truth_period = 0.01
[ecu]
Ts = 0.01
status_period = 0.005
[[shift]]
command = "full"
T = 0.25
dwell = 0.05
"""


def scenario_toml(catalogue: dict | None) -> str:
    """The scenario file, with the catalogue's [catalogue] table (absolute paths)."""
    table = "".join(f'{key} = "{value}"\n' for key, value in (catalogue or {}).items())
    return SCENARIO + (f"[catalogue]\n{table}" if table else "")


def scenario(catalogue: dict | None):
    return from_dict(tomllib.loads(scenario_toml(catalogue)))


def _captured_run(catalogue: dict, tmp: Path, channel: str, *extra: str):
    """``clutch-bench run`` with the plant and the ECU as node processes on ``channel``, as a user
    starts it: (metrics, run folder, candump -L frames)."""
    scenario_file = tmp / "scenario.toml"
    scenario_file.write_text(scenario_toml(catalogue))
    capture = tmp / "capture.log"
    with open(capture, "w") as out:
        candump = subprocess.Popen(["candump", "-L", channel], stdout=out, stdin=subprocess.DEVNULL)
        try:
            wait_until_listening()
            proc = subprocess.run([sys.executable, "-m", "bench.cli", "run", str(scenario_file), "--logs",
                                   str(tmp / "logs"), "--no-dashboard", "--interface", "socketcan", "--channel",
                                   channel, *extra], capture_output=True, text=True, stdin=subprocess.DEVNULL,
                                  timeout=1500)
        finally:
            time.sleep(0.5)  # the last frames reach candump's socket
            candump.send_signal(signal.SIGINT)
            candump.wait(30)
    runs = sorted((tmp / "logs").glob("*/metrics.json"))
    assert runs, f"no run folder; exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    run_dir = runs[0].parent
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}\n{_node_logs(run_dir)}"
    metrics = json.loads(runs[0].read_text())
    assert metrics["run"]["processes"] is True
    return metrics, run_dir, list(can.io.CanutilsLogReader(str(capture)))


def _node_logs(run_dir: Path) -> str:
    return "".join(f"{p.name}: {p.read_text()[-2000:]}\n" for p in sorted(run_dir.glob("*.log")) if p.name != "bus.log")


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """The same scenario in process on the embedded bus under the project's catalogue: (shifts, frames)."""
    result = Orchestrator(scenario(None), embedded_settings(), RunOptions(logs_dir=tmp_path_factory.mktemp("local"))).run()
    assert result.passed, result.error
    return result.metrics["shifts"], list(can.BLFReader(str(result.run_dir / "bus.blf")))


@pytest.fixture(scope="module")
def supplier_on_vcan(tmp_path_factory, vcan_channel):
    return _captured_run(SUPPLIER, tmp_path_factory.mktemp("supplier"), vcan_channel)


@pytest.fixture(scope="module")
def fd_on_vcan(tmp_path_factory, vcan_channel):
    mtu = Path(f"/sys/class/net/{vcan_channel}/mtu")
    if mtu.exists() and int(mtu.read_text()) != 72:
        pytest.fail(f"{vcan_channel} has MTU {mtu.read_text().strip()}: CAN FD needs 72 "
                    f"(ip link set {vcan_channel} down; ip link set {vcan_channel} mtu 72 up)", pytrace=False)
    return _captured_run(FD, tmp_path_factory.mktemp("fd"), vcan_channel, "--fd")


def test_supplier_catalogue_with_node_processes_on_vcan(supplier_on_vcan, project):
    metrics, run_dir, _ = supplier_on_vcan
    assert metrics["passed"] and len(metrics["shifts"]) == 1
    assert metrics["catalogue"]["catalogue"] == str(SUPPLIER_DBC)
    # the project's catalogue, in process on the embedded bus, gives the same figures within what
    # quantisation explains (tests/catalogues/compare.py)
    project_shifts, project_frames = project
    assert differences_beyond_quantisation(project_shifts, metrics["shifts"], project_frames) == []
    assert metrics["shifts"][0]["rms_pressure_error"] is None  # pressure_ref: absent, not available
    assert "rms_pressure_error" in metrics["shifts"][0]["not_available"]


def test_the_capture_holds_the_suppliers_frames(supplier_on_vcan):
    _, _, frames = supplier_on_vcan
    db = cantools.database.load_file(str(SUPPLIER_DBC), strict=True)
    by_id = {m.frame_id: m for m in db.messages}
    mine = [f for f in frames if f.is_extended_id and f.arbitration_id in by_id]
    assert {by_id[f.arbitration_id].name for f in mine} == {m.name for m in db.messages}
    assert not [f for f in frames if not f.is_extended_id and f.arbitration_id in by_id]
    for f in mine:
        db.decode_message(f.arbitration_id, f.data)  # strict: every payload is the matrix's
    for name, data_id in (("CSC_PosPress", 0x0A31), ("CSC_SupplyCoil", 0x0A32)):
        sent = [f for f in mine if f.arbitration_id == db.get_message_by_name(name).frame_id]
        assert len(sent) > 20 and all(e2e_p05_check(bytes(f.data), data_id) for f in sent), name
    command = [f for f in mine if f.arbitration_id == db.get_message_by_name("CSC_ValveCmd").frame_id]
    assert len(command) > 20
    assert all(e2e_p11_check(bytearray(f.data), 0x0B12, data_id_mode=E2E_P11_DATAID_NIBBLE, offset=2) for f in command)
    status = db.get_message_by_name("CSC_Status")
    pages = [db.decode_message(f.arbitration_id, f.data)["StatPage"] for f in mine if f.arbitration_id == status.frame_id]
    assert set(pages) == {0, 1} and all(a != b for a, b in zip(pages, pages[1:]))


def test_fd_catalogue_on_vcan_sends_fd_frames_with_bitrate_switch(fd_on_vcan, project):
    metrics, _, frames = fd_on_vcan
    assert metrics["passed"]
    db = cantools.database.load_file(str(FD_DBC), strict=True)
    sensor_truth = db.get_message_by_name("SENSOR_TRUTH")
    fd = [f for f in frames if f.is_fd]
    assert fd and {f.arbitration_id for f in fd} == {sensor_truth.frame_id}
    assert all(f.bitrate_switch and len(f.data) == sensor_truth.length for f in fd)  # the DBC's CANFD_BRS = 1
    for f in fd:
        db.decode_message(f.arbitration_id, f.data)
    classic = {db.get_message_by_name(n).frame_id for n in ("VALVE_COMMAND", "ECU_STATUS")}
    assert classic <= {f.arbitration_id for f in frames if not f.is_fd}
    # same signals and scalings as the project's catalogue: the same figures
    for ours, theirs in zip(project[0], metrics["shifts"], strict=True):
        for name in FIGURES:
            assert theirs[name] == pytest.approx(ours[name], rel=1e-9, abs=1e-12), name
