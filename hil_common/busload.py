"""Bus load of a catalogue's periodic messages, with worst-case bit stuffing.

The messages are the mapping's (:mod:`hil_common.mapping`: the ECU's catalogue joined with the
bench's own messages), so the figures hold for any catalogue: the sensor and command messages are
found by their roles (the messages that carry the sensor quantities and the command quantities),
never by name; every other periodic message keeps its own period. Frame lengths come from
:mod:`hil_common.bus_timing`: classic CAN (base or extended identifier, n data bytes: 47 + 8n
resp. 67 + 8n bits plus at most floor((34 + 8n - 1) / 4) resp. floor((54 + 8n - 1) / 4) stuff
bits) and CAN FD (the arbitration phase at the nominal bitrate, the data phase at the data bitrate
when the frame switches its bitrate), as documented there.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil_common.bus_timing import FrameBits, PeriodicFrame, frame_bits, wire_time
from hil_common.mapping import Mapping, project_mapping
from hil_common.quantities import COMMANDS, SENSORS

#: the load a run on a bus with a real bitrate may use before it is refused (``--bus-load-limit``)
DEFAULT_LOAD_LIMIT = 0.70


def frame_bits_worst_case(data_bytes: int, extended: bool = False) -> int:
    """Bits on the wire for one classic CAN frame with worst-case stuffing."""
    return frame_bits(data_bytes, extended=extended).total


@dataclass(frozen=True)
class MessageLoad:
    name: str
    period_s: float
    bits: int  #: worst-case bits of one frame (both phases of a CAN FD frame)
    load: float  #: fraction of the bus (1.0 = saturated)
    fd: bool = False
    data_bits: int = 0  #: of ``bits``, those sent at the data bitrate (CAN FD with bitrate switch)
    wire_time_s: float = 0.0


def loop_messages(mapping: Mapping | None = None) -> list[str]:
    """The messages of the control loop: those carrying sensor or command quantities."""
    mapping = mapping or project_mapping()
    names = [spec.name for group in (SENSORS, COMMANDS) for spec in mapping.messages_of(group)]
    return list(dict.fromkeys(names))


def catalogue_periods(mapping: Mapping | None = None) -> dict[str, float]:
    """Every periodic message of the catalogue at its own period [s] (the mapping's, else the cycle time)."""
    mapping = mapping or project_mapping()
    out = {name: spec.period_s for name, spec in mapping.messages.items() if spec.period_s}
    for m in mapping.catalogue.messages:
        if m.name in mapping.catalogue.own and m.name not in mapping.messages and m.cycle_time:
            out[m.name] = m.cycle_time / 1000.0
    return out


def periods_for_sampling(ts_s: float, mapping: Mapping | None = None) -> dict[str, float]:
    """Periods of the periodic messages when the ECU samples every ``ts_s``.

    The sensor and command messages run at Ts; every other periodic message keeps its period.
    """
    mapping = mapping or project_mapping()
    periods = catalogue_periods(mapping)
    for name in loop_messages(mapping):
        periods[name] = ts_s
    return periods


def message_bits(name: str, mapping: Mapping | None = None, *, switched: bool = True) -> FrameBits:
    """Worst-case bits of one frame of ``name`` as the catalogue defines it (CAN FD where it says so;
    the data phase at the data bitrate when the mapping switches the bitrate and ``switched``)."""
    mapping = mapping or project_mapping()
    m = mapping.catalogue.message(name)
    spec = mapping.messages.get(name)
    brs = switched and bool(m.is_fd) and (spec.bitrate_switch if spec is not None else True)
    return frame_bits(m.length, extended=bool(m.is_extended_frame), fd=bool(m.is_fd), brs=brs)


def bus_load(periods: dict[str, float], bitrate: int | None = None, *, mapping: Mapping | None = None,
             data_bitrate: int | None = None) -> list[MessageLoad]:
    """Per-message load for the given periods at ``bitrate`` (the catalogue's by default) and, for
    CAN FD frames that switch their bitrate, ``data_bitrate`` (the catalogue's by default; without
    one the data phase is counted at the nominal bitrate)."""
    mapping = mapping or project_mapping()
    bitrate = bitrate or catalogue_bitrate(mapping)[0]
    if data_bitrate is None:
        data_bitrate = catalogue_bitrate(mapping)[1]
    loads = []
    for name, period in periods.items():
        bits = message_bits(name, mapping, switched=data_bitrate is not None)
        duration = wire_time(bits, bitrate, data_bitrate)
        is_fd = bool(mapping.catalogue.message(name).is_fd)
        loads.append(MessageLoad(name, period, bits.total, duration / period, is_fd, bits.data, duration))
    return loads


def catalogue_bitrate(mapping: Mapping | None = None) -> tuple[int, int | None]:
    """The (nominal, data) bitrates the ECU's catalogue declares: a DBC's ``Baudrate`` and
    ``BaudrateCANFD`` attributes, an ARXML's cluster baud rates; else the project DBC's 1 Mbit/s."""
    mapping = mapping or project_mapping()
    for db in (mapping.catalogue.ecu.db, mapping.catalogue.bench.db):
        attrs = db.dbc.attributes if db.dbc is not None else {}
        if "Baudrate" in attrs:
            fd = attrs.get("BaudrateCANFD")
            return int(attrs["Baudrate"].value), (int(fd.value) if fd is not None else None)
        bus = next((b for b in db.buses if b.baudrate), None)
        if bus is not None:
            return int(bus.baudrate), (int(bus.fd_baudrate) if bus.fd_baudrate else None)
    return 1_000_000, None


def fd_messages(mapping: Mapping | None = None) -> list[str]:
    """The catalogue's CAN FD messages (a bus that cannot carry them cannot run it)."""
    mapping = mapping or project_mapping()
    return [m.name for m in mapping.catalogue.messages if m.is_fd]


def total_load(periods: dict[str, float], bitrate: int, *, mapping: Mapping | None = None,
               data_bitrate: int | None = None) -> float:
    """The bus's total load (fraction) for the given periods."""
    return sum(m.load for m in bus_load(periods, bitrate, mapping=mapping, data_bitrate=data_bitrate))


def load_table(mapping: Mapping, sampling: list[float], bitrate: int, data_bitrate: int | None = None) -> list[dict]:
    """Per sampling time: the loop's load (sensor and command messages at Ts), the total, and each message's."""
    loop = set(loop_messages(mapping))
    rows = []
    for ts in sampling:
        loads = bus_load(periods_for_sampling(ts, mapping), bitrate, mapping=mapping, data_bitrate=data_bitrate)
        rows.append({"ts_s": ts, "bitrate": bitrate, "data_bitrate": data_bitrate,
                     "sensor_and_command": sum(r.load for r in loads if r.name in loop),
                     "total": sum(r.load for r in loads),
                     "messages": {r.name: {"period_s": r.period_s, "bits": r.bits, "data_bits": r.data_bits,
                                           "fd": r.fd, "load": r.load} for r in loads}})
    return rows


def periodic_frames(periods: dict[str, float], bitrate: float, *, data_bitrate: float | None = None,
                    fd: bool = False, mapping: Mapping | None = None) -> list[PeriodicFrame]:
    """The catalogue's messages at the given periods as :class:`PeriodicFrame` (id, wire time, period).

    With ``fd`` every frame is sent as CAN FD, with bit rate switch when ``data_bitrate`` is given.
    """
    mapping = mapping or project_mapping()
    frames = []
    for name, period in periods.items():
        m = mapping.catalogue.message(name)
        as_fd = fd or bool(m.is_fd)
        bits = frame_bits(m.length, extended=bool(m.is_extended_frame), fd=as_fd, brs=as_fd and data_bitrate is not None)
        frames.append(PeriodicFrame(name, m.frame_id, wire_time(bits, bitrate, data_bitrate), period))
    return frames


def lowest_bitrate(periods: dict[str, float], max_load: float = 1.0, *, mapping: Mapping | None = None) -> float:
    """The lowest classic CAN bitrate at which these messages use at most ``max_load`` of the bus [bit/s]."""
    mapping = mapping or project_mapping()
    bits_per_s = 0.0
    for name, period in periods.items():
        m = mapping.catalogue.message(name)
        bits_per_s += frame_bits_worst_case(m.length, m.is_extended_frame) / period
    return bits_per_s / max_load


__all__ = ["DEFAULT_LOAD_LIMIT", "MessageLoad", "bus_load", "catalogue_bitrate", "catalogue_periods", "fd_messages",
           "frame_bits_worst_case", "load_table", "loop_messages", "lowest_bitrate", "message_bits",
           "periodic_frames", "periods_for_sampling", "total_load"]
