"""A run's plots drawn in parts by several processes are the plots drawn by one (bench.plots)."""

from __future__ import annotations

import math

from bench.plot_data import PlotData
from bench.plot_worker import serve  # noqa: F401  (the worker's module imports cleanly)
from bench.plots import plot_order, write_plots
from bench.shift_window import ShiftRecord

SHIFTS = ((0.1, "open", 0.1), (0.4, "close", 0.1), (0.7, "full", 0.2))


def _data() -> tuple[PlotData, dict]:
    data = PlotData()
    data.seen = {"true_position", "position_ref", "true_chamber_pressure", "line_pressure", "pressure_ref",
                 "true_coil_current"}
    requests = iter(SHIFTS)
    upcoming = next(requests)
    for n in range(1200):
        t = n * 1e-3
        if upcoming is not None and t >= upcoming[0]:
            index = SHIFTS.index(upcoming)
            data.start_shift(ShiftRecord(index, index + 1, upcoming[1], upcoming[2], t))
            upcoming = next(requests, None)
        x, x_ref = 0.01 * math.sin(3 * t), 0.01 * math.sin(3 * t - 0.01)
        data.add(t, {"true_position": x, "position_ref": x_ref, "true_chamber_pressure": 1e6 * t,
                     "line_pressure": 2e6 * t, "pressure_ref": 1e6 * t, "true_coil_current": 0.1})
        data.error(t, x, x_ref)
    data.finish()
    metrics = {"t_start": 0.0, "shifts": [{"index": k, "kind": kind, "T": T, "rms_error": 1e-4}
                                          for k, (_, kind, T) in enumerate(SHIFTS)]}
    return data, metrics


def test_two_parts_draw_every_plot_once_and_the_same_pixels(tmp_path):
    data, metrics = _data()
    (tmp_path / "one").mkdir()
    (tmp_path / "two").mkdir()
    whole = write_plots(tmp_path / "one", metrics, data)
    parts = [write_plots(tmp_path / "two", metrics, data, part=(k, 2)) for k in range(2)]
    assert [p.name for p in whole] == ["shift01.png", "shift02.png", "shift03.png", "tracking_error.png"]
    assert [[p.name for p in part] for part in parts] == [["shift01.png", "shift03.png"],
                                                          ["shift02.png", "tracking_error.png"]]
    merged = sorted(parts[0] + parts[1], key=plot_order)
    assert [p.name for p in merged] == [p.name for p in whole]
    for one, two in zip(whole, merged):
        assert one.read_bytes() == two.read_bytes(), one.name


def test_plots_are_ordered_by_shift_number_beyond_99():
    names = ["tracking_error.png", "shift100.png", "shift11.png", "shift02.png"]
    from pathlib import Path
    assert [p.name for p in sorted(map(Path, names), key=plot_order)] == ["shift02.png", "shift11.png",
                                                                          "shift100.png", "tracking_error.png"]
