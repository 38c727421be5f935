"""``clutch-bench dbc``: the message set, cycle times and bus load; with ``--dbc``/``--mapping``, an
ECU's catalogue through its mapping (which signal carries each quantity, scaling, E2E, period).

The bus load is the catalogue's (:mod:`hil_common.busload`): the sensor and command messages at each
sampling time Ts, every other periodic message at its own period, worst-case bit stuffing, classic
and CAN FD frame lengths as the catalogue defines its frames, at the nominal bitrate and, for FD
frames that switch their bitrate, the data bitrate.
"""

from __future__ import annotations

import json

from rich.console import Console
from rich.table import Table

from bench.commands.common import positive_float, positive_int
from hil_common.busload import DEFAULT_LOAD_LIMIT, catalogue_bitrate, fd_messages, load_table
from hil_common.catalogue import describe_id
from hil_common.contract import attribute, dbc_path, load_database
from hil_common.mapping import project_mapping

SAMPLING = [0.0002, 0.0005, 0.001, 0.002, 0.005, 0.01]


def add_subparsers(sub) -> None:
    p = sub.add_parser("dbc", help="list the DBC's messages, signals, cycle times and bus load",
                       description="List the contract and the bus load it makes (worst-case bit stuffing).")
    p.add_argument("--bitrate", type=positive_int, action="append", default=None,
                   help="nominal bitrate [bit/s] of the bus-load table (repeatable: one column each; default: the "
                        "catalogue's Baudrate)")
    p.add_argument("--data-bitrate", type=positive_int, default=None,
                   help="CAN FD data-phase bitrate [bit/s] for the frames that switch it (default: the catalogue's "
                        "BaudrateCANFD; without one FD frames are counted at the nominal bitrate)")
    p.add_argument("--ts", type=positive_float, action="append", default=None,
                   help="ECU sampling time [s]: the sensor and command messages run at it (repeatable; "
                        "default 0.0002 0.0005 0.001 0.002 0.005 0.01)")
    p.add_argument("--signals", action="store_true", help="also list every signal")
    p.add_argument("--json", action="store_true",
                   help="print the catalogue (messages, signals, attributes) and the bus load as one JSON document")
    p.add_argument("--dbc", default=None, metavar="FILE",
                   help="the ECU's communication matrix (DBC, ARXML or KCD); with --mapping, or the packaged "
                        "mapping of a packaged catalogue")
    p.add_argument("--mapping", default=None, metavar="FILE",
                   help="the mapping file binding the bench's quantities to the catalogue's signals (TOML, see "
                        "dbc/mappings/); without --dbc, the catalogue it names")
    p.set_defaults(func=run)


def run(args, argv) -> int:
    if args.dbc or args.mapping:
        return run_mapping(args)
    mapping = project_mapping()
    db = load_database()
    rates, data_rate = _rates(args, mapping)
    sampling = SAMPLING if args.ts is None else args.ts
    loads = [row for rate in rates for row in load_table(mapping, sampling, rate, data_rate)]
    if args.json:
        print(json.dumps(catalogue(db, rates[0], sampling) | {"bus_load": _plain(loads)}, indent=2))
        return 0
    console = Console()
    console.print(f"DBC: {dbc_path()}")
    msgs = Table(title="messages")
    for col in ("id", "name", "sender", "DLC", "cycle [ms]", "E2E"):
        msgs.add_column(col)
    for m in db.messages:
        e2e = attribute(m, "E2EProfile") or ""
        e2e = f"{e2e} id 0x{attribute(m, 'E2EDataID'):04X}" if e2e else ""
        msgs.add_row(f"0x{m.frame_id:03X}", m.name, ",".join(m.senders), str(m.length),
                     str(m.cycle_time or "event"), e2e)
    console.print(msgs)
    if args.signals:
        console.print(_signals_table(db))
    console.print(_load_table(loads, mapping))
    return 0


def _rates(args, mapping) -> tuple[list[int], int | None]:
    nominal, data = catalogue_bitrate(mapping)
    return (args.bitrate or [nominal]), (args.data_bitrate or data)


def _plain(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items()} for row in rows]


def catalogue(db, rate: int, sampling: list[float]) -> dict:
    """The DBC as plain data: messages with their attributes and signals, and the bus load (fractions)."""
    messages = []
    for m in db.messages:
        attributes = {name: attribute(m, name) for name in (m.dbc.attributes if m.dbc else {})}
        messages.append({
            "frame_id": m.frame_id, "name": m.name, "senders": m.senders, "length": m.length,
            "cycle_time_ms": m.cycle_time, "send_type": m.send_type, "comment": m.comment,
            "attributes": attributes,
            "signals": [{"name": s.name, "start": s.start, "length": s.length, "byte_order": s.byte_order,
                         "signed": s.is_signed, "float": s.is_float, "scale": s.scale, "offset": s.offset,
                         "minimum": s.minimum, "maximum": s.maximum, "unit": s.unit or None,
                         "raw_start_value": s.raw_initial,
                         "choices": {str(k): str(v) for k, v in s.choices.items()} if s.choices else None,
                         "receivers": s.receivers, "comment": s.comment} for s in m.signals],
        })
    return {"dbc": str(dbc_path()), "attributes": {k: a.value for k, a in db.dbc.attributes.items()},
            "bitrate": rate, "nodes": [n.name for n in db.nodes], "messages": messages}


def run_mapping(args) -> int:
    """The resolved mapping and the message list of an ECU's catalogue joined with the bench's own."""
    from hil_common.mapping import load_mapping

    mapping = load_mapping(args.mapping, args.dbc)
    project = mapping.catalogue.ecu is mapping.catalogue.bench
    db = mapping.catalogue.database()
    rates, data_rate = _rates(args, mapping)
    sampling = SAMPLING if args.ts is None else args.ts
    loads = [row for rate in rates for row in load_table(mapping, sampling, rate, data_rate)]
    if args.json:
        doc = catalogue(db, rates[0], sampling) if project else _messages_json(mapping, db, rates[0])
        doc.update(dbc=str(mapping.catalogue.ecu.path), resolved=mapping.to_dict(), bus_load=_plain(loads),
                   data_bitrate=data_rate, fd_messages=fd_messages(mapping))
        print(json.dumps(doc, indent=2))
        return 0
    console = Console()
    ecu = mapping.catalogue.ecu
    console.print(f"catalogue: {ecu.path} ({ecu.format.upper()})\nmapping: {mapping.path}\n"
                  f"bench's own messages: {mapping.catalogue.bench.path}")
    console.print(_mapping_table(mapping))
    console.print("absent (the ECU's catalogue does not carry them): " + (", ".join(sorted(mapping.absent)) or "none"))
    console.print(_messages_table(mapping))
    if args.signals:
        console.print(_signals_table(db))
    console.print(_load_table(loads, mapping))
    return 0


def _mapping_table(mapping) -> Table:
    table = Table(title="mapping: quantity -> signal (SI = gain * value + offset)")
    for col in ("group", "quantity", "message.signal", "conversion", "E2E", "period [ms]"):
        table.add_column(col)
    for q, b in mapping.bindings.items():
        spec = mapping.messages.get(b.message)
        page = f" (page {', '.join(map(str, b.pages))})" if b.pages else ""
        table.add_row(b.quantity.group, q, f"{b.message}.{b.signal}{page}", b.describe(),
                      f"P{spec.e2e.profile:02d}" if spec and spec.e2e else "", _ms(spec.period_s) if spec else "")
    return table


def _messages_table(mapping) -> Table:
    cat = mapping.catalogue
    table = Table(title="messages")
    for col in ("id", "name", "from", "sender", "node", "DLC", "frame", "period [ms]", "E2E", "carries"):
        table.add_column(col)
    for m in cat.messages:
        spec = mapping.messages.get(m.name)
        frame = ("FD" + (" BRS" if spec and spec.bitrate_switch else "")) if m.is_fd else "classic"
        period = _ms(spec.period_s) if spec else (str(m.cycle_time) if m.cycle_time else "event")
        table.add_row(describe_id(m), m.name, "bench" if m.name in cat.own else "ECU", ",".join(m.senders),
                      spec.sender if spec else "", str(m.length), frame, period, spec.e2e.describe() if spec and spec.e2e else "",
                      ", ".join(spec.quantities) if spec else "")
    return table


def _signals_table(db) -> Table:
    sig = Table(title="signals")
    for col in ("message", "signal", "bits", "order", "scale", "range", "unit"):
        sig.add_column(col)
    for m in db.messages:
        for s in m.signals:
            lo = "" if s.minimum is None else f"{s.minimum:g}"
            hi = "" if s.maximum is None else f"{s.maximum:g}"
            sig.add_row(m.name, s.name, f"{s.start}+{s.length}", "BE" if s.byte_order == "big_endian" else "LE",
                        f"{s.scale:g}", f"{lo}..{hi}", s.unit or ("table" if s.choices else ""))
    return sig


def _load_table(rows: list[dict], mapping) -> Table:
    """Per sampling time and bitrate: the loop's messages at Ts and the total, against the run limit."""
    fd = fd_messages(mapping)
    data = rows[0]["data_bitrate"] if rows else None
    frames = (f"CAN FD frames {', '.join(fd)}" + (f" with the data phase at {data / 1e6:g} Mbit/s" if data else
                                                  " at the nominal bitrate")) if fd else "classic CAN frames"
    load = Table(title=f"bus load, worst-case bit stuffing, {frames}; sensor and command messages at Ts, the rest "
                       f"at their periods; a run on a real bus is refused above {DEFAULT_LOAD_LIMIT:.0%}")
    for col in ("Ts [ms]", "bitrate", "sensor+command", "total", ""):
        load.add_column(col)
    for row in rows:
        verdict = "OVERLOAD" if row["total"] > 1 else ("over the limit" if row["total"] > DEFAULT_LOAD_LIMIT else "fits")
        load.add_row(f"{row['ts_s'] * 1e3:g}", f"{row['bitrate'] / 1e3:g} kbit/s", f"{row['sensor_and_command']:.1%}",
                     f"{row['total']:.1%}", verdict)
    return load


def _ms(period_s: float | None) -> str:
    return "event" if period_s is None else f"{period_s * 1e3:g}"


def _messages_json(mapping, db, rate: int) -> dict:
    cat = mapping.catalogue
    messages = []
    for m in db.messages:
        messages.append({
            "frame_id": m.frame_id, "extended": bool(m.is_extended_frame), "fd": bool(m.is_fd), "name": m.name,
            "from": "bench" if m.name in cat.own else "ECU", "file": str(cat.source[m.name].path),
            "senders": m.senders, "length": m.length, "cycle_time_ms": m.cycle_time, "comment": m.comment,
            "signals": [{"name": s.name, "start": s.start, "length": s.length, "byte_order": s.byte_order,
                         "signed": s.is_signed, "float": s.is_float, "scale": s.scale, "offset": s.offset,
                         "minimum": s.minimum, "maximum": s.maximum, "unit": s.unit or None,
                         "multiplexer_ids": s.multiplexer_ids, "is_multiplexer": s.is_multiplexer,
                         "choices": {str(k): str(v) for k, v in s.choices.items()} if s.choices else None,
                         "receivers": s.receivers} for s in m.signals],
        })
    return {"bitrate": rate, "messages": messages}
