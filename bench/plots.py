"""The run folder's PNG plots, drawn from :class:`bench.plot_data.PlotData` (bounded series).

matplotlib is imported here only, without pyplot (its figure manager and GUI backends are not
needed to write a file): a :class:`matplotlib.figure.Figure` on the Agg canvas. One figure serves
every shift (its lines get each shift's data), and a curve longer than :data:`MAX_POINTS` is
drawn through its min/max envelope, so a plot costs the same whatever the run's length.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.plot_data import BEFORE_S, PlotData, plot_span

MM, MPA = 1e3, 1e-6
MAX_POINTS = 2000  #: points per curve beyond which it is drawn through its envelope
DPI = 90
PNG = {"compress_level": 1}  #: zlib level of the PNGs (the default 6 costs a third of a plot's time)

#: (axis, quantity, scale, label, drawn as steps, alpha)
CURVES = ((0, "true_position", MM, "x", False, 1.0), (0, "position_ref", MM, "x* (ECU)", True, 1.0),
          (1, "true_chamber_pressure", MPA, "p2", False, 1.0), (1, "line_pressure", MPA, "p1", False, 0.6),
          (1, "pressure_ref", MPA, "p2* (ECU)", True, 1.0), (2, "true_coil_current", 1.0, "i", False, 1.0))
REFERENCES = {"position_ref", "pressure_ref"}


def decimate(t: np.ndarray, y: np.ndarray, points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) with at most about ``points`` points: each of points/2 slices by its min and max, in time order."""
    if t.size <= points:
        return t, y
    n = points // 2
    edges = np.linspace(0, t.size, n + 1).astype(int)
    i_lo = edges[:-1] + np.array([np.argmin(y[a:b]) for a, b in zip(edges[:-1], edges[1:])])
    i_hi = edges[:-1] + np.array([np.argmax(y[a:b]) for a, b in zip(edges[:-1], edges[1:])])
    first = i_lo <= i_hi
    idx = np.column_stack((np.where(first, i_lo, i_hi), np.where(first, i_hi, i_lo))).ravel()
    return t[idx], y[idx]


def plot_order(path: Path) -> tuple[int, str]:
    """The place of a plot :func:`write_plots` wrote among the others: the shifts in order, then the rest."""
    digits = "".join(c for c in path.stem if c.isdigit())
    return (int(digits), "") if path.stem.startswith("shift") and digits else (1 << 30, path.stem)


def _rms_text(shift: dict) -> str:
    """The shift's rms error in mm as summary.md writes it: n/a when not available, - when not computed."""
    if "rms_error" in shift.get("not_available", {}):
        return "n/a"
    value = shift.get("rms_error")
    return "-" if value is None or value != value else f"{value * MM:.3f}"


def warm_up() -> None:
    """Import matplotlib and draw a small figure (fonts and caches loaded): what a plot worker does first."""
    import io

    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1.0], label="x")
    ax.legend(loc="upper right")
    ax.set_xlabel("time [s]")
    fig.suptitle("warm-up")
    fig.savefig(io.BytesIO(), format="png", dpi=DPI, pil_kwargs=PNG)


def write_plots(run_dir: Path, metrics: dict, data: PlotData | None, part: tuple[int, int] = (0, 1)) -> list[Path]:
    """Position vs reference, pressure vs reference, valve current per shift; tracking error.

    A reference the ECU's catalogue does not carry is not drawn (the legend says so); nothing is
    drawn without any true-position sample.

    Args:
        part: (k, n): draw only the k-th of every n plots (the shifts in order, then the tracking
            error), so that n processes draw a run's plots together; (0, 1) draws them all.
    """
    if data is None or "true_position" not in data.seen:
        return []
    k_part, n_parts = part
    plot_dir = Path(run_dir) / "plots"
    plot_dir.mkdir(exist_ok=True)
    order = [s["index"] for s in metrics["shifts"]]  #: the plots in order: the shifts, then the tracking error
    mine = {index for n, index in enumerate(order) if n % n_parts == k_part}
    paths = _shift_plots(plot_dir, metrics, data, mine) if mine else []
    if "position_ref" in data.seen and len(order) % n_parts == k_part:  # no x*: no tracking error to draw
        paths.append(_tracking_plot(plot_dir, metrics["t_start"], data))
    return paths


def _shift_plots(plot_dir: Path, metrics: dict, data: PlotData, shifts: set[int]) -> list[Path]:
    """One figure, its lines given each shift's data in turn (those in ``shifts``)."""
    from matplotlib.figure import Figure

    absent = set(metrics.get("catalogue", {}).get("absent", []))
    t_log = metrics["t_start"]
    by_index = {s["index"]: s for s in metrics["shifts"]}
    paths = []
    fig = Figure(figsize=(8, 8))
    ax = fig.subplots(3, 1, sharex=True)
    lines = {}
    for k, q, _, label, step, alpha in CURVES:
        if q not in data.seen:
            why = "absent from the catalogue" if q in absent else "no frames"
            ax[k].plot([], [], label=f"{label}: {why}")
            continue
        lines[q] = ax[k].plot([], [], label=label, alpha=alpha, drawstyle="steps-post" if step else "default")[0]
    for a, ylabel in zip(ax, ("position [mm]", "pressure [MPa]", "valve current [A]")):
        a.set_ylabel(ylabel)
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right")
    ax[2].set_xlabel("time [s]")
    for record, curves in data.shifts():
        s = by_index.get(record.index)
        if s is None or record.index not in shifts:
            continue
        t0 = record.t_request - t_log
        for k, q, scale, *_ in CURVES:
            if q in lines:
                t, y = decimate(*curves[q])
                lines[q].set_data(t - t_log, y * scale)
        for a in ax:
            a.relim()
            a.autoscale_view()
        ax[0].set_xlim(t0 - BEFORE_S, t0 + plot_span(record.kind, record.T))
        fig.suptitle(f"shift {s['index'] + 1}: {s['kind']} T = {s['T']:g} s (rms e = {_rms_text(s)} mm)")
        path = plot_dir / f"shift{s['index'] + 1:02d}.png"
        fig.savefig(path, dpi=DPI, pil_kwargs=PNG)
        paths.append(path)
    return paths


def _tracking_plot(plot_dir: Path, t_log: float, data: PlotData) -> Path:
    from matplotlib.figure import Figure

    t, e = data.tracking.series()
    fig = Figure(figsize=(8, 3.5))
    fig.subplots_adjust(bottom=0.16)  # room for the time axis' label
    ax = fig.subplots()
    ax.plot(t - t_log, e * MM, linewidth=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("x - x* [mm]")
    ax.set_title("position tracking error" + (" (min/max envelope)" if data.tracking.width > 1e-3 else ""))
    ax.grid(True, alpha=0.3)
    path = plot_dir / "tracking_error.png"
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG)
    return path
