"""PLANT_FAULT commands every plant fault kind; the plant node applies it through Plant.inject/clear."""

from __future__ import annotations

import uuid

import can
import pytest

from bench.node_host import build_plant_node
from bench.scenario import from_dict
from hil_common.bus import embedded_settings, open_bus
from hil_common.codec import Codec
from hil_common.enums import PLANT_KIND_BASE, HysteresisMode, PlantFault
from hil_common.errors import ConfigError
from plant_emulator.fault_frames import fault_request, fault_signals
from plant_emulator.faults import Channel, FaultKind, FaultSpec

CODEC = Codec()
MS = 1_000_000


def test_every_plant_kind_has_its_fault_type_of_the_same_name():
    for kind in FaultKind:
        assert PlantFault(PLANT_KIND_BASE + kind).name == kind.name
    assert {f.name for f in PlantFault} >= {"SENSOR_SILENCE", "SENSOR_CRC_CORRUPT", "SENSOR_COUNTER_FREEZE",
                                            "POSITION_OFFSET", "SUPPLY_PRESSURE", "COMMAND_IGNORED"}


@pytest.mark.parametrize("spec", [
    FaultSpec(FaultKind.SENSOR_STUCK, Channel.CHAMBER_PRESSURE, magnitude=2.5e6),
    FaultSpec(FaultKind.SENSOR_NOISE, Channel.VALVE_CURRENT, magnitude=0.05, seed=42),
    FaultSpec(FaultKind.SENSOR_DRIFT, Channel.POSITION, rate=-1e-3),
    FaultSpec(FaultKind.SENSOR_INVALID, Channel.SUPPLY_PRESSURE),
    FaultSpec(FaultKind.SUPPLY_RAMP, magnitude=3e6, rate=2e7),
    FaultSpec(FaultKind.CHAMBER_LEAK, magnitude=0.05e-6),
    FaultSpec(FaultKind.COIL_SHORT, magnitude=0.8),
    FaultSpec(FaultKind.LINE_BLOCKED, magnitude=1e-6),
])
def test_a_fault_survives_the_wire(spec):
    """FaultSpec -> signals -> frame -> decoded -> the same FaultSpec (within float32)."""
    mc = CODEC["PLANT_FAULT"]
    signals = fault_signals(PlantFault[spec.kind.name], channel=spec.channel or 0, value=spec.magnitude,
                            rate=spec.rate, seed=spec.seed)
    request = fault_request(mc.decode(mc.encode(signals)))
    back = request.spec
    assert (back.kind, back.channel, back.seed) == (spec.kind, spec.channel, spec.seed) and not request.clear
    assert back.magnitude == pytest.approx(spec.magnitude, rel=1e-6) and back.rate == pytest.approx(spec.rate, rel=1e-6)


@pytest.mark.parametrize("signals, words", [
    ({**fault_signals("COIL_OPEN"), "FaultValue": 1.0}, "FaultValue"),
    ({**fault_signals("COIL_OPEN"), "FaultChannel": 2}, "FaultChannel"),
    ({**fault_signals("CHAMBER_LEAK"), "FaultRampRate": 1000.0}, "FaultRampRate"),
    (fault_signals("CHAMBER_LEAK", value=-1e-6), "CHAMBER_LEAK"),
    ({**fault_signals("SENSOR_STUCK"), "FaultSeed": 3}, "seed"),
    ({**fault_signals("SENSOR_SILENCE"), "FaultChannel": 1}, "FaultChannel"),
    ({**fault_signals(0), "FaultType": 20}, "FaultType"),
])
def test_a_fault_frame_the_plant_cannot_follow_is_refused_naming_the_signal(signals, words):
    assert words in fault_request(signals)


@pytest.fixture
def plant_and_peer():
    scenario = from_dict({"name": "faults", "shift": [{"command": "open", "T": 0.5}]})
    settings = embedded_settings(f"faults-{uuid.uuid4().hex}")
    bus, peer = open_bus(settings), open_bus(settings)
    node = build_plant_node(bus, scenario, scenario.lockstep_tick_s)
    node.start(0)
    yield node, peer
    bus.shutdown()
    peer.shutdown()


def _send(node, **kw):
    mc = CODEC["PLANT_FAULT"]
    node.handle_frame(can.Message(arbitration_id=mc.frame_id, is_extended_id=False,
                                  data=mc.encode(fault_signals(**kw))), 0, 0)


def _sensor_frames(peer):
    out = []
    while (m := peer.recv(0)) is not None:
        if m.arbitration_id == CODEC["SENSOR_FRAME"].frame_id:
            out.append(bytes(m.data))
    return out


def test_faults_combine_clear_one_by_one_and_show_in_the_status(plant_and_peer):
    node, _ = plant_and_peer
    _send(node, fault="CHAMBER_LEAK", value=0.05e-6)
    _send(node, fault="SENSOR_OFFSET", channel="POSITION", value=1e-3)
    assert [f.spec.kind for f in node.plant.active_faults] == [FaultKind.CHAMBER_LEAK, FaultKind.SENSOR_OFFSET]
    assert node._status()["ActiveFault"] == PlantFault.SENSOR_OFFSET
    _send(node, fault="SENSOR_OFFSET", channel="POSITION", clear=True)
    assert [f.spec.kind for f in node.plant.active_faults] == [FaultKind.CHAMBER_LEAK]
    assert node._status()["ActiveFault"] == PlantFault.CHAMBER_LEAK
    _send(node, fault=0)
    assert node.plant.active_faults == () and node._status()["ActiveFault"] == PlantFault.NONE


def test_an_invalid_reading_travels_as_the_all_ones_raw_with_a_valid_crc(plant_and_peer):
    from hil_common.e2e import E2EChecker, E2EConfig, E2EStatus

    node, peer = plant_and_peer
    node.step(0)
    frames = _sensor_frames(peer)
    _send(node, fault="SENSOR_INVALID", channel="CHAMBER_PRESSURE")
    node.step(MS)
    frames += _sensor_frames(peer)
    raw = CODEC["SENSOR_FRAME"].message.decode(frames[-1], decode_choices=False, scaling=False)
    assert raw["ChamberPressure"] == (1 << 13) - 1  # the invalid value, beyond the signal's range
    assert CODEC["SENSOR_FRAME"].message.get_signal_by_name("ChamberPressure").maximum < 1000 * 8191 - 500000
    assert raw["ClutchPosition"] != (1 << 14) - 1  # the other channels read as before
    # E2E-valid, in sequence: the ECU sees the invalid value, not a CRC error
    checker = E2EChecker(E2EConfig.of(CODEC["SENSOR_FRAME"].message))
    assert [checker.check(f) for f in frames] == [E2EStatus.OK, E2EStatus.OK]
    assert node.values_clipped == 0


def test_a_missing_channel_drops_its_frame_until_cleared(plant_and_peer):
    node, peer = plant_and_peer
    _send(node, fault="SENSOR_FRAME_MISSING", channel="VALVE_CURRENT")
    node.step(0)
    assert _sensor_frames(peer) == []
    _send(node, fault="SENSOR_FRAME_MISSING", channel="VALVE_CURRENT", clear=True)
    node.step(MS)
    assert len(_sensor_frames(peer)) == 1


def test_a_scenario_fault_names_its_channel_and_is_checked_before_the_run():
    base = {"name": "f", "shift": [{"command": "open", "T": 0.5}]}
    scenario = from_dict({**base, "fault": [{"at": 0.1, "type": "SENSOR_DRIFT", "channel": "POSITION",
                                             "rate": 2e-3, "duration": 0.2, "expect_fault": "POSITION_RANGE"}]})
    step = scenario.faults[0]
    assert (step.channel, step.rate, step.duration) == ("POSITION", 2e-3, 0.2)
    assert fault_request(step.signals()).spec == FaultSpec(FaultKind.SENSOR_DRIFT, Channel.POSITION, rate=2e-3)
    assert fault_request(step.signals(clear=True)).clear
    for fault, words in (({"type": "SENSOR_STUCK"}, "fault[0].channel"),
                         ({"type": "COIL_OPEN", "channel": "POSITION"}, "fault[0].channel"),
                         ({"type": "SUPPLY_RAMP", "value": 3e6, "rate": 1500.5}, "fault[0].rate"),
                         ({"type": "SUPPLY_RAMP", "value": 6e6, "rate": 1e6}, "SUPPLY_RAMP"),
                         ({"type": "AIR_IN_LINE", "value": 900e6}, "beta_e"),
                         ({"type": "CHAMBER_LEAK", "value": 1e-7, "rate": 1.0}, "fault[0].rate"),
                         ({"type": "SENSOR_NOISE", "channel": "POSITION", "value": 1e-5, "seed": 200}, "seed")):
        with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
            from_dict({**base, "fault": [{"at": 0.1, **fault}]})


def test_the_status_frame_carries_the_plants_mode_time_and_fault(plant_and_peer):
    """PLANT_STATUS as sent (its signals packed from an array in one compiled call) against the node's
    own figures, frame by frame, while the piston moves out and back and a fault is on."""
    node, peer = plant_and_peer
    mc, seen = CODEC["PLANT_STATUS"], set()
    _send(node, fault="SENSOR_OFFSET", channel="POSITION", value=1e-3)
    for ms in range(1, 601):
        node.demand = node.plant.i_rest + (0.4 if ms < 300 else -0.4)
        node.step(ms * MS)
        while (m := peer.recv(0)) is not None:
            if m.arbitration_id != mc.frame_id:
                continue
            status = mc.decode(bytes(m.data))
            mode = HysteresisMode[node.sample.truth.mode.name]
            assert status["HysteresisMode"] == mode and status["PlantTime"] == pytest.approx(ms * 1e-3)
            assert status["ActiveFault"] == PlantFault.SENSOR_OFFSET and status["DriverState"] == node.driver_state
            seen.add(mode)
    assert {HysteresisMode.SLIP_FORWARD, HysteresisMode.SLIP_BACKWARD} <= seen, seen
