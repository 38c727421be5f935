"""Every enumeration of the contract, built from the project DBC's value tables.

As opendbc's ``CANDefine`` does, the codes are read from the catalogue, never typed again by hand:
each enum below is an :class:`enum.IntEnum` made at import from the value table (``VAL_``) of one
signal of ``dbc/clutch.dbc``. The ECU's states and faults, the shift commands, the plant's driver
states, hysteresis modes, faults and configuration answers, the lockstep phases, the pipeline
presets a PLANT_CONFIG names: the soft ECU, the plant emulator, the bench, the dashboard and the
quantities of :mod:`hil_common.quantities` all use these, so a code exists in one place.

``tests/test_enumerations.py`` is the contract test: it fails when a value table loses a name the
code relies on (:data:`REQUIRED`), or when tables that must agree (the three phase tables,
PLANT_FAULT.FaultType and PLANT_STATUS.ActiveFault, the hysteresis modes and the plant model's
modes, the pipelines and the plant's presets) do not.
"""

from __future__ import annotations

import enum

from cantools.database.can import Database

from hil_common.contract import load_database


def value_table(message: str, signal: str, db: Database | None = None) -> dict[int, str]:
    """The value table of ``message.signal`` in the project DBC (value -> name), in value order.

    Raises:
        KeyError: no such message or signal, or the signal has no value table.
    """
    db = db or load_database()
    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    if not sig.choices:
        raise KeyError(f"{message}.{signal} has no value table in {db}")
    return {int(k): str(v) for k, v in sorted(sig.choices.items())}


def enum_from_table(name: str, message: str, signal: str, db: Database | None = None) -> type[enum.IntEnum]:
    """An IntEnum named ``name`` whose members are the value table of ``message.signal``."""
    members = [(label, value) for value, label in value_table(message, signal, db).items()]
    made = enum.IntEnum(name, members, module=__name__, qualname=name)
    made.__doc__ = f"The value table of {message}.{signal} (dbc/clutch.dbc)."
    made.source = (message, signal)
    return made


#: ECU_STATUS.EcuState: the soft ECU's shift state machine (soft_ecu.ecu_logic)
EcuState = enum_from_table("EcuState", "ECU_STATUS", "EcuState")
#: ECU_STATUS.FaultCode: the ECU's active fault
FaultCode = enum_from_table("FaultCode", "ECU_STATUS", "FaultCode")
#: SHIFT_REQUEST.ShiftCommand: what the bench asks for
ShiftCommand = enum_from_table("ShiftCommand", "SHIFT_REQUEST", "ShiftCommand")
#: VALVE_COMMAND.DriverEnable: the valve driver enable
DriverEnable = enum_from_table("DriverEnable", "VALVE_COMMAND", "DriverEnable")
#: ECU_STATUS.ValveSaturated (and every NO/YES flag)
NoYes = enum_from_table("NoYes", "ECU_STATUS", "ValveSaturated")
#: LOCKSTEP_SYNC.SyncPhase: the lockstep phases (hil_common.lockstep)
Phase = enum_from_table("Phase", "LOCKSTEP_SYNC", "SyncPhase")
#: PLANT_STATUS.DriverState: the plant's valve driver
DriverState = enum_from_table("DriverState", "PLANT_STATUS", "DriverState")
#: PLANT_STATUS.HysteresisMode: the piston's hysteresis mode (plant_emulator.plant.Mode by name)
HysteresisMode = enum_from_table("HysteresisMode", "PLANT_STATUS", "HysteresisMode")
#: PLANT_FAULT.FaultType (= PLANT_STATUS.ActiveFault): the faults the plant injects; a scenario's fault types
PlantFault = enum_from_table("PlantFault", "PLANT_FAULT", "FaultType")
#: PLANT_FAULT.FaultChannel: the sensor a sensor fault acts in (= plant_emulator.faults.Channel)
FaultChannel = enum_from_table("FaultChannel", "PLANT_FAULT", "FaultChannel")
#: a plant fault kind k (plant_emulator.faults.FaultKind) is PLANT_FAULT.FaultType PLANT_KIND_BASE + k, same name
PLANT_KIND_BASE = 32
#: PLANT_STATUS.PlantConfigState: the plant's answer to the last PLANT_CONFIG
ConfigState = enum_from_table("ConfigState", "PLANT_STATUS", "PlantConfigState")
#: PLANT_CONFIG.Pipeline: the line presets (plant_emulator.config.PIPELINE_PRESETS, as "short-rigid")
Pipeline = enum_from_table("Pipeline", "PLANT_CONFIG", "Pipeline")

#: the members the code names, per enum: a value table without one of them fails the contract test
REQUIRED: dict[type[enum.IntEnum], tuple[str, ...]] = {
    EcuState: ("INIT", "ENGAGED", "OPENING", "OPEN", "CLOSING", "FAULT"),
    FaultCode: ("NONE", "SENSOR_TIMEOUT", "SENSOR_E2E", "SUPPLY_LOW", "BAD_REQUEST", "SENSOR_INVALID",
                "POSITION_RANGE", "CHAMBER_PRESSURE_RANGE", "SUPPLY_HIGH", "CURRENT_RANGE", "POSITION_RATE",
                "POSITION_PRESSURE_IMPLAUSIBLE", "PRESSURE_TRACKING", "CURRENT_MISMATCH"),
    ShiftCommand: ("NONE", "OPEN", "CLOSE", "FULL_SHIFT", "CLEAR_FAULT"),
    DriverEnable: ("OFF", "ON"),
    NoYes: ("NO", "YES"),
    Phase: ("SENSE", "ACT", "STOP"),
    DriverState: ("OFF_BY_COMMAND", "ON", "OFF_TIMEOUT"),
    HysteresisMode: ("STICK", "SLIP_FORWARD", "SLIP_BACKWARD"),
    PlantFault: ("NONE", "SENSOR_SILENCE", "SENSOR_CRC_CORRUPT", "SENSOR_COUNTER_FREEZE", "POSITION_OFFSET",
                 "SUPPLY_PRESSURE", "COMMAND_IGNORED", "SENSOR_STUCK", "SENSOR_STUCK_LAST", "SENSOR_OFFSET",
                 "SENSOR_GAIN", "SENSOR_NOISE", "SENSOR_DRIFT", "SENSOR_INVALID", "SENSOR_FRAME_MISSING", "SUPPLY_STEP",
                 "SUPPLY_RAMP", "AIR_IN_LINE", "CHAMBER_LEAK", "SPOOL_STUCK", "SPOOL_STUCK_HERE", "COIL_OPEN",
                 "COIL_SHORT", "COIL_TURN_SHORT", "LINE_BLOCKED"),
    FaultChannel: ("POSITION", "CHAMBER_PRESSURE", "SUPPLY_PRESSURE", "VALVE_CURRENT"),
    ConfigState: ("NONE", "APPLIED", "REFUSED"),
}
#: other signals whose value table must equal an enum's (one table per meaning)
SAME_TABLE: dict[tuple[str, str], type[enum.IntEnum]] = {
    ("LOCKSTEP_ACK_PLANT", "AckPlantPhase"): Phase,
    ("LOCKSTEP_ACK_ECU", "AckEcuPhase"): Phase,
    ("PLANT_STATUS", "ActiveFault"): PlantFault,
    ("PLANT_CONFIG", "ResetToRest"): NoYes,
    ("PLANT_FAULT", "FaultClear"): NoYes,
}


def preset_name(pipeline: Pipeline) -> str:
    """The plant preset a Pipeline member names: SHORT_RIGID -> "short-rigid"."""
    return pipeline.name.lower().replace("_", "-")


def names(kind: type[enum.IntEnum]) -> dict[int, str]:
    """Code -> name of an enum (for tables and the dashboard)."""
    return {m.value: m.name for m in kind}


def codes(kind: type[enum.IntEnum]) -> dict[str, int]:
    """Name -> code of an enum (the bench's names of an enumerated quantity)."""
    return {m.name: m.value for m in kind}


__all__ = ["EcuState", "FaultCode", "ShiftCommand", "DriverEnable", "NoYes", "Phase", "DriverState",
           "HysteresisMode", "PlantFault", "FaultChannel", "PLANT_KIND_BASE", "ConfigState", "Pipeline", "REQUIRED", "SAME_TABLE", "value_table",
           "enum_from_table", "preset_name", "names", "codes"]
