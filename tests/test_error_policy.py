"""The error policy of hil_common.errors, followed: the same bad argument raises the same class
in sibling classes, with the one message shape; codec bugs are not re-labelled; lookups raise KeyError."""

from __future__ import annotations

import re

import pytest

from hil_common import codec as codec_module
from hil_common.clock import RealtimeRunner
from hil_common.codec import Codec
from hil_common.errors import BenchError, ConfigError, DecodeError, EncodeError, must_be
from hil_common.lockstep import LockstepMaster
from soft_ecu.controller import ClutchController
from soft_ecu.design_model import DesignModel
from soft_ecu.node import EcuNode
from plant_emulator.fault_frames import fault_signals

SHAPE = re.compile(r"`[^`]+` must be .+, got .+\.")


def _raised(call) -> Exception:
    with pytest.raises(Exception) as info:
        call()
    return info.value


@pytest.mark.parametrize("bad", [0.0, -1e-3, float("nan"), float("inf"), True, "fast"])
def test_realtime_runner_and_lockstep_master_refuse_a_bad_period_alike(bad):
    a = _raised(lambda: RealtimeRunner(None, bad))
    b = _raised(lambda: LockstepMaster(None, bad, {}, on_frame=print))
    assert type(a) is type(b) is ValueError  # an argument: ValueError, not a BenchError
    assert SHAPE.fullmatch(str(a)) and SHAPE.fullmatch(str(b))


@pytest.mark.parametrize("bad", [0.0, -0.002, float("nan"), True])
def test_ecu_node_and_clutch_controller_refuse_a_bad_ts_alike(bad):
    design = DesignModel()
    a = _raised(lambda: EcuNode(None, design, bad))
    b = _raised(lambda: ClutchController(design, bad))
    assert type(a) is type(b) is ValueError and str(a) == str(b)


def test_configuration_errors_are_value_errors_and_bench_errors():
    assert issubclass(ConfigError, ValueError) and issubclass(ConfigError, BenchError)


def test_the_one_message_shape():
    assert must_be("plant.ps", "a finite number", True) == "`plant.ps` must be a finite number, got True."
    assert SHAPE.fullmatch(must_be("x", "y", "z", literal=True))


def test_codec_lookups_raise_key_error_also_on_decode_paths():
    codec = Codec()
    with pytest.raises(KeyError) as info:
        codec["NO_SUCH_MESSAGE"]
    assert not isinstance(info.value, EncodeError)
    with pytest.raises(KeyError):
        codec.choice_value("ECU_STATUS", "EcuState", "NO_SUCH_STATE")


def test_a_bug_inside_the_codec_is_not_relabelled(monkeypatch):
    """cantools raising something it should not (a bug) surfaces as itself, not as Encode/DecodeError."""
    mc = Codec()["PLANT_FAULT"]  # the cantools path (a float signal)

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(mc.message, "encode", broken)
    monkeypatch.setattr(mc.message, "decode", broken)
    with pytest.raises(ZeroDivisionError):
        mc.encode(fault_signals(1))
    with pytest.raises(ZeroDivisionError):
        mc.decode(b"\x00" * 8)


def test_what_cantools_does_refuse_is_an_encode_or_decode_error():
    mc = Codec()["PLANT_FAULT"]
    with pytest.raises(EncodeError, match="FaultValue"):
        mc.encode({**fault_signals(1), "FaultValue": float("nan")})  # cantools itself would let NaN through
    with pytest.raises(EncodeError, match="FaultType"):
        mc.encode({k: v for k, v in fault_signals(1).items() if k != "FaultType"})
    with pytest.raises(DecodeError, match="8 bytes"):
        mc.decode(b"\x00" * 3)


def test_the_codec_catches_only_cantools_errors():
    source = open(codec_module.__file__).read()
    assert "except Exception" not in source and "except BaseException" not in source
