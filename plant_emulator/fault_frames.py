"""PLANT_FAULT on the wire: what a frame asks the plant node to do, and the invalid raw of a sensor.

A PLANT_FAULT frame (dbc/clutch.dbc, docs/faults.md "Commanding a fault") carries FaultType,
FaultChannel, FaultClear, FaultSeed, FaultRampRate and FaultValue. :func:`fault_request` turns
its decoded signals into a :class:`FaultRequest` or says, naming the signal, why it cannot be
followed. The plant kinds are FaultType ``PLANT_KIND_BASE + FaultKind`` (same name) and become a
:class:`FaultSpec`; the older node faults (FaultType 1..6) keep their meaning: three of them map
onto plant kinds (:data:`LEGACY_SPECS`), the three transport ones (CRC corrupt, counter freeze,
command ignored) stay in the node.

:func:`invalid_raw_writer` is the sending side of a sensor's "invalid value": the all-ones raw of
its signal, which the DBC's range (ending one raw step lower) keeps out of every valid reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from hil_common.enums import PLANT_KIND_BASE, FaultChannel, NoYes, PlantFault
from hil_common.fastcodec import field_layout
from plant_emulator.faults import Channel, FaultKind, FaultSpec

#: the older node faults that are plant kinds: FaultType -> (kind, channel); FaultValue is the magnitude
LEGACY_SPECS: dict[PlantFault, tuple[FaultKind, Channel | None]] = {
    PlantFault.SENSOR_SILENCE: (FaultKind.SENSOR_FRAME_MISSING, Channel.POSITION),
    PlantFault.POSITION_OFFSET: (FaultKind.SENSOR_OFFSET, Channel.POSITION),
    PlantFault.SUPPLY_PRESSURE: (FaultKind.SUPPLY_STEP, None),
}
#: the older node faults that act in the node's transport, not in the plant
TRANSPORT_FAULTS = (PlantFault.SENSOR_CRC_CORRUPT, PlantFault.SENSOR_COUNTER_FREEZE, PlantFault.COMMAND_IGNORED)
#: the sensor quantity each channel's reading travels as
CHANNEL_QUANTITY = {Channel.POSITION: "clutch_position", Channel.CHAMBER_PRESSURE: "chamber_pressure",
                    Channel.SUPPLY_PRESSURE: "supply_pressure", Channel.VALVE_CURRENT: "valve_current"}


def fault_type_of(kind: FaultKind) -> PlantFault:
    """The PLANT_FAULT.FaultType of a plant fault kind."""
    return PlantFault(PLANT_KIND_BASE + int(kind))


def kind_of(fault: PlantFault) -> FaultKind | None:
    """The plant fault kind a FaultType commands (None for NONE and the older node faults)."""
    value = int(fault) - PLANT_KIND_BASE
    return FaultKind(value) if value in FaultKind._value2member_map_ else None


@dataclass(frozen=True)
class FaultRequest:
    """What one PLANT_FAULT frame asks for.

    Attributes:
        fault: the FaultType.
        clear: clear this fault (FaultType NONE: every fault) instead of injecting it.
        spec: the plant fault to inject (None for a clear, NONE and the transport faults).
        value: FaultValue as sent (the older faults' magnitude).
        kind: the plant kind (None for NONE and the older faults).
        channel: the sensor of a sensor kind.
    """

    fault: PlantFault
    clear: bool
    spec: FaultSpec | None
    value: float
    kind: FaultKind | None = None
    channel: Channel | None = None


def fault_signals(fault: PlantFault | str, *, channel: Channel | str | int = 0, value: float = 0.0,
                  rate: float = 0.0, seed: int = 0, clear: bool = False) -> dict[str, float]:
    """The PLANT_FAULT signals that command a fault (the inverse of :func:`fault_request`).

    Args:
        fault: the FaultType (member or name).
        channel: the sensor of a sensor fault.
        value: the magnitude (for SENSOR_DRIFT: ``rate`` goes here, see the DBC's comment).
        rate: SENSOR_DRIFT's or SUPPLY_RAMP's rate.
        seed: SENSOR_NOISE's seed.
        clear: clear the fault instead.
    """
    fault = PlantFault[fault] if isinstance(fault, str) else PlantFault(fault)
    channel = Channel[channel] if isinstance(channel, str) else Channel(channel)
    drift = kind_of(fault) is FaultKind.SENSOR_DRIFT
    return {"FaultType": int(fault), "FaultChannel": int(channel), "FaultClear": int(NoYes.YES if clear else NoYes.NO),
            "FaultSeed": seed, "FaultRampRate": 0.0 if drift else rate, "FaultValue": rate if drift else value}


def fault_request(values: dict[str, float]) -> FaultRequest | str:
    """The request a decoded PLANT_FAULT frame makes, or why it cannot be followed (naming the signal)."""
    code = int(values["FaultType"])
    if code not in PlantFault._value2member_map_:
        return f"PLANT_FAULT.FaultType must be one of {[int(f) for f in PlantFault]}, got {code}"
    fault = PlantFault(code)
    clear = int(values["FaultClear"]) == NoYes.YES
    value, ramp, seed = float(values["FaultValue"]), float(values["FaultRampRate"]), int(values["FaultSeed"])
    channel = int(values["FaultChannel"])
    if not math.isfinite(value):
        return f"PLANT_FAULT.FaultValue must be a finite number, got {value!r}"
    kind = kind_of(fault)
    if kind is None:
        spec = None
        if fault in LEGACY_SPECS and not clear:
            legacy_kind, legacy_channel = LEGACY_SPECS[fault]
            spec = _spec(legacy_kind, legacy_channel, magnitude=value)
        problem = _unused(fault, {"FaultChannel": channel, "FaultSeed": seed, "FaultRampRate": ramp})
        if problem is not None or isinstance(spec, str):
            return problem or spec
        return FaultRequest(fault, clear or fault == PlantFault.NONE, spec, value)
    sensor_channel = Channel(channel) if kind.is_sensor else None
    if not kind.is_sensor and channel != 0:
        return (f"PLANT_FAULT.FaultChannel must be 0 ({FaultChannel(0).name}) for {fault.name} (not a sensor "
                f"fault), got {channel}")
    if clear:
        problem = _unused(fault, {"FaultSeed": seed, "FaultRampRate": ramp, "FaultValue": value})
        return problem or FaultRequest(fault, True, None, value, kind, sensor_channel)
    magnitude, rate = value, 0.0
    if kind is FaultKind.SENSOR_DRIFT:
        magnitude, rate = 0.0, value
    elif kind is FaultKind.SUPPLY_RAMP:
        rate = ramp
    elif ramp != 0.0:
        return f"PLANT_FAULT.FaultRampRate must be 0 for {fault.name} (SUPPLY_RAMP only), got {ramp!r}"
    spec = _spec(kind, sensor_channel, magnitude=magnitude, rate=rate, seed=seed)
    return spec if isinstance(spec, str) else FaultRequest(fault, False, spec, value, kind, sensor_channel)


def _spec(kind: FaultKind, channel: Channel | None, **fields) -> FaultSpec | str:
    try:
        return FaultSpec(kind, channel, **fields)
    except ValueError as exc:
        text = str(exc)
        rate = "FaultValue" if kind is FaultKind.SENSOR_DRIFT else "FaultRampRate"
        for field, signal in (("magnitude", "FaultValue"), ("rate", rate), ("seed", "FaultSeed"),
                              ("channel", "FaultChannel")):
            text = text.replace(f"FaultSpec.{field}:", f"PLANT_FAULT.{signal} ({field}):")
        return text


def _unused(fault: PlantFault, signals: dict[str, float]) -> str | None:
    for name, value in signals.items():
        if value != 0:
            return f"PLANT_FAULT.{name} must be 0 for {fault.name} (it does not use it), got {value!r}"
    return None


def invalid_raw_writer(encoder, signal: str) -> Callable[[bytearray], None]:
    """A function that writes the all-ones raw (the invalid value) of ``signal`` into a frame of ``encoder``."""
    f = field_layout(encoder._message.get_signal_by_name(signal), encoder.length)
    mask, order, length = ((1 << f.length) - 1) << f.shift, "big" if f.big_endian else "little", encoder.length

    def write(buf: bytearray) -> None:
        buf[:] = (int.from_bytes(buf, order) | mask).to_bytes(length, order)

    return write
