"""The three nodes as separate processes on vcan0, started as a user starts them, plus interop
with can-utils (cansend, candump) and python-can's player.

Python runs about ten times slower in the tier's virtual machine: nothing here asserts on
speed; realtime parts use slow periods and bounded waits.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from bench.metrics import decode_frames
from bench.orchestrator import Orchestrator, RunOptions
from bench.recorder import read_log
from bench.scenario import load
from hil_common.bus import embedded_settings
from hil_common.codec import Codec
from hil_common.contract import dbc_path
from raw_sockets import wait_until_listening

pytestmark = pytest.mark.vcan

CODEC = Codec()
# Periods slow enough that a realtime plant in the (ten times slower) VM keeps up with a replay.
SCENARIO = """
name = "vcan-shift"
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
T = 0.5
dwell = 0.2
"""
SLOW_REALTIME = """
name = "vcan-realtime"
clock = "realtime"
[plant]
sensor_period = 0.005
truth_period = 0.01
[ecu]
Ts = 0.01
status_period = 0.01
[[shift]]
command = "full"
T = 0.7
"""


# Slower still, for a standalone soft ECU judged on one request: its sensor timeout (10 sensor
# periods) is 200 ms, so a VM starved of CPU for a moment does not fault it in the middle.
SLOWER_REALTIME = SLOW_REALTIME.replace("sensor_period = 0.005", "sensor_period = 0.02").replace(
    "truth_period = 0.01", "truth_period = 0.02").replace("Ts = 0.01", "Ts = 0.02").replace(
    "status_period = 0.01", "status_period = 0.02")


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "bench.cli", *args]


def _bus_args(channel: str) -> list[str]:
    return ["--interface", "socketcan", "--channel", channel]


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "vcan-shift.toml"
    path.write_text(SCENARIO)
    return path


@pytest.fixture(scope="module")
def vcan_run(scenario_file, tmp_path_factory, vcan_channel) -> tuple[Path, Path]:
    """One run of the three node processes on vcan0, captured by candump -L: (run folder, capture)."""
    tmp = tmp_path_factory.mktemp("vcan-run")
    dump = tmp / "candump.log"
    with open(dump, "w") as out:
        candump = subprocess.Popen(["candump", "-L", vcan_channel], stdout=out, stdin=subprocess.DEVNULL)
        try:
            wait_until_listening()
            run_dir = _run_on_vcan(scenario_file, tmp / "logs", vcan_channel)
        finally:
            candump.send_signal(signal.SIGINT)
            candump.wait(30)
    return run_dir, dump


def _run_on_vcan(scenario_file: Path, logs: Path, channel: str) -> Path:
    proc = subprocess.run(_cli("run", str(scenario_file), "--logs", str(logs), "--no-dashboard", *_bus_args(channel)),
                          capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=900)
    runs = sorted(logs.glob("*/metrics.json"))
    assert runs, f"no run folder; exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}\n{(runs[0].parent / 'summary.md').read_text()}"
    return runs[0].parent


def test_processes_on_vcan_give_the_same_run_as_in_process(vcan_run, scenario_file, tmp_path):
    vcan_dir, _ = vcan_run
    metrics = json.loads((vcan_dir / "metrics.json").read_text())
    assert metrics["run"]["processes"] is True and metrics["run"]["bus"]["interface"] == "socketcan"
    local = Orchestrator(load(str(scenario_file)), embedded_settings(), RunOptions(logs_dir=tmp_path / "local")).run()
    assert local.passed and metrics["passed"]
    assert metrics["shifts"] == json.loads(json.dumps(local.metrics["shifts"]))  # identical in lockstep
    # node processes follow LOCKSTEP_SYNC and answer with acknowledgements; nodes the bench hosts
    # get their time as an argument and have neither: every other frame is the same, at the same time
    lockstep = {CODEC[n].frame_id for n in ("LOCKSTEP_SYNC", "LOCKSTEP_ACK_PLANT", "LOCKSTEP_ACK_ECU")}

    def frames(run_dir):
        return sorted((f.t, f.arbitration_id, f.data) for f in read_log(run_dir / "bus.asc")
                      if f.arbitration_id not in lockstep)

    frames_vcan, frames_local = frames(vcan_dir), frames(local.run_dir)
    assert len(frames_vcan) > 100 and frames_vcan == frames_local


def test_e2e_counters_are_never_frozen_on_the_wire(vcan_run):
    _, dump = vcan_run
    frames = list(can.io.CanutilsLogReader(str(dump)))
    for name in ("SENSOR_FRAME", "VALVE_COMMAND"):
        counters = [m.data[1] & 0x0F for m in frames if m.arbitration_id == CODEC[name].frame_id]
        assert len(counters) > 50
        assert all((b - a) % 15 == 1 for a, b in zip(counters, counters[1:])), name
    # the capture, made by a tool no one here wrote, decodes with the project's DBC
    decoded = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", str(dbc_path())],
                             stdin=open(dump), capture_output=True, text=True, timeout=300)
    assert decoded.returncode == 0, decoded.stderr
    lines = decoded.stdout.splitlines()
    assert len(lines) == len(frames)
    names = {m.name for m in CODEC.db.messages}
    undecoded = [line for line in lines if not re.search(r" :: (\w+)\(", line)
                 or re.search(r" :: (\w+)\(", line).group(1) not in names]
    assert not undecoded[:5]
    assert any(" :: SENSOR_FRAME(" in line for line in lines)


class _Node:
    """A node process started as a user starts it; READY on stdout once its bus is open.

    Its stderr is drained by a thread (a full pipe would stop the node) and kept for the messages."""

    def __init__(self, role: str, scenario: Path, channel: str, clock: str = "realtime"):
        self.role = role
        self.proc = subprocess.Popen(_cli(role, "--scenario", str(scenario), "--clock", clock, "--quiet",
                                          *_bus_args(channel)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, stdin=subprocess.DEVNULL)
        self.errors: list[str] = []
        threading.Thread(target=lambda: self.errors.extend(self.proc.stderr), daemon=True).start()
        line = self.proc.stdout.readline()
        assert line.strip() == "READY", f"{role}: {line!r} {self.stderr()}"

    def stderr(self, lines: int = 20) -> str:
        return "".join(self.errors[-lines:])

    def stop(self) -> dict:
        self.proc.send_signal(signal.SIGINT)
        out, _ = self.proc.communicate(timeout=120)
        summary = [line for line in out.splitlines() if line.startswith("SUMMARY ")]
        assert summary, f"no summary: {out}\n{self.stderr()}"
        return json.loads(summary[-1][len("SUMMARY "):])


def test_shift_request_injected_with_cansend_is_served_by_the_soft_ecu(tmp_path, vcan_channel, make_bus):
    scenario = tmp_path / "rt.toml"
    scenario.write_text(SLOWER_REALTIME)
    sniffer = make_bus(can_filters=[{"can_id": CODEC["ECU_STATUS"].frame_id, "can_mask": 0x7FF, "extended": False}])
    plant, ecu = _Node("plant", scenario, vcan_channel), _Node("ecu", scenario, vcan_channel)
    served, requests, faults = None, 0, []
    try:
        # a VM starved of CPU can still make the ECU fault (its correct reaction: a command that came late
        # timed out at the plant, whose driver then carried no current): clear it and ask again
        for _ in range(6):
            status = _wait_for_status(sniffer, lambda s: s["EcuState"] in (1, 5), 120, ecu)  # ENGAGED or FAULT
            if status["EcuState"] == 5:
                faults.append(("before the request", status["FaultCode"]))
                subprocess.run(["cansend", vcan_channel, "120#04010000"], check=True, timeout=30)  # CLEAR_FAULT
                requests += 1
                _wait_for_status(sniffer, lambda s: s["EcuState"] == 1, 120, ecu)
            # FULL_SHIFT (3), request id 0x2A, T = 0.700 s = 0x02BC, little-endian
            subprocess.run(["cansend", vcan_channel, "120#032ABC02"], check=True, timeout=30)
            requests += 1
            status = _wait_for_status(sniffer, lambda s: s["StatusRequestId"] == 0x2A or s["EcuState"] == 5, 120, ecu)
            if status["StatusRequestId"] == 0x2A:
                served = status
                break
            faults.append(("after the request", status["FaultCode"]))
    finally:
        ecu_summary, plant_summary = ecu.stop(), plant.stop()
    # ECU_STATUS.StatusRequestId is the last request the ECU accepted: this one
    assert served is not None, (f"the ECU faulted each time (fault codes {faults}); ECU summary {ecu_summary}; "
                                f"plant summary {plant_summary}; ECU stderr:\n{ecu.stderr()}\nplant stderr:\n"
                                f"{plant.stderr()}")
    assert ecu_summary["messages"]["SHIFT_REQUEST"]["frames"] == requests
    assert ecu_summary["messages"]["SENSOR_FRAME"]["frames"] > 0
    assert plant_summary["messages"]["VALVE_COMMAND"]["frames"] > 0


def _wait_for_status(bus, predicate, limit_s: float, ecu: _Node) -> dict:
    end = time.monotonic() + limit_s
    mc = CODEC["ECU_STATUS"]
    status = None
    while time.monotonic() < end:
        msg = bus.recv(timeout=1.0)
        if msg is not None and msg.arbitration_id == mc.frame_id:
            status = mc.decode(bytes(msg.data))
            if predicate(status):
                return status
    raise AssertionError(f"the ECU never reported the expected state; its last status {status}; "
                         f"alive {ecu.proc.poll() is None}; its stderr:\n{ecu.stderr()}")


def test_node_sockets_get_a_large_receive_queue(vcan_channel):
    """A node starved of CPU for a moment finds its frames queued, not dropped by the kernel."""
    import socket as socket_module

    from hil_common.bus import RX_BUFFER_BYTES, BusSettings, open_bus

    bus = open_bus(BusSettings({"interface": "socketcan", "channel": vcan_channel}, "test"))
    try:
        size = bus.socket.getsockopt(socket_module.SOL_SOCKET, socket_module.SO_RCVBUF)
    finally:
        bus.shutdown()
    assert size >= RX_BUFFER_BYTES  # the tier runs as root: SO_RCVBUFFORCE passes net.core.rmem_max


def test_kernel_filters_keep_other_frames_out_of_a_node(vcan_channel, make_bus):
    from hil_common.bus import BusSettings, open_bus
    from plant_emulator.config import PlantConfig
    from plant_emulator.node import PlantNode

    settings = BusSettings({"interface": "socketcan", "channel": vcan_channel}, "test")
    filtered = open_bus(settings, rx_ids=PlantNode(None, PlantConfig.from_preset("short-rigid")).rx_keys())
    unfiltered = open_bus(settings)
    try:
        nodes = [PlantNode(b, PlantConfig.from_preset("short-rigid")) for b in (filtered, unfiltered)]
        sender = make_bus()
        for frame_id in (0x7AB, CODEC["ECU_STATUS"].frame_id, 0x123):
            sender.send(can.Message(arbitration_id=frame_id, data=b"\x00" * 8, is_extended_id=False))
        time.sleep(0.5)
        for node in nodes:
            while (msg := node.bus.recv(0.2)) is not None:
                node.handle_frame(msg, 0, 0)
        assert sum(nodes[0].rx_stats.unknown_ids.values()) == 0  # the kernel dropped them
        assert sum(nodes[1].rx_stats.unknown_ids.values()) == 2  # 0x7AB and 0x123 reached it
    finally:
        filtered.shutdown()
        unfiltered.shutdown()


def test_kernel_timestamps_feed_the_cycle_time_monitors(vcan_channel, make_bus):
    from hil_common.bus import BusSettings, open_bus
    from hil_common.clock import RealtimeRunner
    from soft_ecu.design_model import DesignModel
    from soft_ecu.node import EcuNode

    settings = BusSettings({"interface": "socketcan", "channel": vcan_channel}, "test")
    bus = open_bus(settings, rx_ids=EcuNode(None, DesignModel(), 0.01).rx_keys())
    sniffer = make_bus(can_filters=[{"can_id": CODEC["SENSOR_FRAME"].frame_id, "can_mask": 0x7FF, "extended": False}])
    sender = make_bus()
    try:
        ecu = EcuNode(bus, DesignModel(), 0.01, sensor_period_s=0.02)
        stop = threading.Event()
        runner = RealtimeRunner(ecu, 0.01)
        thread = threading.Thread(target=runner.run, args=(stop, 3.0))
        thread.start()
        from hil_common.e2e import E2EConfig, E2EProtector

        protector = E2EProtector(E2EConfig.of(CODEC["SENSOR_FRAME"].message))
        for _ in range(10):
            sig = {"ClutchPosition": 0.0, "ChamberPressure": 4e5, "SupplyPressure": 5e6, "ValveCurrent": 1.0,
                   "SensorCounter": protector.next_counter(), "SensorCrc": 0}
            sender.send(can.Message(arbitration_id=CODEC["SENSOR_FRAME"].frame_id, is_extended_id=False,
                                    data=protector.protect(CODEC["SENSOR_FRAME"].encode(sig))))
            time.sleep(0.02)
        thread.join(30)
        stamps = []
        while (msg := sniffer.recv(0.2)) is not None:
            stamps.append(int(round(msg.timestamp * 1e9)))
        monitor = ecu.monitors["SENSOR_FRAME"]
        assert monitor.frames == 10 and len(stamps) == 10
        assert monitor.last_frame_ts_ns == stamps[-1]  # the kernel's timestamp of that very frame
        assert monitor.cycle.mean == pytest.approx((stamps[-1] - stamps[0]) / 9 * 1e-9, rel=1e-9)
    finally:
        bus.shutdown()


def test_bench_log_replays_through_can_player_into_a_plant(vcan_run, scenario_file, vcan_channel, make_bus):
    run_dir, _ = vcan_run
    log = run_dir / "bus.asc"
    recorded = decode_frames(read_log(log))
    command_id = CODEC["VALVE_COMMAND"].frame_id
    # Opened before the plant starts: python-can binds a socket before it sets its filters, so
    # a frame sent in between would pass unfiltered.
    listener = make_bus(can_filters=[{"can_id": command_id, "can_mask": 0x7FF, "extended": False}])
    plant = _Node("plant", scenario_file, vcan_channel)
    try:
        subprocess.run([sys.executable, "-m", "can.player", "-i", "socketcan", "-c", vcan_channel, str(log)],
                       check=True, capture_output=True, timeout=600, stdin=subprocess.DEVNULL)
        replayed = []
        while (msg := listener.recv(1.0)) is not None:
            assert msg.arbitration_id == command_id and not msg.is_extended_id
            replayed.append(CODEC["VALVE_COMMAND"].decode(bytes(msg.data)))
    finally:
        summary = plant.stop()
    expected = recorded["VALVE_COMMAND"]
    assert [r["CurrentDemand"] for r in replayed] == pytest.approx(list(expected.values["current_demand"]), abs=1e-12)
    assert [r["DriverEnable"] for r in replayed] == list(expected.values["driver_enable"])
    received = summary["messages"]["VALVE_COMMAND"]
    assert received["frames"] == expected.t.size, (summary, plant.stderr())  # every command reached the plant
    assert received["e2e"]["crc_errors"] == 0 and received["e2e"]["repeated"] == 0


def test_realtime_run_with_node_processes_on_vcan(tmp_path, vcan_channel):
    """The realtime path on a shared bus: node processes on the wall clock, judged from the bus.

    Nothing about the shift's figures is asserted: the VM runs Python ten times slower, so the
    soft ECU may well fault on a sensor timeout there. What must hold is the machinery: the
    processes start, frames flow both ways, the request reaches the ECU, the run completes and
    its exit status matches its verdict."""
    scenario = tmp_path / "rt.toml"
    scenario.write_text(SLOW_REALTIME)
    logs = tmp_path / "logs"
    # the one wall-clock bound that could decide this run is owned here, beyond any stall of the VM
    env = {**os.environ, "CLUTCH_BENCH_SILENCE_LIMIT": "60"}
    proc = subprocess.run(_cli("run", str(scenario), "--logs", str(logs), "--no-dashboard", *_bus_args(vcan_channel),
                               "--fd", "--bus-kwargs", "receive_own_messages=False"),
                          capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=900, env=env)
    metrics_files = sorted(logs.glob("*/metrics.json"))
    assert metrics_files, proc.stderr
    metrics = json.loads(metrics_files[0].read_text())
    run_dir = metrics_files[0].parent
    why = (f"{metrics['run']}\n" + "".join(f"{name}: {(run_dir / name).read_text()[-3000:]}\n"
                                            for name in ("plant.log", "ecu.log") if (run_dir / name).is_file()))
    assert metrics["run"]["status"] == "completed", why
    assert metrics["run"]["clock"] == "realtime" and metrics["run"]["processes"] is True
    counts = {name: metrics["messages"][name]["frames"] for name in ("SENSOR_FRAME", "ECU_STATUS", "VALVE_COMMAND")}
    # frames flowed both ways (how many, the VM's speed decides: a starved plant sent 37 sensor frames)
    assert counts["SENSOR_FRAME"] >= 10 and counts["ECU_STATUS"] >= 5 and counts["VALVE_COMMAND"] >= 5, (counts, why)
    assert len(metrics["shifts"]) == 1 and metrics["ecu_events"]  # the request went out; the ECU reported
    assert proc.returncode == (0 if metrics["passed"] else 1), proc.stderr
    for node in ("PLANT", "ECU"):  # the node processes opened the bus the bench resolved, whole
        bus = metrics["run"]["nodes"][node]["bus"]
        assert bus["fd"] is True and bus["receive_own_messages"] is False and bus["channel"] == vcan_channel, bus
