"""The plant emulator behind an SLCAN adapter, against the Linux kernel's own slcan driver.

The adapter is the kernel: can-utils' ``slcand`` puts the slcan line discipline on one end of a
null-modem pair of pseudo-terminals (:mod:`pty_bridge`), which makes the network interface slcan0;
``cangw`` bridges slcan0 and vcan0 (the frames the plant receives one way, those it sends the other).
The plant emulator opens the other end with python-can's ``slcan`` interface (pyserial) as a user
opens a CANable (``--interface slcan --channel DEVICE --serial-baudrate BAUD``), the bench and the
soft ECU are on vcan0. A lockstep run through one gear shift must pass and be the run the three
nodes give in one process: every frame the plant sends went through python-can's SLCAN encoder, the
kernel's SLCAN decoder and the gateway, and every frame it receives the other way round.

Lockstep, so nothing depends on the (ten times slower) VM's speed.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from bench.orchestrator import Orchestrator, RunOptions
from bench.recorder import read_log
from bench.scenario import load
from hil_common.bus import embedded_settings
from hil_common.contract import PLANT, load_database, messages_received_by, messages_sent_by

pytestmark = pytest.mark.vcan

HERE = Path(__file__).resolve().parent
SLCAN_IF = "slcan0"
READY_LIMIT_S = 300.0  #: the plant's start in the VM (imports, compiled kernels, the adapter's 2 s settle)
ACK_LIMIT_S = 180.0
# slow periods: few lockstep ticks (5 ms each), few bytes through the serial line per tick
SCENARIO = """
name = "slcan-shift"
clock = "lockstep"
lead_in = 0.02
[plant]
sensor_period = 0.005
truth_period = 0.005
[ecu]
Ts = 0.005
status_period = 0.005
[[shift]]
command = "full"
T = 0.25
dwell = 0.1
"""


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "bench.cli", *args]


def _need_kernel_module(name: str) -> None:
    module = name.replace("-", "_")
    if Path(f"/sys/module/{module}").exists():
        return
    done = subprocess.run(["modprobe", name], capture_output=True, text=True, timeout=60)
    if done.returncode != 0 or not Path(f"/sys/module/{module}").exists():
        pytest.fail(f"SLCAN test: kernel module {name} not loaded (modprobe {name}: {done.stderr.strip()}); the "
                    "tier's kernel needs CONFIG_CAN_SLCAN and CONFIG_CAN_GW", pytrace=False)


def _need_tools(*tools: str) -> None:
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        pytest.fail(f"SLCAN test: {', '.join(missing)} not found (apt-get install can-utils)", pytrace=False)


def _wait(condition, what: str, limit_s: float = 120.0) -> None:
    end = time.monotonic() + limit_s
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"SLCAN test: {what} within {limit_s:g} s", pytrace=False)
        time.sleep(0.05)


def _gateway_rules(vcan: str) -> list[list[str]]:
    """cangw rules: vcan0 -> slcan0 what the plant receives, slcan0 -> vcan0 what it sends."""
    db = load_database()
    rx = {m.frame_id for m in messages_received_by(PLANT, db)} | {db.get_message_by_name("LOCKSTEP_SYNC").frame_id}
    tx = {m.frame_id for m in messages_sent_by(PLANT, db)}
    assert rx and tx and not rx & tx
    rules = [["-s", vcan, "-d", SLCAN_IF, "-f", f"{i:03X}:7FF"] for i in sorted(rx)]
    rules += [["-s", SLCAN_IF, "-d", vcan, "-e", "-f", f"{i:03X}:7FF"] for i in sorted(tx)]
    return rules


@pytest.fixture
def slcan_adapter(vcan_channel):
    """(the plant's serial device, the bridge) with slcan0 up and bridged to vcan0; all undone after."""
    _need_tools("slcand", "cangw", "ip")
    _need_kernel_module("slcan")
    _need_kernel_module("can-gw")
    if Path(f"/sys/class/net/{SLCAN_IF}").exists():
        pytest.fail(f"SLCAN test: {SLCAN_IF} exists already (another slcand?)", pytrace=False)
    bridge = subprocess.Popen([sys.executable, str(HERE / "pty_bridge.py")], stdout=subprocess.PIPE, text=True,
                              stdin=subprocess.DEVNULL)
    started: list = [bridge]
    rules: list = []
    try:
        kernel_side, plant_side = bridge.stdout.readline().split()
        _say(f"null-modem pair {kernel_side} <-> {plant_side}; slcand on {kernel_side}")
        # -o/-c: send the adapter its open/close commands, -s6: 500 kbit/s, -S: the port's speed, -F: stay
        slcand = subprocess.Popen(["slcand", "-o", "-c", "-s6", "-S", "115200", "-F",
                                   kernel_side.removeprefix("/dev/"), SLCAN_IF], stdin=subprocess.DEVNULL)
        started.append(slcand)
        _wait(lambda: Path(f"/sys/class/net/{SLCAN_IF}").exists(), f"slcand did not create {SLCAN_IF}")
        subprocess.run(["ip", "link", "set", "up", SLCAN_IF], check=True, timeout=60)
        for rule in _gateway_rules(vcan_channel):
            subprocess.run(["cangw", "-A", *rule], check=True, timeout=60)
            rules.append(rule)
        _say(f"{SLCAN_IF} up, {len(rules)} gateway rules")
        yield plant_side, bridge
    finally:
        for rule in rules:
            subprocess.run(["cangw", "-D", *rule], timeout=60)
        for proc in reversed(started):
            proc.terminate()
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()


def _say(text: str) -> None:
    """Progress on the tier's console (pytest -s): the VM is slow, and a stall should say where."""
    print(f"[test_slcan {time.strftime('%H:%M:%S')}] {text}", flush=True)


def _read_line(fd: int, limit_s: float) -> bytes:
    """One SLCAN line (up to its CR) from a raw serial device, within ``limit_s``."""
    import select

    line = b""
    end = time.monotonic() + limit_s
    while not line.endswith(b"\r"):
        readable, _, _ = select.select([fd], [], [], max(0.0, end - time.monotonic()))
        if not readable:
            pytest.fail(f"SLCAN test: no complete line from the serial device within {limit_s:g} s (got {line!r})",
                        pytrace=False)
        line += os.read(fd, 1)
    return line


def test_slcan0_carries_frames_both_ways_between_the_serial_line_and_vcan0(slcan_adapter, vcan_channel, make_bus):
    """The kernel's side alone: a frame sent on vcan0 comes out of the serial device as SLCAN text,
    and SLCAN text written to the device arrives on vcan0 (through slcan0 and the gateway)."""
    import can

    device, _ = slcan_adapter
    db = load_database()
    valve, sensor = db.get_message_by_name("VALVE_COMMAND"), db.get_message_by_name("SENSOR_FRAME")
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY)
    try:
        bus = make_bus(can_filters=[{"can_id": sensor.frame_id, "can_mask": 0x7FF, "extended": False}])
        _say("sending VALVE_COMMAND on vcan0")
        bus.send(can.Message(arbitration_id=valve.frame_id, data=bytes([1, 2, 3, 4]), is_extended_id=False))
        line = _read_line(fd, 60)
        while not line.lstrip(b"\r").startswith(b"t"):  # slcand's own commands to the adapter (C, S6, O) first
            line = _read_line(fd, 60)
        assert line.lstrip(b"\r") == f"t{valve.frame_id:03X}401020304\r".encode()
        _say("writing SENSOR_FRAME on the serial line")
        os.write(fd, f"t{sensor.frame_id:03X}8A0A1A2A3A4A5A6A7\r".encode())
        msg = bus.recv(60)
        assert msg is not None, "SENSOR_FRAME written to the serial device never reached vcan0"
        assert (msg.arbitration_id, bytes(msg.data)) == (sensor.frame_id, bytes.fromhex("A0A1A2A3A4A5A6A7"))
    finally:
        os.close(fd)


def test_plant_behind_an_slcan_adapter_serves_a_gear_shift(slcan_adapter, vcan_channel, tmp_path):
    device, _ = slcan_adapter
    scenario = tmp_path / "slcan-shift.toml"
    scenario.write_text(SCENARIO)
    plant = subprocess.Popen(_cli("plant", "--scenario", str(scenario), "--clock", "lockstep", "--quiet",
                                  "--interface", "slcan", "--channel", device, "--serial-baudrate", "115200",
                                  "--bitrate", "500000"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    errors: list[str] = []
    threading.Thread(target=lambda: errors.extend(plant.stderr), daemon=True).start()
    try:
        ready: list[str] = []
        reader = threading.Thread(target=lambda: ready.append(plant.stdout.readline()), daemon=True)
        reader.start()
        _say("plant started on the serial device, waiting for READY")
        reader.join(READY_LIMIT_S)
        assert ready and ready[0].strip() == "READY", f"plant: {ready!r} {''.join(errors[-20:])}"
        _say("plant READY; the bench's run on vcan0")
        logs = tmp_path / "logs"
        # a frame lost on the serial line would stall the lockstep: fail in minutes, naming the node
        run = subprocess.run(_cli("run", str(scenario), "--logs", str(logs), "--no-dashboard", "--attach", "plant",
                                  "--ack-timeout", str(ACK_LIMIT_S), "--interface", "socketcan",
                                  "--channel", vcan_channel),
                             capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=900)
        _say(f"bench exit {run.returncode}")
        plant_out, _ = plant.communicate(timeout=120)  # the bench's STOP ends it
    finally:
        if plant.poll() is None:
            plant.send_signal(signal.SIGINT)
            plant.wait(60)
    runs = sorted(logs.glob("*/metrics.json"))
    assert runs, f"no run folder; exit {run.returncode}\n{run.stdout}\n{run.stderr}"
    metrics = json.loads(runs[0].read_text())
    assert run.returncode == 0, f"{run.stdout}\n{run.stderr}\n{(runs[0].parent / 'summary.md').read_text()}"
    assert plant.returncode == 0, "".join(errors[-20:])
    assert metrics["passed"] and len(metrics["shifts"]) == 1
    summary = json.loads(next(line for line in plant_out.splitlines() if line.startswith("SUMMARY "))[8:])
    assert summary, plant_out
    # the same run as the three nodes in one process: the serial line lost, reordered or changed nothing
    _say("the same run in one process")
    local = Orchestrator(load(str(scenario)), embedded_settings(), RunOptions(logs_dir=tmp_path / "local")).run()
    assert local.passed
    assert metrics["shifts"] == json.loads(json.dumps(local.metrics["shifts"]))
    frames_slcan = [(f.t, f.arbitration_id, f.data) for f in read_log(runs[0].parent / "bus.asc")]
    frames_local = [(f.t, f.arbitration_id, f.data) for f in read_log(local.run_dir / "bus.asc")]
    assert frames_slcan == frames_local
    # and it did go through the kernel's slcan driver: slcan0 carried every frame the plant sent
    stats = Path(f"/sys/class/net/{SLCAN_IF}/statistics")
    plant_ids = {m.frame_id for m in messages_sent_by(PLANT, load_database())}
    sent_by_plant = sum(1 for _, can_id, _ in frames_local if can_id in plant_ids)
    assert int((stats / "rx_packets").read_text()) >= sent_by_plant > 100
