"""Print the README's bus-load table: which sampling times Ts fit classic CAN at 500 kbit/s and
1 Mbit/s, and which need CAN FD, from the project's own bus-load code (:mod:`hil_common.busload`:
worst-case bit stuffing, the catalogue's frame lengths, 11- or 29-bit identifiers, the FD data
phase at the data bitrate).

    .venv/bin/python tools/bus_load_table.py

Each cell is the ECU's traffic: the sensor and command messages at Ts plus the ECU's status
messages at their catalogue periods (what a production ECU's bus carries; the plant's truth is the
bench's own instrumentation, on a channel of its own as ``--bus-timing ecu`` models it), and in
brackets the loop alone (sensors and command). A configuration fits when the ECU's traffic stays
within the bench's limit (70%, ``--bus-load-limit``). The last column sends every frame of the
project's catalogue as CAN FD with bitrate switch (:func:`hil_common.busload.periodic_frames`).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil_common.busload import (DEFAULT_LOAD_LIMIT, loop_messages, periodic_frames,  # noqa: E402
                                periods_for_sampling)
from hil_common.mapping import load_mapping  # noqa: E402
from hil_common.quantities import COMMANDS, SENSORS, STATUS  # noqa: E402

SAMPLING_S = (0.0002, 0.0005, 0.001, 0.002, 0.005, 0.01)
#: (column, mapping, nominal bitrate, data bitrate, every frame as CAN FD)
COLUMNS = (
    ("clutch.dbc 500k", "dbc/mappings/clutch.toml", 500_000, None, False),
    ("clutch.dbc 1M", "dbc/mappings/clutch.toml", 1_000_000, None, False),
    ("supplier_ecu.dbc 500k (29-bit)", "dbc/mappings/supplier_ecu.toml", 500_000, None, False),
    ("supplier_ecu.dbc 1M (29-bit)", "dbc/mappings/supplier_ecu.toml", 1_000_000, None, False),
    ("clutch_fd.dbc 1M/2M", "dbc/mappings/clutch_fd.toml", 1_000_000, 2_000_000, False),
    ("clutch_fd.dbc 1M/5M", "dbc/mappings/clutch_fd.toml", 1_000_000, 5_000_000, False),
    ("clutch.dbc all FD 1M/5M", "dbc/mappings/clutch.toml", 1_000_000, 5_000_000, True),
)


def ecu_traffic(mapping, ts_s: float, nominal: int, data: int | None, all_fd: bool) -> tuple[float, float]:
    """(ECU's traffic, loop) as fractions of the bus at Ts."""
    ecu = {spec.name for group in (SENSORS, COMMANDS, STATUS) for spec in mapping.messages_of(group)}
    loop = set(loop_messages(mapping))
    periods = {n: p for n, p in periods_for_sampling(ts_s, mapping).items() if n in ecu}
    frames = periodic_frames(periods, nominal, data_bitrate=data, fd=all_fd, mapping=mapping)
    return (sum(f.duration / f.period for f in frames),
            sum(f.duration / f.period for f in frames if f.name in loop))


def main() -> None:
    mappings = {path: load_mapping(ROOT / path) for _, path, *_ in COLUMNS}
    print("| Ts | " + " | ".join(c[0] for c in COLUMNS) + " |")
    print("|---|" + "---|" * len(COLUMNS))
    for ts in SAMPLING_S:
        cells = []
        for _, path, nominal, data, all_fd in COLUMNS:
            traffic, loop = ecu_traffic(mappings[path], ts, nominal, data, all_fd)
            mark = "fits" if traffic <= DEFAULT_LOAD_LIMIT else ("OVERLOAD" if traffic > 1 else "over 70%")
            cells.append(f"{traffic:.0%} ({loop:.0%}) {mark}")
        print(f"| {ts * 1e3:g} ms | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
