"""The DBC's attributes say what the nodes really do: start values, cycle times, E2E parameters."""

import can
import cantools
import pytest

from bench.orchestrator import build_ecu_node, build_plant_node, lockstep_tick_s
from bench.scenario import DEFAULTS, from_dict
from hil_common import contract
from hil_common.codec import Codec
from hil_common.e2e import E2EConfig, E2EProtector
from hil_common.errors import E2EError

DB = contract.load_database()
CODEC = Codec()
SCENARIO = from_dict({"name": "defaults", "shift": [{"command": "full", "T": 0.7}]})


def _raw(message: str, values: dict) -> dict:
    """The raw (unscaled) values the DBC encodes ``values`` to."""
    m = DB.get_message_by_name(message)
    return m.decode(m.encode(values, strict=True), decode_choices=False, scaling=False)


def _start(message: str) -> dict:
    return {s.name: s.raw_initial for s in DB.get_message_by_name(message).signals}


def _first(node, message: str) -> dict:
    """The raw values of the first frame ``node`` would send of ``message`` (through its encoder or codec)."""
    entry, values = node.tx[message], node._compose(message, 0)
    data = entry.encoder.encode(values, None, node._own_signals(message)) if entry.mapped else entry.codec.encode(values)
    return DB.get_message_by_name(message).decode(data, decode_choices=False, scaling=False)


@pytest.fixture(scope="module")
def nodes():
    channel = "dbc-attributes"
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(2)]
    plant = build_plant_node(buses[0], SCENARIO, lockstep_tick_s(SCENARIO))
    ecu = build_ecu_node(buses[1], SCENARIO)
    yield plant, ecu
    for bus in buses:
        bus.shutdown()


def test_every_signal_has_a_start_value_and_the_catalogue_a_name():
    assert DB.dbc.attributes["DBName"].value == "clutch_hil"
    for m in DB.messages:
        for s in m.signals:
            assert "GenSigStartValue" in s.dbc.attributes, f"{m.name}.{s.name}"
            physical = s.raw_initial * s.scale + s.offset
            assert s.minimum - 1e-12 <= physical <= s.maximum + 1e-12, f"{m.name}.{s.name}: start value out of range"


@pytest.mark.parametrize("message", ["SENSOR_FRAME", "PLANT_TRUTH_1", "PLANT_TRUTH_2", "PLANT_STATUS"])
def test_plant_start_values_are_its_rest_state(nodes, message):
    plant, _ = nodes
    sent = _first(plant, message)
    start = _start(message)
    if message == "SENSOR_FRAME":
        del sent["SensorCrc"], start["SensorCrc"]  # a CRC has no meaningful start value
    assert sent == start


def test_ecu_start_values_are_its_initial_state(nodes):
    _, ecu = nodes
    command, start = _first(ecu, "VALVE_COMMAND"), _start("VALVE_COMMAND")
    del command["CommandCrc"], start["CommandCrc"]  # a CRC has no meaningful start value
    assert command == start  # the first counter is 0
    assert _first(ecu, "ECU_STATUS") == _start("ECU_STATUS")  # so is the alive counter


def test_bench_start_values_are_the_scenario_defaults():
    config = SCENARIO.plant_config()
    periods = SCENARIO.periods
    assert _raw("PLANT_CONFIG", {"Pipeline": 0, "ResetToRest": 0, "SupplyPressureSetting": config.ps,
                                 "SensorPeriod": periods["SENSOR_FRAME"],
                                 "TruthPeriod": periods["PLANT_TRUTH_1"]}) == _start("PLANT_CONFIG")
    pipeline = DB.get_message_by_name("PLANT_CONFIG").get_signal_by_name("Pipeline")
    assert str(pipeline.choices[0]) == DEFAULTS["plant"]["pipeline"].upper().replace("-", "_")
    tick_us = round(lockstep_tick_s(SCENARIO) * 1e6)
    assert _start("LOCKSTEP_SYNC") == {"SyncTick": 0, "SyncPhase": 0, "TickPeriod": tick_us}
    assert set(_start("SHIFT_REQUEST").values()) == {0} and set(_start("PLANT_FAULT").values()) == {0}


def test_cycle_times_are_what_the_nodes_send_by_default():
    ms = {m.name: m.cycle_time for m in DB.messages if m.cycle_time}
    assert ms == {name: round(period * 1e3) for name, period in SCENARIO.periods.items()}
    assert ms["VALVE_COMMAND"] == round(DEFAULTS["ecu"]["Ts"] * 1e3)  # the command goes out every Ts


def _crc8(data: bytes, poly: int, init: int, final_xor: int) -> int:
    """Plain bitwise CRC-8 (MSB first), parameterised as the DBC states it."""
    register = init
    for byte in data:
        register ^= byte
        for _ in range(8):
            register = ((register << 1) ^ poly) & 0xFF if register & 0x80 else (register << 1) & 0xFF
    return register ^ final_xor


@pytest.mark.parametrize("message", ["SENSOR_FRAME", "VALVE_COMMAND"])
def test_e2e_attributes_state_the_crc_the_nodes_compute(message):
    m = DB.get_message_by_name(message)
    attr = {name: contract.attribute(m, name) for name in (
        "E2EProfile", "E2EDataID", "E2EDataIDMode", "E2ECRCOffset", "E2ECounterOffset", "E2EDataLength",
        "E2ECRCPolynomial", "E2ECRCInitValue", "E2ECRCFinalXor")}
    assert attr["E2EProfile"] == "P01" and attr["E2EDataIDMode"] == "BOTH"
    assert attr["E2EDataLength"] == 8 * m.length
    config = E2EConfig.of(CODEC[message].message)
    crc = next(s for s in m.signals if s.name == config.crc_signal)
    counter = next(s for s in m.signals if s.name == config.counter_signal)
    assert (crc.start, counter.start) == (attr["E2ECRCOffset"], attr["E2ECounterOffset"])
    protector = E2EProtector(config)
    data_id = attr["E2EDataID"].to_bytes(2, "little")  # mode BOTH: low byte, then high byte
    stated = (attr["E2ECRCPolynomial"], attr["E2ECRCInitValue"], attr["E2ECRCFinalXor"])
    assert stated == (0x1D, 0x00, 0x00)
    for k in range(20):
        payload = bytearray(m.length)
        payload[1] = protector.next_counter()
        payload[2:] = bytes((k * 37 + j * 11) & 0xFF for j in range(2, m.length))
        frame = protector.protect(payload)
        assert frame[0] == _crc8(data_id + bytes(frame[1:]), *stated)
        # a tool set to the SAE J1850 preset (init 0xFF, final XOR 0xFF) disagrees on every frame
        assert frame[0] != _crc8(data_id + bytes(frame[1:]), 0x1D, 0xFF, 0xFF)
    for name in ("SensorCrc", "CommandCrc"):
        if name in {s.name for s in m.signals}:
            comment = m.get_signal_by_name(name).comment
            assert "0x1D" in comment and "initial value 0x00" in comment and "no final XOR" in comment
    assert "polynomial 0x1D, initial value 0x00 and no final XOR" in m.comment


def test_e2e_config_refuses_attributes_it_does_not_implement():
    text = contract.dbc_path().read_text()
    text = text.replace('BA_ "E2ECRCInitValue" BO_ 256 0;', 'BA_ "E2ECRCInitValue" BO_ 256 255;')
    db = cantools.database.load_string(text, database_format="dbc")
    with pytest.raises(E2EError, match="E2ECRCInitValue is 255"):
        E2EConfig.of(db.get_message_by_name("SENSOR_FRAME"))
