"""The PLANT node on the bus: command timeout, configuration and fault frames, E2E on commands."""

import uuid

import can
import pytest

from hil_common.bus import embedded_settings, open_bus
from hil_common.codec import Codec
from hil_common.e2e import E2EConfig, E2EProtector
from plant_emulator.config import PlantConfig
from plant_emulator.node import DRIVER_OFF_TIMEOUT, DRIVER_ON, PlantNode
from plant_emulator.fault_frames import fault_signals

MS = 1_000_000
CODEC = Codec()


@pytest.fixture
def node_and_peer():
    settings = embedded_settings(f"plant-{uuid.uuid4().hex}")
    bus, peer = open_bus(settings), open_bus(settings)
    node = PlantNode(bus, PlantConfig.from_preset("short-rigid"), command_period_s=1e-3)
    node.start(0)
    yield node, peer
    bus.shutdown()
    peer.shutdown()


def _command(protector, demand, enable=1):
    mc = CODEC["VALVE_COMMAND"]
    cfg = protector.config
    sig = {"CurrentDemand": demand, "DriverEnable": enable, cfg.counter_signal: protector.next_counter(),
           cfg.crc_signal: 0}
    return can.Message(arbitration_id=mc.frame_id, data=protector.protect(mc.encode(sig)), is_extended_id=False)


def _received(peer):
    out = []
    while (msg := peer.recv(0)) is not None:
        out.append((CODEC.by_id[msg.arbitration_id].name, CODEC.by_id[msg.arbitration_id].decode(bytes(msg.data))))
    return out


def test_sends_sensor_truth_and_status_at_their_periods(node_and_peer):
    node, peer = node_and_peer
    for k in range(20):
        node.step(k * MS)
    names = [n for n, _ in _received(peer)]
    assert names.count("SENSOR_FRAME") == 20 and names.count("PLANT_TRUTH_1") == 20
    assert names.count("PLANT_STATUS") == 2


def test_command_timeout_turns_the_driver_off_and_is_reported(node_and_peer, caplog):
    node, peer = node_and_peer
    protector = E2EProtector(E2EConfig.of(CODEC["VALVE_COMMAND"].message))
    for k in range(5):
        node.handle_frame(_command(protector, 1.5), k * MS, k * MS)
        node.step(k * MS)
    assert node.driver_state == DRIVER_ON and node.demand == pytest.approx(1.5)
    for k in range(5, 30):  # silence: timeout after 10 periods
        node.step(k * MS)
    assert node.driver_state == DRIVER_OFF_TIMEOUT and node.command_timeouts == 1
    assert "timed out" in caplog.text
    status = [s for n, s in _received(peer) if n == "PLANT_STATUS"][-1]
    assert status["DriverState"] == DRIVER_OFF_TIMEOUT and status["CommandTimeouts"] == 1
    i_before = node.sample.truth.i
    for k in range(30, 80):
        node.step(k * MS)
    assert node.sample.truth.i < i_before  # driver off: the coil current decays
    node.handle_frame(_command(protector, 1.0), 80 * MS, 80 * MS)
    assert node.driver_state == DRIVER_ON


def test_corrupted_command_is_rejected_and_counted(node_and_peer):
    node, _ = node_and_peer
    protector = E2EProtector(E2EConfig.of(CODEC["VALVE_COMMAND"].message))
    node.handle_frame(_command(protector, 1.2), 0, 0)
    bad = _command(protector, 1.9)
    bad.data[2] ^= 0x01
    node.handle_frame(bad, MS, MS)
    assert node.demand == pytest.approx(1.2)
    assert node.monitors["VALVE_COMMAND"].e2e.counters.crc_errors == 1


def test_configuration_frame_changes_pipeline_supply_and_periods(node_and_peer):
    node, peer = node_and_peer
    mc = CODEC["PLANT_CONFIG"]
    msg = can.Message(arbitration_id=mc.frame_id, is_extended_id=False, data=mc.encode(
        {"Pipeline": 3, "ResetToRest": 1, "SupplyPressureSetting": 4.5e6, "SensorPeriod": 0.002,
         "TruthPeriod": 0.002}))
    node.handle_frame(msg, 0, 0)
    assert node.config.l == 1.3 and node.config.beta_e == 75e6 and node.config.ps == 4.5e6
    for k in range(10):
        node.step(k * MS)
    frames = _received(peer)
    assert [n for n, _ in frames].count("SENSOR_FRAME") == 5
    assert frames[0][1]["SupplyPressure"] == pytest.approx(4.5e6)


def test_fault_frames_offset_the_position_and_silence_the_sensor(node_and_peer):
    node, peer = node_and_peer
    mc = CODEC["PLANT_FAULT"]

    def fault(kind, value):
        node.handle_frame(can.Message(arbitration_id=mc.frame_id, is_extended_id=False,
                                      data=mc.encode(fault_signals(kind, value=value))), 0, 0)

    node.step(0)
    _received(peer)
    fault(4, 1e-3)  # POSITION_OFFSET 1 mm: the sensor reads it from the plant's next sample on
    node.step(MS)
    sensor = [s for n, s in _received(peer) if n == "SENSOR_FRAME"][0]
    assert sensor["ClutchPosition"] == pytest.approx(1e-3, abs=1e-6)
    fault(1, 0.0)  # SENSOR_SILENCE: it replaces the offset
    node.step(2 * MS)
    assert "SENSOR_FRAME" not in [n for n, _ in _received(peer)]
    assert [f.spec.kind.name for f in node.plant.active_faults] == ["SENSOR_FRAME_MISSING"]
    fault(0, 0.0)
    node.step(3 * MS)
    assert "SENSOR_FRAME" in [n for n, _ in _received(peer)] and node.plant.active_faults == ()
