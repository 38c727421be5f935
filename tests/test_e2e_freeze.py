"""The counter-freeze fault goes through the E2E sender's own API: frames stay valid, their counter repeats."""

from __future__ import annotations

import uuid

import can

from bench.node_host import build_plant_node
from bench.scenario import from_dict
from hil_common.bus import embedded_settings, open_bus
from hil_common.codec import Codec
from hil_common.e2e import E2EChecker, E2EConfig, E2EProtector, E2EStatus
from hil_common.e2e_profiles import E2ECheckStatus, E2EReceiver, E2ESender, E2ESettings
from plant_emulator.fault_frames import fault_signals

CODEC = Codec()


def test_a_frozen_protector_repeats_its_last_counter_and_resumes_from_it():
    protector = E2EProtector(E2EConfig.of(CODEC["SENSOR_FRAME"].message))
    assert [protector.next_counter() for _ in range(3)] == [0, 1, 2]
    protector.freeze()
    assert [protector.next_counter() for _ in range(3)] == [2, 2, 2]
    protector.release()
    assert [protector.next_counter() for _ in range(2)] == [3, 4]


def test_a_frozen_sender_of_any_profile_sends_valid_frames_with_a_repeated_counter():
    settings = E2ESettings(5, 0x123, 8)  # profile 5, data ID 0x123, the whole 8-byte frame
    sender, receiver = E2ESender(settings, 8), E2EReceiver(settings, 8)
    statuses = []
    for k in range(6):
        if k == 2:
            sender.freeze()
        if k == 4:
            sender.release()
        buf = bytearray(8)
        buf[4] = k  # new data in every frame
        sender.protect(buf)
        statuses.append(receiver.check(bytes(buf)))
    assert statuses == [E2ECheckStatus.OK, E2ECheckStatus.OK, E2ECheckStatus.REPEATED, E2ECheckStatus.REPEATED,
                        E2ECheckStatus.OK, E2ECheckStatus.OK]
    assert receiver.counters.crc_errors == 0


def test_the_plants_counter_freeze_fault_through_its_frames():
    scenario = from_dict({"name": "freeze", "shift": [{"command": "open", "T": 0.5}]})
    settings = embedded_settings(f"freeze-{uuid.uuid4().hex}")
    bus, peer = open_bus(settings), open_bus(settings)
    try:
        plant = build_plant_node(bus, scenario, scenario.lockstep_tick_s)
        checker = E2EChecker(E2EConfig.of(CODEC["SENSOR_FRAME"].message))
        fault = CODEC["PLANT_FAULT"]
        plant.start(0)
        statuses = []
        for k in range(8):
            if k in (3, 6):
                kind = 3 if k == 3 else 0  # SENSOR_COUNTER_FREEZE, then cleared
                plant.handle_frame(can.Message(arbitration_id=fault.frame_id, is_extended_id=False,
                                               data=fault.encode(fault_signals(kind))),
                                   k * 1_000_000, k * 1_000_000)
            plant.step(k * 1_000_000)
            while (m := peer.recv(0)) is not None:
                if m.arbitration_id == CODEC["SENSOR_FRAME"].frame_id:
                    statuses.append((m.data[1] & 0x0F, checker.check(bytes(m.data))))
        assert [c for c, _ in statuses] == [0, 1, 2, 2, 2, 2, 3, 4]
        assert [s for _, s in statuses].count(E2EStatus.REPEATED) == 3 and checker.counters.crc_errors == 0
        assert plant.tx["SENSOR_FRAME"].e2e.counter == 4  # nobody but the sender touched its counter
    finally:
        bus.shutdown()
        peer.shutdown()
