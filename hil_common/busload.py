"""Bus load of the contract's periodic messages, with worst-case bit stuffing.

Classic CAN, 11-bit identifier, n data bytes: 47 + 8n bits of frame (SOF to the 3-bit
interframe space) plus at most floor((34 + 8n - 1) / 4) stuff bits in the 34 + 8n bits
from SOF to the end of the CRC (Davis, Burns, Bril, Lukkien 2007).
"""

from __future__ import annotations

from dataclasses import dataclass

from cantools.database.can import Database

from hil_common.contract import bitrate as dbc_bitrate
from hil_common.contract import cycle_time_s
from hil_common.contract import load_database


def frame_bits_worst_case(data_bytes: int, extended: bool = False) -> int:
    """Bits on the wire for one classic CAN frame with worst-case stuffing."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"`data_bytes` must be 0..8 for classic CAN, got {data_bytes}")
    stuffable = (54 if extended else 34) + 8 * data_bytes
    fixed = (67 if extended else 47) + 8 * data_bytes
    return fixed + (stuffable - 1) // 4


@dataclass(frozen=True)
class MessageLoad:
    name: str
    period_s: float
    bits: int
    load: float  #: fraction of the bus (1.0 = saturated)


def periods_for_sampling(ts_s: float, db: Database | None = None) -> dict[str, float]:
    """Periods of the periodic messages when the ECU samples every ``ts_s``.

    The sensor frame and the valve command run at Ts; every other periodic message keeps its
    DBC cycle time.
    """
    db = db or load_database()
    periods = {m.name: cycle_time_s(m) for m in db.messages if m.cycle_time}
    periods["SENSOR_FRAME"] = ts_s
    periods["VALVE_COMMAND"] = ts_s
    return periods


def bus_load(periods: dict[str, float], bitrate: int | None = None, db: Database | None = None) -> list[MessageLoad]:
    """Per-message load for the given periods."""
    db = db or load_database()
    bitrate = bitrate or dbc_bitrate(db)
    loads = []
    for name, period in periods.items():
        m = db.get_message_by_name(name)
        bits = frame_bits_worst_case(m.length, m.is_extended_frame)
        loads.append(MessageLoad(name, period, bits, bits / period / bitrate))
    return loads
