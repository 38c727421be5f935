"""The built-in studies' figures and reports, made from a finished sweep's rows.

Each study writes ``<name>.png`` (laid out like the paper's figure where there is one) and
``report.md`` (the study's table, the failed points and their reasons) beside ``<name>.csv``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bench.sweep.point import REASON, run_point
from bench.sweep.spec import CASE, DEFAULTS, SweepSpec
from bench.sweep.store import records
from clutch_physics.nominal import LINE_PRESETS
from hil_common.busload import lowest_bitrate, periods_for_sampling

PAPER_RMS_MM = 0.55  #: docs/model.md 8.3: lf at Ts = 0.2 ms and sr at Ts = 10 ms, T = 0.7 s
PIPELINE_ORDER = ("short-rigid", "long-rigid", "short-flexible", "long-flexible")
STANDARD_BITRATES = (125e3, 250e3, 500e3, 1e6)
PERCENTILES = (5, 25, 50, 75, 95)
MC_COLUMNS = ("rms_mm", "max_mm", "t_open", "t_close", "t_TI", "sat_frac", "i_max")


def make_outputs(spec: SweepSpec, rows: list[dict[str, str]], folder: Path) -> list[Path]:
    """The study's PNG and report (nothing for a plain grid)."""
    if spec.study is None:
        return []
    import matplotlib

    matplotlib.use("Agg")
    return STUDIES[spec.study](spec, records(rows), Path(folder))


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _good(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if r["rms_mm"] is not None]


def _controllers(rows) -> list[str]:
    return sorted({r["controller"] for r in rows}, key=lambda c: (c != "paper", c))


def _pipelines(rows) -> list[str]:
    present = {r["pipeline"] for r in rows}
    return [p for p in PIPELINE_ORDER if p in present] + sorted(present - set(PIPELINE_ORDER))


def _style(controller: str, controllers: list[str], colour: int | None = None) -> dict:
    """One line style per controller (solid for the first, the paper's); ``colour`` picks C0, C1..."""
    style = {"linestyle": ("-", "--", ":", "-.")[controllers.index(controller) % 4]}
    if colour is not None:
        style["color"] = f"C{colour % 10}"
    return style


def _scale(ax, controllers: list[str]) -> None:
    """Several controllers span decades of rms: a log axis keeps each readable, the legend below it."""
    if len(controllers) > 1:
        ax.set_yscale("log")
        ax.legend(fontsize=7, ncol=len(controllers), loc="upper center", bbox_to_anchor=(0.5, -0.14))
    else:
        ax.legend(fontsize=8)


def _label(pipeline: str, controller: str, controllers: list[str]) -> str:
    return pipeline if len(controllers) == 1 else f"{pipeline} ({controller})"


def _curve(rows, x: str, ok_only: bool = False, **match) -> tuple[np.ndarray, np.ndarray]:
    """(x, rms) of the points matching, sorted by x; ``ok_only`` keeps only points without a failure."""
    pts = sorted((r[x], r["rms_mm"]) for r in _good(rows)
                 if all(r[k] == v for k, v in match.items()) and not (ok_only and r[REASON]))
    return np.array([p[0] for p in pts]), np.array([p[1] for p in pts])


def _failures_md(rows) -> list[str]:
    failed = [r for r in rows if r[REASON]]
    if not failed:
        return ["All points ran without failure."]
    lines = [f"{len(failed)} of {len(rows)} points failed (they are rows of the CSV with their reason):", ""]
    for r in failed[:20]:
        line = ", ".join(f"{k} = {_cell(r[k])}" for k in ("pipeline", "l", "beta_e", "Ts", "T", "ps", "controller"))
        lines.append(f"- {line}: {r[REASON]}")
    if len(failed) > 20:
        lines.append(f"- ... and {len(failed) - 20} more")
    return lines


def _cell(v) -> str:
    return "-" if v is None else (f"{v:g}" if isinstance(v, float) else str(v))


def _write_report(folder: Path, spec: SweepSpec, body: list[str], rows) -> Path:
    lines = [f"# Sweep {spec.name}", "", spec.description, "", f"{len(rows)} points; CSV: `{spec.name}.csv`.", ""]
    path = folder / "report.md"
    path.write_text("\n".join(lines + body + ["", "## Failed points", ""] + _failures_md(rows)) + "\n", encoding="utf-8")
    return path


def md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(r) + " |" for r in rows]


def _fmt(v, spec=".3f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


# --------------------------------------------------------------------------- Fig. 7
def fig7(spec: SweepSpec, rows, folder: Path) -> list[Path]:
    plt = _plt()
    controllers = _controllers(rows)
    fig, ax = plt.subplots(figsize=(6.4, 4.8 if len(controllers) == 1 else 6.2))
    for c in controllers:
        for j, p in enumerate(_pipelines(rows)):
            T, rms = _curve(rows, "T", pipeline=p, controller=c)
            ax.plot(T, rms, marker="o", ms=4, label=_label(p, c, controllers), **_style(c, controllers, j))
    ax.plot([0.7], [PAPER_RMS_MM], "k*", ms=14, label="paper: 0.55 mm (long-flexible, T = 0.7 s)")
    Ts = sorted({r["Ts"] for r in rows})
    ax.set(xlabel="gear-shift time T [s]", ylabel="rms tracking error [mm]",
           title=f"rms error against shift time (Ts = {', '.join(f'{t * 1e3:g}' for t in Ts)} ms)"
                 + ("" if len(controllers) == 1 else "; " + ", ".join(
                     f"{c} {_style(c, controllers)['linestyle']}" for c in controllers)))
    ax.grid(True, alpha=0.3)
    _scale(ax, controllers)
    png = folder / f"{spec.name}.png"
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    Ts_all = sorted({r["T"] for r in rows})
    table = [[f"{T:g}"] + [_fmt(_lookup(rows, T=T, pipeline=p, controller=c))
                           for c in controllers for p in _pipelines(rows)] for T in Ts_all]
    header = ["T [s]"] + [_label(p, c, controllers) for c in controllers for p in _pipelines(rows)]
    body = ["## rms tracking error [mm]", "", *md_table(header, table), "", f"![{spec.name}]({png.name})"]
    return [png, _write_report(folder, spec, body, rows)]


def _lookup(rows, column: str = "rms_mm", **match):
    for r in rows:
        if all(r[k] == v for k, v in match.items()):
            return r[column]
    return None


# --------------------------------------------------------------------------- Fig. 8
def fig8(spec: SweepSpec, rows, folder: Path) -> list[Path]:
    plt = _plt()
    controllers = _controllers(rows)
    pipes = _pipelines(rows)
    fig, axes = plt.subplots(1, len(pipes), figsize=(5.2 * len(pipes), 4.4 if len(controllers) == 1 else 5.6),
                             sharey=True, squeeze=False)
    marks = {"long-flexible": 0.2, "short-rigid": 10.0}
    for ax, p in zip(axes[0], pipes):
        for c in controllers:
            for j, T in enumerate(sorted({r["T"] for r in rows})):
                Ts, rms = _curve(rows, "Ts", pipeline=p, controller=c, T=T)
                label = f"T = {T:g} s" + ("" if len(controllers) == 1 else f" ({c})")
                ax.plot(Ts * 1e3, rms, marker="o", ms=4, label=label, **_style(c, controllers, j))
        if p in marks:
            ax.plot([marks[p]], [PAPER_RMS_MM], "k*", ms=14, label="paper: 0.55 mm at T = 0.7 s")
        ax.set(title=p, xlabel="sampling time Ts [ms]")
        ax.grid(True, alpha=0.3)
        _scale(ax, controllers)
    axes[0][0].set_ylabel("rms tracking error [mm]")
    png = folder / f"{spec.name}.png"
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    body = []
    for p in pipes:
        Ts_all = sorted({r["Ts"] for r in rows if r["pipeline"] == p})
        T_all = sorted({r["T"] for r in rows})
        header = ["Ts [ms]"] + [f"T = {T:g} s" + ("" if len(controllers) == 1 else f" {c}") for c in controllers
                                for T in T_all]
        table = [[f"{ts * 1e3:g}"] + [_fmt(_lookup(rows, pipeline=p, Ts=ts, T=T, controller=c))
                                      for c in controllers for T in T_all] for ts in Ts_all]
        body += [f"## {p}: rms tracking error [mm]", "", *md_table(header, table), ""]
    body.append(f"![{spec.name}]({png.name})")
    return [png, _write_report(folder, spec, body, rows)]


# --------------------------------------------------------------------------- length
def length(spec: SweepSpec, rows, folder: Path) -> list[Path]:
    plt = _plt()
    budget = float(spec.report.get("budget_mm", PAPER_RMS_MM))
    ls = np.array(sorted({r["l"] for r in rows}))
    betas = np.array(sorted({r["beta_e"] for r in rows}))
    outputs = []
    for c in _controllers(rows):
        grids = {col: np.full((betas.size, ls.size), np.nan) for col in ("rms_mm", "t_open", "t_close")}
        for r in rows:
            if r["controller"] != c or r["rms_mm"] is None:
                continue
            j, i = int(np.searchsorted(betas, r["beta_e"])), int(np.searchsorted(ls, r["l"]))
            for col, z in grids.items():
                z[j, i] = np.nan if r[col] is None else r[col]
        fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
        titles = {"rms_mm": "rms tracking error [mm]", "t_open": "opening time [s] (blank: never reached 7.8 mm)",
                  "t_close": "closing time [s]"}
        for ax, (col, z) in zip(axes, grids.items()):
            cs = ax.contourf(ls, betas / 1e6, z, levels=14, cmap="viridis")
            fig.colorbar(cs, ax=ax)
            if np.nanmin(grids["rms_mm"]) < budget < np.nanmax(grids["rms_mm"]):
                b = ax.contour(ls, betas / 1e6, grids["rms_mm"], levels=[budget], colors="red", linewidths=2.5)
                ax.clabel(b, fmt={budget: f"budget {budget:g} mm"}, fontsize=8)
            for name in PIPELINE_ORDER:
                l0, b0 = LINE_PRESETS[name]
                ax.plot(l0, b0 / 1e6, "wo", mec="k", clip_on=False, zorder=5)
                ax.annotate(name, (l0, b0 / 1e6), textcoords="offset points", xytext=(5, -10 if b0 > 300e6 else 5),
                            fontsize=7, color="w", zorder=5)
            ax.set(xlabel="pipeline length l [m]", ylabel="equivalent bulk modulus beta_e [MPa]", yscale="log",
                   title=titles[col])
        Ts, T = sorted({r["Ts"] for r in rows}), sorted({r["T"] for r in rows})
        fig.suptitle(f"{c} controller, Ts = {Ts[0] * 1e3:g} ms, T = {T[0]:g} s; red: rms budget {budget:g} mm")
        suffix = "" if c == "paper" else f"-{c}"
        png = folder / f"{spec.name}{suffix}.png"
        fig.tight_layout()
        fig.savefig(png, dpi=110)
        plt.close(fig)
        outputs.append(png)
    body = [f"Budget: {budget:g} mm rms. Rows: equivalent bulk modulus [MPa]; columns: length [m]; "
            "cells: rms [mm] (* meets the budget).", ""]
    for c in _controllers(rows):
        header = ["beta_e \\ l"] + [f"{v:g}" for v in ls]
        table = []
        for b in betas:
            cells = []
            for v in ls:
                rms = _lookup(rows, l=v, beta_e=b, controller=c)
                cells.append("-" if rms is None else f"{rms:.3f}" + ("*" if rms <= budget else ""))
            table.append([f"{b / 1e6:.0f}"] + cells)
        body += [f"## {c}", "", *md_table(header, table), ""]
    body += [f"![{p.name}]({p.name})" for p in outputs]
    return outputs + [_write_report(folder, spec, body, rows)]


# --------------------------------------------------------------------------- trade-off
def crossing_below(xs: np.ndarray, ys: np.ndarray, budget: float) -> float | None:
    """The smallest x from which y stays within budget (ys falling with xs), interpolated."""
    ok = ys <= budget
    if not ok.any():
        return None
    j = len(ok) - 1
    while j > 0 and ok[j - 1]:
        j -= 1
    if j == 0:
        return float(xs[0])
    x0, x1, y0, y1 = xs[j - 1], xs[j], ys[j - 1], ys[j]
    return float(x0 + (y0 - budget) * (x1 - x0) / (y0 - y1))


def last_within(xs: np.ndarray, ys: np.ndarray, budget: float) -> tuple[float | None, float | None]:
    """(largest tested x before the first violation, interpolated crossing) for ys growing with xs."""
    ok = ys <= budget
    if not ok.size or not ok[0]:
        return None, None
    j = int(np.argmin(ok)) if not ok.all() else len(ok)
    if j == len(ok):
        return float(xs[-1]), None
    x0, x1, y0, y1 = xs[j - 1], xs[j], ys[j - 1], ys[j]
    return float(xs[j - 1]), float(x0 + (budget - y0) * (x1 - x0) / (y1 - y0))


def _bitrates(Ts: float, max_load: float) -> tuple[float, float]:
    loop = lowest_bitrate({"SENSOR_FRAME": Ts, "VALVE_COMMAND": Ts}, max_load)
    return loop, lowest_bitrate(periods_for_sampling(Ts), max_load)


def _standard(rate: float) -> str:
    for r in STANDARD_BITRATES:
        if r >= rate:
            return f"{r / 1e3:g} kbit/s"
    return "above 1 Mbit/s: CAN FD"


def tradeoff(spec: SweepSpec, rows, folder: Path) -> list[Path]:
    plt = _plt()
    budget = float(spec.report.get("budget_mm", PAPER_RMS_MM))
    max_load = float(spec.report.get("max_bus_load", 1.0))
    shift_times = [float(t) for t in spec.report.get("shift_times", [0.7])]
    ts_fast = min(r["Ts"] for r in rows)
    controllers = _controllers(rows)
    fig, (ax_t, ax_s) = plt.subplots(1, 2, figsize=(12, 4.6))
    table = []
    for c in controllers:
        for p in _pipelines(rows):
            T, rms = _curve(rows, "T", ok_only=True, pipeline=p, controller=c, Ts=ts_fast)
            t_min = crossing_below(T, rms, budget) if T.size else None
            ax_t.plot(T, rms, marker="o", ms=3, label=_label(p, c, controllers), **_style(c, controllers))
            for T_shift in shift_times:
                Ts, rms_s = _curve(rows, "Ts", ok_only=True, pipeline=p, controller=c, T=T_shift)
                ts_ok, ts_cross = last_within(Ts, rms_s, budget) if Ts.size > 1 else (None, None)
                if T_shift == shift_times[0]:
                    ax_s.plot(Ts * 1e3, rms_s, marker="o", ms=3, label=_label(p, c, controllers),
                              **_style(c, controllers))
                loop, whole = _bitrates(ts_ok, max_load) if ts_ok else (None, None)
                table.append([p, c, _tmin_text(t_min, T), f"{T_shift:g}",
                              "not met at the fastest Ts" if ts_ok is None else f"{ts_ok * 1e3:g}",
                              "-" if ts_cross is None else f"{ts_cross * 1e3:.2f}",
                              "-" if loop is None else f"{loop / 1e3:.0f} kbit/s ({_standard(loop)})",
                              "-" if whole is None else f"{whole / 1e3:.0f} kbit/s ({_standard(whole)})"])
    for ax in (ax_t, ax_s):
        ax.axhline(budget, color="red", lw=2, label=f"budget {budget:g} mm")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    ax_t.set(xlabel="gear-shift time T [s]", ylabel="rms tracking error [mm]", title=f"Ts = {ts_fast * 1e3:g} ms")
    ax_s.set(xlabel="sampling time Ts [ms]", title=f"T = {shift_times[0]:g} s")
    png = folder / f"{spec.name}.png"
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    header = ["pipeline", "controller", f"shortest T [s] at Ts = {ts_fast * 1e3:g} ms", "T [s]",
              "longest tested Ts [ms] within budget", "interpolated Ts limit [ms]",
              "lowest bitrate, SENSOR_FRAME + VALVE_COMMAND", "lowest bitrate, whole DBC (truth frames at 1 ms)"]
    body = [f"Budget: {budget:g} mm rms over [t0, t0 + T]; a failed point (see below) never meets it. "
            "Bitrates: the bus-load figure with worst-case bit "
            f"stuffing (classic CAN, 11-bit ids) at a load of at most {max_load:.0%}; the standard rate is the "
            "lowest of 125/250/500/1000 kbit/s that carries it.", "", *md_table(header, table), "",
            f"![{spec.name}]({png.name})"]
    return [png, _write_report(folder, spec, body, rows)]


def _tmin_text(t_min: float | None, T: np.ndarray) -> str:
    if t_min is None:
        return f"> {T.max():g} (not met)" if T.size else "-"
    return f"<= {t_min:g}" if t_min == T.min() else f"{t_min:.3f}"


# --------------------------------------------------------------------------- Monte Carlo
def montecarlo(spec: SweepSpec, rows, folder: Path) -> list[Path]:
    plt = _plt()
    nominal = run_point({**DEFAULTS, **spec.fixed, **{k: v[0] for k, v in spec.grids[0].items()}})
    good = _good(rows)
    table = []
    for col in MC_COLUMNS:
        vals = np.array([r[col] for r in good if r[col] is not None], dtype=float)
        if not vals.size:
            continue
        pct = np.percentile(vals, PERCENTILES)
        table.append([col, str(vals.size), _fmt(nominal[col], ".4g"), *[f"{v:.4g}" for v in pct],
                      f"{vals.max():.4g}", f"{vals.mean():.4g}", f"{vals.std():.3g}"])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for ax, col, unit in zip(axes, ("rms_mm", "t_open", "t_close"), ("mm", "s", "s")):
        vals = np.array([r[col] for r in good if r[col] is not None], dtype=float)
        ax.hist(vals, bins=40, color="tab:blue", alpha=0.8)
        if nominal[col] is not None:
            ax.axvline(nominal[col], color="k", lw=2, label=f"nominal {nominal[col]:.4g} {unit}")
        ax.set(xlabel=f"{col} [{unit}]", ylabel="runs")
        ax.legend(fontsize=8)
    rnd = spec.random
    varied = ", ".join(f"{k} {d.describe()}" for k, d in sorted(rnd.vary.items()))
    fig.suptitle(f"{len(rows)} runs, seed {rnd.seed}: {varied}", fontsize=8, wrap=True)
    png = folder / f"{spec.name}.png"
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    dist = [f"- `{k}`: {d.describe()}" for k, d in sorted(rnd.vary.items())]
    header = ["figure", "runs with it", "nominal"] + [f"p{p}" for p in PERCENTILES] + ["max", "mean", "std"]
    body = [f"Runs: {rnd.runs} per configuration, seed {rnd.seed} (the same seed gives the same draws).",
            "Fixed: " + ", ".join(f"{k} = {v}" for k, v in spec.fixed.items()), "", "Distributions:", *dist, "",
            f"Percentiles over the {len(good)} runs with figures (a time is missing where its threshold of "
            "docs/model.md 8.2 was never crossed):", "", *md_table(header, table), "",
            f"![{spec.name}]({png.name})"]
    return [png, _write_report(folder, spec, body, rows)]


# --------------------------------------------------------------------------- robustness
def robustness_table(rows, controller: str, cases: list[str]) -> tuple[list[str], list[list[str]]]:
    """One controller's table: a line per case, rms / max [mm] and saturated fraction per
    (pipeline, Ts), then the worst line; a failed point's cell ends with its reason in brackets."""
    mine = [r for r in rows if r["controller"] == controller]
    columns = list(dict.fromkeys((r["pipeline"], r["Ts"]) for r in mine))
    header = ["case"] + [f"{p}, Ts {ts * 1e3:g} ms: rms / max [mm], sat" for p, ts in columns]
    table = []
    for case in cases:
        cells = []
        for p, ts in columns:
            r = _case_row(mine, case, p, ts)
            cells.append("-" if r is None else _robust_cell(r))
        table.append([case] + cells)
    worst = []
    for p, ts in columns:
        good = [r for r in _good(mine) if r["pipeline"] == p and r["Ts"] == ts]
        worst.append("-" if not good else f"**{max(r['rms_mm'] for r in good):.3f} / "
                                          f"{max(r['max_mm'] for r in good):.3f}**, "
                                          f"{max(r['sat_frac'] for r in good):.3f}")
    return header, table + [["worst"] + worst]


def _case_row(rows, case: str, pipeline: str, Ts: float):
    """The row of a case (its name compared as text: a CSV cell "10" reads back as a number)."""
    return next((r for r in rows if _case_name(r[CASE]) == case and r["pipeline"] == pipeline and r["Ts"] == Ts), None)


def _case_name(cell) -> str:
    return f"{cell:g}" if isinstance(cell, float) else str(cell)


def _robust_cell(r) -> str:
    if r["rms_mm"] is None:
        return f"failed ({r[REASON].split(':')[0]})"
    cell = f"{r['rms_mm']:.3f} / {r['max_mm']:.3f}, {r['sat_frac']:.3f}"
    return cell + (f" ({r[REASON].split(':')[0]})" if r[REASON] else "")


def robustness(spec: SweepSpec, rows, folder: Path) -> list[Path]:
    import matplotlib.ticker

    plt = _plt()
    controllers = _controllers(rows)
    cases = [name for name, _ in spec.cases] or sorted({_case_name(r[CASE]) for r in rows})
    columns = list(dict.fromkeys((r["pipeline"], r["Ts"]) for r in rows))
    outputs, body = [], ["The plant differs from the ECU's design model (which stays nominal) as each case says; "
                         f"T = {', '.join(f'{t:g}' for t in sorted({r['T'] for r in rows}))} s. Cells: rms / max "
                         "|x - x*| [mm] over [t0, t0 + T], saturated fraction of the control samples.", ""]
    for c in controllers:
        header, table = robustness_table(rows, c, cases)
        body += [f"## {c}", "", *md_table(header, table), ""]
        path = folder / f"{spec.name}-{c}.csv"
        path.write_text("\n".join(",".join(f'"{cell}"' if "," in cell else cell for cell in line)
                                  for line in [header] + table) + "\n", encoding="utf-8")
        outputs.append(path)
    fig, axes = plt.subplots(1, len(columns), figsize=(6.5 * len(columns), 0.32 * len(cases) + 1.6),
                             sharey=True, sharex=True, squeeze=False)
    y = np.arange(len(cases))
    height = 0.8 / max(len(controllers), 1)
    for ax, (p, ts) in zip(axes[0], columns):
        for j, c in enumerate(controllers):
            mine = [r for r in rows if r["controller"] == c]
            vals = [(_case_row(mine, case, p, ts) or {}).get("rms_mm") for case in cases]
            ax.barh(y + j * height, [np.nan if v is None else v for v in vals], height, label=c, color=f"C{j}")
        ax.set(title=f"{p}, Ts = {ts * 1e3:g} ms", xlabel="rms tracking error [mm]", xscale="log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # decades only
        ax.grid(True, axis="x", alpha=0.3)
        ax.legend(fontsize=8)
    rms = [r["rms_mm"] for r in _good(rows) if r["rms_mm"] > 0]
    if rms:
        axes[0][0].set_xlim(min(rms) / 1.5, max(rms) * 1.5)
    axes[0][0].set_yticks(y + 0.4 - height / 2, cases, fontsize=8)
    axes[0][0].invert_yaxis()
    png = folder / f"{spec.name}.png"
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    body.append(f"![{spec.name}]({png.name})")
    return [png, *outputs, _write_report(folder, spec, body, rows)]


STUDIES: dict[str, Callable[[SweepSpec, list, Path], list[Path]]] = {
    "fig7": fig7, "fig8": fig8, "length": length, "tradeoff": tradeoff, "montecarlo": montecarlo,
    "robustness": robustness}
