"""Per-message bindings: quantities to protected frames and back, on every catalogue; on the
project's own catalogue the frames are bit-identical to the ones the nodes send today."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_common.binding import UNMAPPED
from hil_common.codec import Codec
from hil_common.e2e import E2EConfig, E2EProtector
from hil_common.e2e_profiles import E2ECheckStatus
from hil_common.errors import DecodeError, EncodeError
from hil_common.fastcodec import field_layout
from hil_common.mapping import project_mapping
from hil_common.quantities import needed_range
from mapping_cases import CASES, MAPPINGS

SUPPLIER = MAPPINGS["supplier-dbc"]


def _quantity_values(mapping, spec, page):
    fields = {}
    for q in spec.quantities:
        b = mapping.bindings[q]
        if b.pages is not None and page not in b.pages:
            continue
        kind = b.quantity.kind
        if kind == "real":
            lo, hi = needed_range(b.quantity)
            fields[q] = st.floats(lo, hi)
        elif kind == "enum":
            fields[q] = st.sampled_from(sorted(b.to_ecu))
        else:
            fields[q] = st.integers(0, 1000)
    return st.fixed_dictionaries(fields)


@pytest.mark.parametrize(("mapping", "message"), CASES, ids=[f"{k}:{n}" for k, n in CASES])
def test_quantities_survive_the_round_trip_within_half_a_step(mapping, message):
    m = MAPPINGS[mapping]
    spec = m.messages[message]
    encoder, decoder = m.encoder(message), m.decoder(message)
    signals = {s.name: s for s in m.catalogue.message(message).signals}
    for page in spec.pages or (None,):
        @settings(max_examples=60, deadline=None)
        @given(_quantity_values(m, spec, page))
        def check(values):
            got = decoder.decode(encoder.encode(values, page))
            assert got.status is E2ECheckStatus.OK and set(got.values) == set(values)
            for q, value in values.items():
                b = m.bindings[q]
                if b.quantity.kind == "real":
                    step = abs(b.conversion.gain * signals[b.signal].scale)
                    assert abs(got.values[q] - value) <= step / 2 * (1 + 1e-6) + 1e-12, q
                elif b.quantity.kind == "count":
                    assert got.values[q] == value % b.modulo
                else:
                    assert got.values[q] == value

        check()


def test_project_frames_are_bit_identical_to_todays_codec_and_e2e():
    codec, m = Codec(), project_mapping()
    cases = {
        "SENSOR_FRAME": ({"clutch_position": "ClutchPosition", "chamber_pressure": "ChamberPressure",
                          "supply_pressure": "SupplyPressure", "valve_current": "ValveCurrent"},
                         [(k * 1e-4, 1e5 * k, 5e6, 0.01 * k) for k in range(40)]),
        "VALVE_COMMAND": ({"current_demand": "CurrentDemand", "driver_enable": "DriverEnable"},
                          [(0.05 * (k % 30), k % 2) for k in range(40)]),
    }
    for name, (names, rows) in cases.items():
        encoder = m.encoder(name)
        config = E2EConfig.of(codec[name].message)
        protector = E2EProtector(config)
        for row in rows:
            quantities = dict(zip(names, row))
            signals = {names[q]: v for q, v in quantities.items()}
            signals.update({config.counter_signal: protector.next_counter(), config.crc_signal: 0})
            assert encoder.encode(quantities) == bytes(protector.protect(codec[name].encode(signals))), name
    status = m.encoder("ECU_STATUS")
    for k in range(20):
        q = {"ecu_state": k % 6, "fault_code": k % 5, "position_ref": 1e-4 * k, "pressure_ref": 1e5 * k,
             "status_request_id": k, "valve_saturated": k % 2}
        signals = {"EcuState": k % 6, "FaultCode": k % 5, "PositionRef": 1e-4 * k, "PressureRef": 1e5 * k,
                   "StatusRequestId": k, "ValveSaturated": k % 2, "StatusCounter": k % 16,
                   "EcuFramesRejected": 0, "EcuValuesClipped": 0}  # not mapped: packed at their start value
        assert status.encode(q) == codec["ECU_STATUS"].encode(signals)


def test_frames_carry_identifier_and_flags_for_python_can():
    msg = SUPPLIER.encoder("CSC_ValveCmd").message({"current_demand": 1.0, "driver_enable": 1})
    assert (msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.dlc) == (0x0CFF2010, True, False, 8)
    fd = MAPPINGS["fd"].encoder("SENSOR_TRUTH")
    values = {q: 0.0 for q in MAPPINGS["fd"].messages["SENSOR_TRUTH"].quantities}
    msg = fd.message(values)
    assert (msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.bitrate_switch, msg.dlc) == (0x100, False, True,
                                                                                               True, 32)
    decoders = SUPPLIER.decoders()
    assert decoders[(0x0CFF2010, True)].name == "CSC_ValveCmd" and (0x100, False) in project_mapping().decoders()


def test_e2e_statuses_through_the_binding():
    encoder, decoder = SUPPLIER.encoder("CSC_PosPress"), SUPPLIER.decoder("CSC_PosPress")
    values = {"clutch_position": 3e-3, "chamber_pressure": 1e6}
    first = encoder.encode(values)
    assert decoder.decode(first).status is E2ECheckStatus.OK
    assert decoder.decode(first) == (None, E2ECheckStatus.REPEATED)
    encoder.encode(values)  # lost
    assert decoder.decode(encoder.encode(values)).status is E2ECheckStatus.OKSOMELOST
    bad = bytearray(encoder.encode(values))
    bad[4] ^= 0x01
    assert decoder.decode(bytes(bad)) == (None, E2ECheckStatus.ERROR)
    assert decoder.no_new_data() is E2ECheckStatus.NONEWDATA
    c = decoder.e2e.counters
    assert (c.ok, c.repeated, c.jumps, c.lost_frames, c.crc_errors, c.no_new_data) == (1, 1, 1, 1, 1, 1)
    assert decoder.values(bytes(bad))["clutch_position"] != 3e-3  # unchecked values are still readable
    plain = SUPPLIER.decoder("TCU_ClutchReq")
    assert plain.check(b"\x00" * 8) is E2ECheckStatus.OK and plain.no_new_data() is E2ECheckStatus.NONEWDATA


def test_the_multiplexed_status_frame_carries_one_page_at_a_time():
    encoder, decoder = SUPPLIER.encoder("CSC_Status"), SUPPLIER.decoder("CSC_Status")
    values = {"ecu_state": 5, "fault_code": 3, "position_ref": 4.5e-3, "status_request_id": 21, "valve_saturated": 1}
    page0, page1 = encoder.encode(values, 0), encoder.encode(values, 1)
    assert page0[0] >> 4 == 0 and page1[0] >> 4 == 1
    assert decoder.values(page0) == {"ecu_state": 5, "position_ref": pytest.approx(4.5e-3), "status_request_id": 5}
    assert decoder.values(page1) == {"fault_code": 3, "valve_saturated": 1}
    assert page0[0] & 0x0F == 6  # FAULT is the ECU's DEGRADED (6), the first value the map gives it
    assert page1[3] == 65  # CoilTemp: its start value, 25 degC
    with pytest.raises(EncodeError, match="multiplexed: give page, one of \\[0, 1\\]"):
        encoder.encode(values)


def test_ecu_values_without_a_bench_name_decode_as_unmapped_and_are_counted():
    decoder = SUPPLIER.decoder("CSC_Status")
    internal = bytes([0x10, 0x40, 0x00, 0x41, 0, 0, 0, 0])  # page 1, DiagCode INTERNAL (the map's OTHER)
    assert decoder.values(internal)["fault_code"] == UNMAPPED
    undeclared = bytes([0x05, 0x00, 0x07, 0xD0, 0, 0, 0, 0])  # page 0, OpState 5: not in the ECU's table
    assert decoder.values(undeclared)["ecu_state"] == UNMAPPED
    assert decoder.unmapped == {("fault_code", 0x40): 1, ("ecu_state", 5): 1}


def test_encode_errors_name_the_message_and_what_is_wrong():
    encoder = SUPPLIER.encoder("TCU_ClutchReq")
    with pytest.raises(EncodeError, match="quantity 'shift_time' is missing; the message carries"):
        encoder.encode({"shift_command": 3, "request_id": 1})
    with pytest.raises(EncodeError, match="shift_command = 9 has no value in signal \"ClutchReqCmd\""):
        encoder.encode({"shift_command": 9, "shift_time": 0.5, "request_id": 1})
    with pytest.raises(EncodeError, match='"ShiftDur" of message "TCU_ClutchReq": value 20000.0 is outside'):
        encoder.encode({"shift_command": 3, "shift_time": 20.0, "request_id": 1})
    data, clipped = encoder.encode_clipped({"shift_command": 3, "shift_time": 20.0, "request_id": 17})
    assert clipped == ("ShiftDur",) and SUPPLIER.decoder("TCU_ClutchReq").values(data) == {
        "shift_command": 3, "shift_time": 10.0, "request_id": 1}
    with pytest.raises(DecodeError, match="7 bytes, expected 8"):
        SUPPLIER.decoder("TCU_ClutchReq").decode(b"\x00" * 7)
    status = SUPPLIER.encoder("CSC_Status")
    data, clipped = status.encode_clipped({"position_ref": 1.0, "ecu_state": 1, "status_request_id": 0}, 0)
    assert clipped == ("PosTarget",) and math.isclose(SUPPLIER.decoder("CSC_Status").values(data)["position_ref"],
                                                      0.063535)


def test_each_node_gets_its_own_counter():
    a, b = SUPPLIER.encoder("CSC_ValveCmd"), SUPPLIER.encoder("CSC_ValveCmd")
    values = {"current_demand": 0.5, "driver_enable": 1}
    assert a.encode(values) == b.encode(values)
    a.encode(values)
    assert a.e2e.counter == 1 and b.e2e.counter == 0


@pytest.mark.parametrize(("mapping", "message"), CASES, ids=[f"{k}:{n}" for k, n in CASES])
def test_generated_binding_equals_the_cantools_path(mapping, message):
    m = MAPPINGS[mapping]
    spec = m.messages[message]
    encoder, decoder = m.encoder(message), m.decoder(message)
    assert encoder._generated  # every shipped message, the multiplexed status frame included
    reference = m.decoder(message)
    reference._decode = None  # force cantools' decode and the unfused conversions
    for page in spec.pages or (None,):
        @settings(max_examples=40, deadline=None)
        @given(_quantity_values(m, spec, page), st.binary(min_size=spec.length, max_size=spec.length))
        def check(values, payload):
            data = encoder.encode(values, page)
            unprotected = bytearray(data)
            if encoder.e2e is not None:  # the cantools path packs only; compare before the protection
                header = spec.e2e.header_bits()
                for bit in header:
                    unprotected[bit // 8] &= ~(1 << bit % 8)
            assert bytes(unprotected) == encoder._encode_cantools(values, page, None)
            if page is not None:  # an arbitrary payload, with this page's selector
                sel = field_layout(next(s for s in m.catalogue.message(message).signals if s.is_multiplexer),
                                   spec.length)
                order = "big" if sel.big_endian else "little"
                word = int.from_bytes(payload, order) & ~(((1 << sel.length) - 1) << sel.shift) | page << sel.shift
                payload = word.to_bytes(spec.length, order)
            assert decoder.values(payload) == reference.values(payload)

        check()
