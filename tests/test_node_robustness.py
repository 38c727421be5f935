"""No frame can crash a node: fuzzed receive paths, refused configurations, clipped values, bad syncs.

The rule (hil_common.node, hil_common.errors): a received frame is checked whole before any of it
is applied; a frame that fails is counted and logged at most once per second per message; a
value a node's physics or control law produces that its signal cannot carry is clipped, counted
and reported in the node's status frame; a refused PLANT_CONFIG is answered in PLANT_STATUS.
"""

from __future__ import annotations

import logging
import uuid

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bench.orchestrator import build_ecu_node, build_plant_node
from bench.scenario import load
from hil_common.bus import embedded_settings, open_bus
from hil_common.clock import SYNC_MESSAGE, LockstepRunner
from hil_common.codec import Codec
from hil_common.e2e import E2EChecker, E2EConfig, E2EProtector, E2EStatus
from hil_common.node import Phase
from plant_emulator.config import PlantConfig
from plant_emulator.node import CONFIG_APPLIED, CONFIG_REFUSED, PlantNode
from plant_emulator.fault_frames import fault_signals

CODEC = Codec()
SCENARIO = load("demo")
MS = 1_000_000
SYNC = CODEC[SYNC_MESSAGE]


def _sync(tick: int, phase: int, period_us: int = 1000) -> can.Message:
    return can.Message(arbitration_id=SYNC.frame_id, is_extended_id=False,
                       data=SYNC.encode({"SyncTick": tick, "SyncPhase": phase, "TickPeriod": period_us}))


def _protected(name: str, protector: E2EProtector, **signals) -> can.Message:
    mc = CODEC[name]
    cfg = protector.config
    data = protector.protect(mc.encode({**signals, cfg.counter_signal: protector.next_counter(), cfg.crc_signal: 0}))
    return can.Message(arbitration_id=mc.frame_id, data=data, is_extended_id=False)


def _fault(kind: int, value: float) -> can.Message:
    mc = CODEC["PLANT_FAULT"]
    return can.Message(arbitration_id=mc.frame_id, is_extended_id=False,
                       data=mc.encode(fault_signals(kind, value=value)))


def _drain(bus) -> list[tuple[str, bytes]]:
    out = []
    while (msg := bus.recv(0)) is not None:
        mc = CODEC.by_id.get(msg.arbitration_id)
        if mc is not None:
            out.append((mc.name, bytes(msg.data)))
    return out


class _Harness:
    """A node on the virtual bus under a LockstepRunner, with a peer that hears what it sends."""

    def __init__(self, node):
        settings_ = embedded_settings(f"fuzz-{uuid.uuid4().hex}")
        self.node = node
        node.bus, self.peer = open_bus(settings_), open_bus(settings_)
        self.runner = LockstepRunner(node)
        self.tick = 0

    def advance(self, ticks: int = 1) -> None:
        for _ in range(ticks):
            for phase in (Phase.SENSE, Phase.ACT):
                self.runner.handle(_sync(self.tick, phase))
            self.tick += 1

    def close(self) -> None:
        self.node.bus.shutdown()
        self.peer.shutdown()


# -- fuzz -------------------------------------------------------------------------------
def _frames_for(node_ids: list[int]):
    """Frames at the ids a node consumes: any length and payload, or a valid E2E envelope round it."""
    def build(args):
        frame_id, payload, protect, exact = args
        mc = CODEC.by_id[frame_id]
        data = bytes(payload[:mc.length]).ljust(mc.length, b"\0") if exact or protect else bytes(payload)
        return frame_id, data, protect and E2EConfig.of(mc.message) is not None
    return st.lists(st.tuples(st.sampled_from(node_ids), st.binary(max_size=8), st.booleans(), st.booleans())
                    .map(build), min_size=1, max_size=120)


def _make(role: str):
    return build_plant_node(None, SCENARIO, SCENARIO.lockstep_tick_s) if role == "plant" \
        else build_ecu_node(None, SCENARIO)


@pytest.mark.parametrize("role", ["plant", "ecu"])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_receive_path_never_raises_and_the_node_keeps_sending_valid_frames(role, data, caplog):
    caplog.set_level(logging.ERROR)
    node = _make(role)
    frames = data.draw(_frames_for([i for i, _ in node.rx_keys()]))
    h = _Harness(node)
    protectors = {}
    try:
        h.advance()
        for k, (frame_id, payload, protect) in enumerate(frames):
            if protect:  # valid CRC and counter: the random content reaches the node's own checks
                p = protectors.setdefault(frame_id, E2EProtector(E2EConfig.of(CODEC.by_id[frame_id].message)))
                payload = bytearray(payload)
                payload[1] = (payload[1] & 0xF0) | p.next_counter()
                payload = p.protect(payload)
            h.runner.handle(can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False))
            if k % 7 == 0:
                h.advance()
        if role == "plant":  # an injected fault frame is obeyed (silence, CRC corruption...): clear it, as the bench does
            h.runner.handle(_fault(0, 0.0))
        _drain(h.peer)
        h.advance(100)  # longer than the longest period a PLANT_CONFIG can set (65.535 ms)
        sent = _drain(h.peer)
    finally:
        h.close()
    periodic = {name for name, entry in node.tx.items() if entry.period_ns is not None}
    assert periodic <= {name for name, _ in sent}  # every periodic frame still goes out
    for name in periodic:
        config = E2EConfig.of(CODEC[name].message)
        if config is not None:
            checker = E2EChecker(config)
            assert all(checker.check(d) is E2EStatus.OK for n, d in sent if n == name), name


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_bench_receive_path_never_raises_and_records_every_frame(tmp_path_factory, data, caplog):
    from bench.bench_node import BenchNode
    from bench.drivers import bench_taker
    from bench.metrics import expected_periods
    from bench.recorder import Recorder, read_bus_log

    caplog.set_level(logging.ERROR)
    folder = tmp_path_factory.mktemp("bench")
    recorder = Recorder(folder, lockstep=True)
    bus = open_bus(embedded_settings(f"fuzz-{uuid.uuid4().hex}"))
    try:
        node = BenchNode(bus, SCENARIO, periods=expected_periods(SCENARIO, CODEC))
        take = bench_taker(node, recorder)  # what the drivers hand every frame of the bench's handle
        node.start(0)
        frames = data.draw(_frames_for([i for i, _ in node.rx_keys()]))
        for k, (frame_id, payload, _) in enumerate(frames):
            take(can.Message(timestamp=k * MS * 1e-9, arbitration_id=frame_id, data=payload, is_extended_id=False),
                 k * MS)
            node.step(k * MS)
    finally:
        recorder.close()
        bus.shutdown()
    assert read_bus_log(folder / "bus.asc").complete
    assert sum(f.is_rx for f in recorder.frames) == len(frames)  # the bench logs every frame it hears, good or bad


# -- the probes of issue 9 ----------------------------------------------------------------
@pytest.fixture
def plant():
    h = _Harness(PlantNode(None, PlantConfig.from_preset("short-rigid"), command_period_s=1e-3, grid_s=1e-3))
    h.advance()
    yield h
    h.close()


def _status(sent) -> dict:
    return CODEC["PLANT_STATUS"].decode([d for n, d in sent if n == "PLANT_STATUS"][-1])


def _config(**over) -> can.Message:
    mc = CODEC["PLANT_CONFIG"]
    signals = {"Pipeline": 0, "ResetToRest": 1, "SupplyPressureSetting": 5e6, "SensorPeriod": 0.001,
               "TruthPeriod": 0.001, **over}
    return can.Message(arbitration_id=mc.frame_id, is_extended_id=False, data=mc.encode(signals))


def test_a_plant_config_it_cannot_follow_is_refused_whole_answered_and_logged_once(plant, caplog):
    node = plant.node
    before = (node.config, node.tx["SENSOR_FRAME"].period_ns, node.sensor_period_s)
    caplog.set_level(logging.WARNING)
    plant.runner.handle(_config(SupplyPressureSetting=40e6, SensorPeriod=0.027182))
    assert (node.config, node.tx["SENSOR_FRAME"].period_ns, node.sensor_period_s) == before  # nothing applied
    assert node.rx_stats.refused["PLANT_CONFIG"] == 1
    assert sum("PLANT_CONFIG refused" in r.getMessage() for r in caplog.records) == 1
    assert "SupplyPressureSetting" in caplog.text
    _drain(plant.peer)
    plant.advance(20)  # the sensor frames go on (they raised EncodeError before)
    sent = _drain(plant.peer)
    assert [n for n, _ in sent].count("SENSOR_FRAME") == 20
    assert _status(sent)["PlantConfigState"] == CONFIG_REFUSED and _status(sent)["PlantFramesRejected"] == 1
    plant.runner.handle(_config(Pipeline=3, SupplyPressureSetting=4.5e6, SensorPeriod=0.002))  # a good one is applied
    plant.advance(10)
    sent = _drain(plant.peer)
    assert node.config.l == 1.3 and node.config.ps == 4.5e6 and _status(sent)["PlantConfigState"] == CONFIG_APPLIED
    assert [n for n, _ in sent].count("SENSOR_FRAME") == 5


def test_a_period_off_the_plant_grid_is_refused(plant):
    plant.runner.handle(_config(SensorPeriod=0.0015))  # the grid is 1 ms here
    assert plant.node.rx_stats.refused["PLANT_CONFIG"] == 1 and plant.node.tx["SENSOR_FRAME"].period_ns == MS


def test_a_6_ampere_command_stream_clips_the_sensed_current_counts_and_flags_it(plant):
    protector = E2EProtector(E2EConfig.of(CODEC["VALVE_COMMAND"].message))
    for _ in range(60):
        plant.runner.handle(_protected("VALVE_COMMAND", protector, CurrentDemand=6.0, DriverEnable=1))
        plant.advance()
    sent = _drain(plant.peer)
    node = plant.node
    assert node.tx_stats.clipped["SENSOR_FRAME.ValveCurrent"] > 0
    limit = CODEC["SENSOR_FRAME"].message.get_signal_by_name("ValveCurrent").maximum
    currents = [CODEC["SENSOR_FRAME"].decode(d)["ValveCurrent"] for n, d in sent if n == "SENSOR_FRAME"]
    assert max(currents) == pytest.approx(limit, abs=1e-9) and node.sample.truth.i > limit  # clipped, not raised
    assert _status(sent)["PlantValuesClipped"] > 0


def test_an_ecu_status_reference_out_of_range_is_clipped_and_flagged():
    h = _Harness(_make("ecu"))
    try:
        h.advance()
        protector = E2EProtector(E2EConfig.of(CODEC["SENSOR_FRAME"].message))
        for _ in range(20):  # a clutch far open with no pressure: p2* far beyond the signal's range
            h.runner.handle(_protected("SENSOR_FRAME", protector, ClutchPosition=0.0153, ChamberPressure=-0.5e6,
                                       SupplyPressure=5e6, ValveCurrent=0.0))
            h.advance()
        sent = _drain(h.peer)
    finally:
        h.close()
    assert h.node.tx_stats.clipped["ECU_STATUS.PressureRef"] > 0
    status = CODEC["ECU_STATUS"].decode([d for n, d in sent if n == "ECU_STATUS"][-1])
    assert status["EcuValuesClipped"] > 0


def test_random_syncs_are_refused_and_never_run_the_plant_away(plant):
    node = plant.node
    sim = node._sim_ns
    for tick, phase, period in ((4_000_000_000, Phase.SENSE, 1000), (plant.tick + 5, Phase.SENSE, 1000),
                                (plant.tick, Phase.SENSE, 7), (plant.tick - 1, Phase.SENSE, 1000),
                                (plant.tick, 3, 1000)):
        plant.runner.handle(_sync(tick, phase, period))
    assert plant.runner.bad_syncs == 5 and node._sim_ns == sim  # none advanced the plant
    plant.advance()  # the bench's next tick is followed
    assert plant.runner.bad_syncs == 5 and node._sim_ns == sim + MS


def test_a_first_sync_must_be_tick_zero():
    h = _Harness(PlantNode(None, PlantConfig.from_preset("short-rigid"), grid_s=1e-3))
    try:
        h.runner.handle(_sync(123456, Phase.SENSE))
        assert h.runner.bad_syncs == 1 and h.runner.steps == 0
        h.advance()
        assert h.runner.steps == 1
    finally:
        h.close()


def test_rejected_frames_are_counted_and_warned_about_once_per_second(plant, caplog):
    caplog.set_level(logging.WARNING)
    bad = can.Message(arbitration_id=CODEC["VALVE_COMMAND"].frame_id, data=b"\x00" * 4, is_extended_id=False)
    for _ in range(500):  # within one tick: one line
        plant.runner.handle(bad)
    assert plant.node.rx_stats.e2e_rejected["VALVE_COMMAND"] == 500
    assert len([r for r in caplog.records if "VALVE_COMMAND" in r.getMessage()]) == 1
    plant.advance(1001)  # a second of node time later the next line says how many were held back
    plant.runner.handle(bad)
    lines = [r.getMessage() for r in caplog.records if "VALVE_COMMAND" in r.getMessage() and "rejected" in
             r.getMessage()]
    assert len(lines) == 2 and "499 more" in lines[1]


def test_decode_errors_are_counted():
    h = _Harness(PlantNode(None, PlantConfig.from_preset("short-rigid"), grid_s=1e-3))
    try:
        h.advance()
        for data in (b"", b"\x01\x02", b"\x00" * 9):
            h.runner.handle(can.Message(arbitration_id=CODEC["PLANT_FAULT"].frame_id, data=data, is_extended_id=False))
        assert h.node.rx_stats.decode_errors["PLANT_FAULT"] == 3 and h.node.frames_rejected == 3
    finally:
        h.close()


def test_a_fault_frame_with_a_value_the_plant_cannot_take_is_refused(plant):
    mc = CODEC["PLANT_FAULT"]
    for fault, value in ((5, -1.0), (5, 1e29), (9, 0.0)):  # SUPPLY_PRESSURE below p0 / absurd; no such fault
        plant.runner.handle(can.Message(arbitration_id=mc.frame_id, is_extended_id=False,
                                        data=mc.encode({**fault_signals(0), "FaultType": fault, "FaultValue": value})))
    nan = bytearray(mc.encode(fault_signals(4)))
    nan[4:8] = b"\x00\x00\xc0\x7f"  # a float32 NaN
    plant.runner.handle(can.Message(arbitration_id=mc.frame_id, is_extended_id=False, data=bytes(nan)))
    node = plant.node
    assert node.rx_stats.refused["PLANT_FAULT"] == 3 and node.rx_stats.out_of_range["PLANT_FAULT"] == 1
    assert node.fault == 0 and node.plant.supply_pressure == node.config.ps
