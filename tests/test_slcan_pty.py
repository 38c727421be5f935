"""A plant emulator process on an SLCAN adapter's serial device, on any machine (no kernel CAN).

The adapter's other end is python-can's own ``slcan`` interface on the far side of a null-modem
pair of pseudo-terminals (``tests/vcan/pty_bridge.py``), forwarding to the embedded bus of an
in-process bench and soft ECU. The plant is started as a user starts it on a CANable
(``--interface slcan --channel DEVICE --serial-baudrate BAUD``); a lockstep gear shift must pass.
The vcan tier runs the same against the kernel's own slcan driver (``tests/vcan/test_slcan.py``).
"""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import can

from bench.orchestrator import Orchestrator, RunOptions
from bench.scenario import load
from hil_common.bus import embedded_settings, open_bus
from hil_common.contract import PLANT, load_database, messages_received_by

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "vcan"))
from test_slcan import SCENARIO  # noqa: E402  (the same short shift as the vcan tier's)


def _forward(adapter: can.BusABC, bus: can.BusABC, plant_rx: set[int], stop: threading.Event) -> list:
    """Frames between the adapter's serial line and the embedded bus (what the plant consumes, downwards)."""
    def up():
        while not stop.is_set():
            if (msg := adapter.recv(0.01)) is not None:
                bus.send(msg)

    def down():
        while not stop.is_set():
            if (msg := bus.recv(0.01)) is not None and msg.arbitration_id in plant_rx:
                adapter.send(msg)

    threads = [threading.Thread(target=f, daemon=True) for f in (up, down)]
    for t in threads:
        t.start()
    return threads


def test_plant_process_on_an_slcan_serial_device_serves_a_lockstep_shift(tmp_path):
    scenario = tmp_path / "slcan.toml"
    scenario.write_text(SCENARIO)
    bridge = subprocess.Popen([sys.executable, str(REPO / "tests" / "vcan" / "pty_bridge.py")],
                              stdout=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    stop = threading.Event()
    settings = embedded_settings()
    adapter = bus = plant = None
    threads: list[threading.Thread] = []
    try:
        far_end, device = bridge.stdout.readline().split()
        adapter = can.Bus(interface="slcan", channel=far_end, sleep_after_open=0)
        bus = open_bus(settings)
        db = load_database()
        plant_rx = {m.frame_id for m in messages_received_by(PLANT, db)} | {db.get_message_by_name(
            "LOCKSTEP_SYNC").frame_id}
        threads = _forward(adapter, bus, plant_rx, stop)
        plant = subprocess.Popen([sys.executable, "-m", "bench.cli", "plant", "--scenario", str(scenario), "--clock",
                                  "lockstep", "--quiet", "--interface", "slcan", "--channel", device,
                                  "--serial-baudrate", "115200", "--bitrate", "500000"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
        assert plant.stdout.readline().strip() == "READY", plant.stderr.read()
        result = Orchestrator(load(str(scenario)), settings,
                              RunOptions(logs_dir=tmp_path / "logs", attach=("plant",), ack_timeout_s=120)).run()
        out, err = plant.communicate(timeout=120)  # the bench's STOP ends it
        assert result.status == "completed" and result.passed, result.error
        assert plant.returncode == 0, err
        assert '"interface": "slcan"' in out and '"tty_baudrate": 115200' in out
        local = Orchestrator(load(str(scenario)), embedded_settings(), RunOptions(logs_dir=tmp_path / "local")).run()
        assert result.metrics["shifts"] == local.metrics["shifts"]  # nothing lost or changed on the serial line
    finally:
        stop.set()
        for t in threads:  # the forwarders end before the handles they read close under them
            t.join(5)
        if plant is not None and plant.poll() is None:
            plant.kill()
        if adapter is not None:
            adapter.shutdown()
        if bus is not None:
            bus.shutdown()
        _end(bridge)


def _end(proc: subprocess.Popen) -> None:
    """Terminate a helper; one that outlives SIGTERM by 30 s is killed (then only a hung kernel fails it)."""
    proc.terminate()
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(30)
