"""E2E profile 1: a flipped bit, a repeated and a skipped counter are each detected and counted."""

import pytest
from e2e.crc import calculate_crc8

from hil_common.codec import Codec
from hil_common.e2e import E2EChecker, E2EConfig, E2EProtector, E2EStatus
from hil_common.errors import E2EError

CODEC = Codec()
SENSOR = CODEC["SENSOR_FRAME"]
CONFIG = E2EConfig.of(SENSOR.message)


def _frame(protector, position=3e-3):
    values = {"ClutchPosition": position, "ChamberPressure": 1e6, "SupplyPressure": 5e6, "ValveCurrent": 1.0,
              CONFIG.counter_signal: protector.next_counter(), CONFIG.crc_signal: 0}
    return bytes(protector.protect(SENSOR.encode(values)))


def test_config_comes_from_the_dbc():
    assert CONFIG.profile == "P01" and CONFIG.data_id == 0x1100
    assert (CONFIG.crc_signal, CONFIG.counter_signal) == ("SensorCrc", "SensorCounter")
    assert E2EConfig.of(CODEC["ECU_STATUS"].message) is None


def _j1850_register(data, register):
    """Bitwise CRC-8 SAE J1850 (polynomial 0x1D), written independently of the library."""
    for byte in data:
        register ^= byte
        for _ in range(8):
            register = ((register << 1) ^ 0x1D) & 0xFF if register & 0x80 else (register << 1) & 0xFF
    return register


def test_crc_is_sae_j1850_over_data_id_and_payload():
    frame = _frame(E2EProtector(CONFIG))
    # Profile 1, data ID mode BOTH: Crc_CalculateCRC8 chained over the data ID's low byte, its
    # high byte, then bytes 1..7, start value 0xFF, and the profile's final XOR 0xFF. With the
    # library's own XOR-in/XOR-out this is a register starting at 0x00 and no net final XOR.
    assert frame[0] == _j1850_register(bytes([0x00, 0x11]) + frame[1:], 0x00)
    assert calculate_crc8(b"123456789") == 0x4B  # the SAE J1850 check value


def test_good_sequence_passes_and_wraps_at_15():
    protector, checker = E2EProtector(CONFIG), E2EChecker(CONFIG)
    counters = []
    for _ in range(40):
        frame = _frame(protector)
        counters.append(frame[1] & 0x0F)
        assert checker.check(frame) is E2EStatus.OK
    assert counters[:16] == list(range(15)) + [0]
    assert checker.counters.ok == 40 and checker.counters.errors == 0


@pytest.mark.parametrize("bit", [9, 20, 37, 63])
def test_flipped_bit_is_a_crc_error(bit):
    protector, checker = E2EProtector(CONFIG), E2EChecker(CONFIG)
    checker.check(_frame(protector))
    frame = bytearray(_frame(protector))
    frame[bit // 8] ^= 1 << (bit % 8)
    assert checker.check(bytes(frame)) is E2EStatus.CRC_ERROR
    assert (checker.counters.crc_errors, checker.counters.repeated, checker.counters.jumps) == (1, 0, 0)


def test_repeated_counter_is_counted_separately():
    protector, checker = E2EProtector(CONFIG), E2EChecker(CONFIG)
    frame = _frame(protector)
    assert checker.check(frame) is E2EStatus.OK
    assert checker.check(frame) is E2EStatus.REPEATED
    assert (checker.counters.crc_errors, checker.counters.repeated, checker.counters.jumps) == (0, 1, 0)


def test_skipped_counter_is_a_jump_with_the_lost_frames_counted():
    protector, checker = E2EProtector(CONFIG), E2EChecker(CONFIG)
    checker.check(_frame(protector))
    _frame(protector), _frame(protector)  # two frames lost
    assert checker.check(_frame(protector)) is E2EStatus.JUMP
    assert (checker.counters.crc_errors, checker.counters.repeated, checker.counters.jumps) == (0, 0, 1)
    assert checker.counters.lost_frames == 2


def test_masquerade_with_another_data_id_is_a_crc_error():
    other = E2EConfig.of(CODEC["VALVE_COMMAND"].message)
    frame = _frame(E2EProtector(CONFIG))
    assert E2EChecker(E2EConfig(other.profile, other.data_id, CONFIG.crc_signal, CONFIG.counter_signal)).check(
        frame) is E2EStatus.CRC_ERROR


def test_unsupported_profile_is_rejected():
    import copy

    message = copy.deepcopy(SENSOR.message)
    message.dbc.attributes["E2EProfile"].value = "P05"
    with pytest.raises(E2EError, match="P05"):
        E2EConfig.of(message)


def test_frame_after_a_crc_error_is_not_also_a_jump():
    protector, checker = E2EProtector(CONFIG), E2EChecker(CONFIG)
    checker.check(_frame(protector))
    bad = bytearray(_frame(protector))
    bad[5] ^= 0x40
    assert checker.check(bytes(bad)) is E2EStatus.CRC_ERROR
    assert checker.check(_frame(protector)) is E2EStatus.OK
    _frame(protector)  # now one frame really lost
    assert checker.check(_frame(protector)) is E2EStatus.JUMP
    assert (checker.counters.crc_errors, checker.counters.jumps, checker.counters.lost_frames) == (1, 1, 1)
