"""The plant emulator behind an SLCAN adapter, against the Linux kernel's own slcan driver.

The adapter is the kernel: can-utils' ``slcand`` puts the slcan line discipline on one end of a
null-modem pair of pseudo-terminals (:mod:`pty_bridge`), which makes the network interface slcan0;
``cangw`` bridges slcan0 and vcan0 (the frames the plant receives one way, those it sends the other).
The plant emulator opens the other end with python-can's ``slcan`` interface (pyserial), its bus
resolved from the options a user gives for a CANable (``--interface slcan --channel DEVICE
--serial-baudrate BAUD``); the bench and the
soft ECU are on vcan0. A lockstep run through one gear shift must pass and be the run the three
nodes give on the embedded bus: every frame the plant sends went through python-can's SLCAN encoder, the
kernel's SLCAN decoder and the gateway, and every frame it receives the other way round.

Lockstep, so nothing depends on the (ten times slower) VM's speed.
"""

from __future__ import annotations

import os
import shutil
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
ACK_LIMIT_S = 180.0  #: a frame lost on the serial line stalls the lockstep: fail in minutes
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


def _slcan_settings(device: str):
    """The plant's bus as its command line gives it (``clutch-bench plant --interface slcan ...``)."""
    import argparse

    from hil_common.bus import add_bus_arguments, settings_from_namespace

    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return settings_from_namespace(parser.parse_args(["--interface", "slcan", "--channel", device,
                                                      "--serial-baudrate", "115200", "--bitrate", "500000"]))


def test_plant_behind_an_slcan_adapter_serves_a_gear_shift(slcan_adapter, vcan_channel, tmp_path):
    """The plant on python-can's slcan interface, the bench and the soft ECU on vcan0, in lockstep.

    Every node runs in this process (threads: the plant's lockstep runner, the bench's driver),
    as ``clutch-bench plant --clock lockstep`` and ``clutch-bench run --attach plant`` build them:
    a process start costs minutes in the VM. The host tier runs the plant's own command on an
    SLCAN device (tests/test_slcan_pty.py)."""
    from bench.commands.node_cmds import build_node
    from hil_common.bus import open_bus, resolve_settings
    from hil_common.clock import LockstepRunner

    device, _ = slcan_adapter
    scenario_file = tmp_path / "slcan-shift.toml"
    scenario_file.write_text(SCENARIO)
    scenario = load(str(scenario_file))
    settings = _slcan_settings(device)
    assert settings.config["tty_baudrate"] == 115200
    plant = build_node("plant", None, scenario, "lockstep")
    plant.bus = open_bus(settings, rx_ids=plant.rx_keys())
    runner = LockstepRunner(plant, liveness_timeout_s=ACK_LIMIT_S)
    failure: list[BaseException] = []

    def serve():
        try:
            runner.run()
        except BaseException as exc:  # reported by the assertion below
            failure.append(exc)

    thread = threading.Thread(target=serve, name="plant-on-slcan", daemon=True)
    thread.start()
    try:
        _say("plant on the serial device; the bench and the soft ECU on vcan0")
        bench_bus = resolve_settings({"interface": "socketcan", "channel": vcan_channel})
        result = Orchestrator(scenario, bench_bus, RunOptions(logs_dir=tmp_path / "logs", attach=("plant",),
                                                              processes=False, ack_timeout_s=ACK_LIMIT_S)).run()
        _say(f"bench: {result.status}")
        thread.join(ACK_LIMIT_S)  # the bench's STOP ends the plant's runner
        assert not thread.is_alive(), "the plant did not stop on the bench's STOP"
    finally:
        plant.bus.shutdown()
    assert not failure, f"the plant failed: {failure[0]!r}"
    assert result.status == "completed" and result.passed, f"{result.error}\n{(result.run_dir / 'summary.md').read_text()}"
    assert runner.stopped and runner.bad_syncs == 0 and runner.steps > 50
    assert plant.frames_rejected == 0
    metrics = result.metrics
    assert metrics["run"]["bus"]["interface"] == "socketcan" and len(metrics["shifts"]) == 1
    # the same run as the three nodes on the embedded bus: the serial line lost, reordered or changed nothing
    _say("the same run on the embedded bus")
    local = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path / "local")).run()
    assert local.passed
    assert metrics["shifts"] == local.metrics["shifts"]
    # (the attached plant is driven by LOCKSTEP_SYNC frames, which hosted nodes do without; within a
    # tick, frames from two sides of the gateway may be recorded in either order)
    sync_ids = {m.frame_id for m in load_database().messages if m.name.startswith("LOCKSTEP_")}

    def frames(run_dir):
        return sorted((f.t, f.arbitration_id, bytes(f.data)) for f in read_log(run_dir / "bus.asc")
                      if f.arbitration_id not in sync_ids)

    frames_local = frames(local.run_dir)
    assert frames(result.run_dir) == frames_local
    # and it did go through the kernel's slcan driver: slcan0 carried every frame the plant sent
    stats = Path(f"/sys/class/net/{SLCAN_IF}/statistics")
    plant_ids = {m.frame_id for m in messages_sent_by(PLANT, load_database())}
    sent_by_plant = sum(1 for _, can_id, _ in frames_local if can_id in plant_ids)
    assert int((stats / "rx_packets").read_text()) >= sent_by_plant > 50
