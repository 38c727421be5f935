"""The generated fast path is bit-exact with cantools; bad values and frames are named errors."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_common.codec import Codec
from hil_common.errors import DecodeError, EncodeError

CODEC = Codec()
FAST = [mc for mc in CODEC.by_name.values() if mc.has_fast_path]


def _raw_values(mc):
    """A strategy of in-range physical values built from raw integers (what cantools can hold)."""
    fields = {}
    for s in mc.message.signals:
        lo_raw = round((s.minimum - s.offset) / s.scale)
        hi_raw = round((s.maximum - s.offset) / s.scale)
        lo_raw, hi_raw = sorted((lo_raw, hi_raw))
        fields[s.name] = st.integers(lo_raw, hi_raw).map(lambda r, s=s: r * s.scale + s.offset).filter(
            lambda v, s=s: s.minimum <= v <= s.maximum
        )
    return st.fixed_dictionaries(fields)


def test_hot_messages_use_the_generated_fast_path():
    for name in ("SENSOR_FRAME", "VALVE_COMMAND", "ECU_STATUS", "PLANT_TRUTH_1", "PLANT_TRUTH_2", "LOCKSTEP_SYNC"):
        assert CODEC[name].has_fast_path, name
    assert not CODEC["PLANT_FAULT"].has_fast_path  # float signal: cantools path


@pytest.mark.parametrize("mc", FAST, ids=[mc.name for mc in FAST])
def test_fast_path_is_bit_exact_with_cantools(mc):
    @settings(max_examples=200, deadline=None)
    @given(_raw_values(mc))
    def check(values):
        fast = mc.encode(values)
        assert fast == mc.encode_cantools(values)
        assert mc.decode(fast) == mc.decode_cantools(fast)

    check()


ARRAYS = [mc for mc in CODEC.by_name.values() if mc.takes_arrays]


def _any_values(mc):
    """Values in and out of each signal's range (a tenth of the span beyond either end), NaN among them."""
    fields = {}
    for s in mc.message.signals:
        span = s.maximum - s.minimum
        fields[s.name] = st.one_of(st.floats(s.minimum - span / 10, s.maximum + span / 10), st.just(float("nan")),
                                   st.sampled_from([s.minimum, s.maximum]))
    return st.fixed_dictionaries(fields)


def test_the_status_and_lockstep_messages_take_value_arrays():
    for name in ("PLANT_STATUS", "LOCKSTEP_SYNC", "LOCKSTEP_ACK_PLANT", "SHIFT_REQUEST"):
        assert CODEC[name].takes_arrays, name
    assert not CODEC["PLANT_FAULT"].takes_arrays  # a float signal: no compiled path
    with pytest.raises(ValueError, match="PLANT_FAULT"):
        CODEC["PLANT_FAULT"].array()


@pytest.mark.parametrize("mc", ARRAYS, ids=[mc.name for mc in ARRAYS])
def test_a_value_array_packs_as_the_dict_does_clipping_included(mc):
    @settings(max_examples=300, deadline=None)
    @given(_any_values(mc))
    def check(values):
        array = mc.array()
        array[:] = [values[name] for name in mc.signal_names]
        assert mc.encode_clipped(array) == mc.encode_clipped(values)

    check()


def test_a_strict_encode_of_a_value_array_names_the_value_out_of_range():
    mc = CODEC["PLANT_STATUS"]
    array = mc.array()
    assert mc.encode(array) == mc.encode(dict(zip(mc.signal_names, array.tolist())))
    array[mc.signal_names.index("CommandTimeouts")] = 256.0
    with pytest.raises(EncodeError, match=r"PLANT_STATUS\.CommandTimeouts.*\[0, 255\].*256"):
        mc.encode(array)


def test_a_value_array_of_the_wrong_shape_is_named():
    mc = CODEC["PLANT_STATUS"]
    with pytest.raises(EncodeError, match="PLANT_STATUS values.*9 float64"):
        mc.encode_clipped(mc.array()[:3])
    with pytest.raises(EncodeError, match="PLANT_STATUS values.*float64"):
        mc.encode_clipped(mc.array().astype("int64"))


@pytest.mark.parametrize("mc", FAST, ids=[mc.name for mc in FAST])
def test_fast_decode_matches_cantools_on_arbitrary_bytes(mc):
    @settings(max_examples=200, deadline=None)
    @given(st.binary(min_size=mc.length, max_size=mc.length))
    def check(data):
        assert mc.decode(data) == mc.decode_cantools(data)

    check()


def test_physical_round_trip_within_half_a_step():
    mc = CODEC["SENSOR_FRAME"]
    values = {"SensorCrc": 0, "SensorCounter": 3, "ClutchPosition": 4.2345e-3, "ChamberPressure": 2.5e6,
              "SupplyPressure": 5e6, "ValveCurrent": 1.2345}
    out = mc.decode(mc.encode(values))
    for name, value in values.items():
        step = mc.message.get_signal_by_name(name).scale
        assert abs(out[name] - value) <= step / 2 + 1e-12


@pytest.mark.parametrize("path", ["encode", "encode_cantools"])
def test_out_of_range_value_names_signal_value_and_range(path):
    mc = CODEC["SENSOR_FRAME"]
    values = {"SensorCrc": 0, "SensorCounter": 0, "ClutchPosition": 0.02, "ChamberPressure": 0.0,
              "SupplyPressure": 5e6, "ValveCurrent": 1.0}
    with pytest.raises(EncodeError) as err:
        getattr(mc, path)(values)
    text = str(err.value)
    assert "ClutchPosition" in text and "0.02" in text and "SENSOR_FRAME" in text
    if path == "encode":
        assert "0.015382" in text and "-0.001" in text


def test_missing_signal_and_unknown_message_are_named():
    with pytest.raises(EncodeError, match="ValveCurrent"):
        CODEC["SENSOR_FRAME"].encode({"SensorCrc": 0, "SensorCounter": 0, "ClutchPosition": 0.0,
                                      "ChamberPressure": 0.0, "SupplyPressure": 0.0})
    with pytest.raises(KeyError, match="NO_SUCH"):  # a lookup, not an encoding: KeyError (hil_common.errors)
        CODEC["NO_SUCH"]


def test_wrong_length_is_a_decode_error():
    with pytest.raises(DecodeError, match="8 bytes long"):
        CODEC["SENSOR_FRAME"].decode(b"\x00" * 5)


def test_choice_lookup():
    assert CODEC.choice_value("ECU_STATUS", "EcuState", "FAULT") == 5
    with pytest.raises(KeyError, match="BROKEN"):
        CODEC.choice_value("ECU_STATUS", "EcuState", "BROKEN")
