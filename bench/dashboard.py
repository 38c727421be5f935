"""Progress display of a run: the rich live dashboard on a terminal, plain lines otherwise.

The dashboard is split the way cantools' monitor is: :func:`collect` copies what the bench
exposes (``BenchNode.snapshot()``, ``monitor_snapshots()``, the realtime loop's per-node figures)
into a :class:`DashboardData`, and :func:`render` is a pure function of that copy, so tests render
it into a capture console without a thread or a terminal. :class:`LiveDashboard` is called with
``update(orchestrator)`` from the thread that owns the run (lockstep: between ticks; realtime: in
the loop's slack, as one of its measured housekeeping tasks), at most ``refresh_hz`` times a
second. On a real terminal the copy goes to a renderer process (:mod:`bench.dashboard_process`),
so the run's thread pays for the copy and a non-blocking send, never for the drawing; elsewhere (a
capture console) it draws in the run's thread.

"So far" figures are partial: per shift, the rms and max of x - x* over the live trace points
seen up to now (1 kHz samples of PLANT_TRUTH_1 with the held ECU_STATUS x*), compared with
the shift's thresholds; timeouts and E2E errors are the bench monitors' running counts. The
verdict of record is computed from the bus log at the end (``print_summary``).
"""

from __future__ import annotations

import bisect
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, field

from rich import box
from rich.console import Console, Group, RenderableType
from rich.table import Table
from rich.text import Text

from bench.report import SUMMARY_HEADER, summary_rows

MM, MPA = 1e3, 1e-6
BRAILLE_BASE = 0x2800
#: braille dot bit of (column 0/1, row 0..3) within one cell
_DOTS = ((0x01, 0x02, 0x04, 0x40), (0x08, 0x10, 0x20, 0x80))
_ECU_STATES = {0: "INIT", 1: "ENGAGED", 2: "OPENING", 3: "OPEN", 4: "CLOSING", 5: "FAULT"}
_ECU_FAULTS = {0: "NONE", 1: "SENSOR_TIMEOUT", 2: "SENSOR_E2E", 3: "SUPPLY_LOW", 4: "BAD_REQUEST"}
_DRIVER = {0: "off (command)", 1: "on", 2: "off (timeout)"}
TRACE_KEYS = ("t", "x", "x_ref", "p2", "p2_ref")
_DURATION_FRACTION = {"full": 1.0, "open": 0.45, "close": 0.55}  # bench.scenario.DURATION_FRACTION


# -- partial figures ---------------------------------------------------------------------
@dataclass
class ShiftSoFar:
    """Running x - x* figures of one shift over the trace points seen so far."""

    n: int = 0
    sum_sq: float = 0.0
    max_abs: float = 0.0

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_sq / self.n) if self.n else 0.0


class RunningFigures:
    """Accumulates per-shift errors from successive trace copies (each point counted once)."""

    def __init__(self, shifts, duration: float | None = None, points: int = 240):
        self.shifts = tuple(shifts)
        self.per_shift = [ShiftSoFar() for _ in self.shifts]
        self._windows = [(s.t_request, s.t_request + _DURATION_FRACTION[s.command] * s.T) for s in self.shifts]
        self.last_t = -math.inf
        #: the whole run, decimated to about ``points`` samples (the live trace keeps only 0.4 s)
        self.history: dict[str, list[float]] = {k: [] for k in TRACE_KEYS}
        self._history_dt = (duration / points) if duration else 0.0
        self._next_history_t = -math.inf

    def ingest(self, trace: dict) -> None:
        ts = trace.get("t", [])
        xs, x_refs = trace.get("x"), trace.get("x_ref")
        for k in range(bisect.bisect_right(ts, self.last_t), len(ts)):  # the points not seen (times ascend)
            t = ts[k]
            if t <= self.last_t:
                continue
            self.last_t = t
            if t >= self._next_history_t:
                for key in TRACE_KEYS:
                    self.history[key].append(trace[key][k])
                self._next_history_t = t + self._history_dt
            j = self._shift_at(t)
            if j is None:
                continue
            e = abs(xs[k] - x_refs[k])
            s = self.per_shift[j]
            s.n += 1
            s.sum_sq += e * e
            s.max_abs = max(s.max_abs, e)

    def _shift_at(self, t: float) -> int | None:
        for j, (start, end) in enumerate(self._windows):
            if start <= t <= end:
                return j
        return None

    def copy(self) -> list[ShiftSoFar]:
        return [ShiftSoFar(s.n, s.sum_sq, s.max_abs) for s in self.per_shift]


# -- data --------------------------------------------------------------------------------
@dataclass(frozen=True)
class DashboardData:
    """Everything one frame of the run dashboard shows (a copy: rendering reads nothing else)."""

    scenario: str
    clock: str
    duration: float
    view: object  #: bench.bench_node.LiveView
    monitors: dict  #: name -> hil_common.monitor.MonitorSnapshot
    shifts: tuple  #: bench.scenario.ShiftStep
    so_far: list = field(default_factory=list)  #: ShiftSoFar per shift
    frame_bits: dict = field(default_factory=dict)  #: name -> worst-case bits per frame
    bitrate: int = 1_000_000
    realtime: dict = field(default_factory=dict)  #: runner name -> RealtimeStats-like (steps, overruns, ...)
    bus: str = ""
    history: dict = field(default_factory=dict)  #: whole-run decimated trace (RunningFigures.history)


def frame_bits(codec) -> dict[str, int]:
    """Worst-case bits of every contract message (bit stuffing included)."""
    from hil_common.busload import frame_bits_worst_case

    return {m.name: frame_bits_worst_case(m.length, m.is_extended_frame) for m in codec.db.messages}


def collect(orchestrator, running: RunningFigures | None = None, bits: dict | None = None,
            bitrate: int | None = None, view=None) -> DashboardData | None:
    """Copy what the dashboard shows from a running orchestrator (None before the bench exists);
    ``view``: the bench's view copied already (and taken by ``running``), else copied here."""
    bench = orchestrator.bench
    if bench is None:
        return None
    from hil_common.contract import bitrate as dbc_bitrate

    if view is None:
        view = bench.snapshot()
        if running is not None:
            running.ingest(view.trace)
    realtime = orchestrator.realtime_live()
    desc = orchestrator.settings.describe()
    return DashboardData(
        scenario=orchestrator.scenario.name, clock=orchestrator.clock, duration=orchestrator.scenario.duration,
        view=view, monitors=bench.monitor_snapshots(), shifts=tuple(orchestrator.scenario.shifts),
        so_far=running.copy() if running is not None else [],
        frame_bits=bits if bits is not None else frame_bits(orchestrator.codec),
        bitrate=bitrate or dbc_bitrate(orchestrator.codec.db), realtime=realtime,
        bus=f"{desc.get('interface', '?')}:{desc.get('channel', '')}",
        history={k: list(v) for k, v in running.history.items()} if running is not None else {})


# -- drawing -----------------------------------------------------------------------------
def braille_plot(series: list[tuple[list[float], list[float], str]], width: int, height: int,
                 t_range: tuple[float, float], y_range: tuple[float, float]) -> list[Text]:
    """Lines of a braille plot of ``(t, y, style)`` series; later series draw over earlier ones."""
    cols, rows = 2 * width, 4 * height
    cells = [[0] * width for _ in range(height)]
    styles = [[""] * width for _ in range(height)]
    t0, t1 = t_range
    y0, y1 = y_range
    span_t, span_y = (t1 - t0) or 1.0, (y1 - y0) or 1.0
    def dot(c: int, r: int, style: str) -> None:
        cells[r // 4][c // 2] |= _DOTS[c % 2][r % 4]
        styles[r // 4][c // 2] = style

    for ts, ys, style in series:
        last = None  #: (column, row) of the previous sample drawn
        for t, y in zip(ts, ys):
            c = int((t - t0) / span_t * (cols - 1) + 0.5)
            r = min(max(int((y1 - y) / span_y * (rows - 1) + 0.5), 0), rows - 1)
            if not (0 <= c < cols):
                last = None
                continue
            if last is None or c < last[0]:
                dot(c, r, style)
            else:  # join to the previous sample: interpolate across columns, then a vertical stroke
                c0, r0 = last
                for cc in range(c0 + 1, c):
                    dot(cc, round(r0 + (r - r0) * (cc - c0) / (c - c0)), style)
                prev = r0 if c == c0 else round(r0 + (r - r0) * (c - 1 - c0) / (c - c0))
                for rr in range(min(r, prev), max(r, prev) + 1):
                    dot(c, rr, style)
            last = (c, r)
    lines = []
    for row, srow in zip(cells, styles):
        text = Text()
        for bits, style in zip(row, srow):
            text.append(chr(BRAILLE_BASE + bits) if bits else " ", style=style or None)
        lines.append(text)
    return lines


def _plot_block(title: str, legend: list[tuple[str, float, str]], series, width: int, height: int,
                t_range, y_range, unit_scale: float, unit: str) -> list[Text]:
    """A titled plot: y labels on the left, current values on the right."""
    plot_w = width - 5 - 1 - 16
    lines = [Text(title, style="bold")]
    plot = braille_plot(series, plot_w, height, t_range, y_range)
    for k, line in enumerate(plot):
        label = f"{y_range[1] * unit_scale:4.1f}" if k == 0 else (f"{y_range[0] * unit_scale:4.1f}" if k == height - 1 else "")
        row = Text(f"{label:>4}│", style="dim")
        row.append_text(line)
        if k < len(legend):
            name, value, style = legend[k]
            row.append(f" {name:<3}{value * unit_scale:7.3f} {unit}", style=style)
        lines.append(row)
    return lines


def _fmt_ms(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.3f}"


def messages_table(monitors: dict, title: str | None = None) -> Table:
    """Per periodic message: rate, expected rate, cycle-time jitter, E2E errors, timeouts."""
    table = Table(box=box.SIMPLE_HEAD, padding=0, show_edge=False, pad_edge=False, title=title,
                  title_justify="left", title_style="bold")
    for name, justify in (("message", "left"), ("rate Hz", "right"), ("exp Hz", "right"),
                          ("jitter ms", "right"), ("max ms", "right"), ("E2E err", "right"), ("timeouts", "right")):
        table.add_column(name, justify=justify, no_wrap=True)
    for name, m in sorted(monitors.items()):
        if m.period_s is None:
            continue  # event messages (requests, lockstep acks) have no rate to judge
        e2e = "-" if m.e2e is None else str(m.e2e.errors)
        table.add_row(name, f"{m.rate_hz:.1f}", f"{1.0 / m.period_s:.0f}", _fmt_ms(m.cycle_std_s if m.frames > 2 else None),
                      _fmt_ms(m.cycle_max_s if m.frames > 1 else None), e2e,
                      Text(str(m.timeouts) + (" now" if m.timed_out else ""), style="red" if m.timeouts else ""))
    return table


def realtime_table(nodes: dict, title: str | None = None) -> Table:
    """Per node on the realtime loop: steps, overruns, lateness p50/p99/max and compute p99 so far."""
    table = Table(box=None, padding=(0, 1, 0, 0), show_edge=False, pad_edge=False, title=title,
                  title_justify="left", title_style="bold")
    for name, justify in (("node", "left"), ("steps", "right"), ("overruns", "right"), ("late p50 ms", "right"),
                          ("p99 ms", "right"), ("max ms", "right"), ("compute p99 ms", "right")):
        table.add_column(name, justify=justify, no_wrap=True)
    for name, s in nodes.items():
        over = s.get("overruns", 0)
        period = s.get("period_s") or math.inf
        p99 = s.get("lateness_p99_s")
        table.add_row(name, str(s.get("steps", 0)), Text(str(over), style="red" if over else ""),
                      _fmt_ms(s.get("lateness_p50_s")),
                      Text(_fmt_ms(p99), style="red" if p99 is not None and p99 > period else ""),
                      _fmt_ms(s.get("max_lateness_s")), _fmt_ms(s.get("compute_p99_s")))
    return table


def bus_load(monitors: dict, bits: dict, bitrate: int) -> float:
    """Fraction of the bus used by the observed frames (their measured rates, worst-case stuffing)."""
    return sum(m.rate_hz * bits.get(name, 0) for name, m in monitors.items()) / bitrate


def _shift_line(data: DashboardData) -> Text:
    v, shifts = data.view, data.shifts
    k = v.shift_index
    if k < 0 or k >= len(shifts):
        first = shifts[0].t_request if shifts else 0.0
        return Text(f"shift -/{len(shifts)}: waiting (first request at {first:.3f} s)")
    s = shifts[k]
    moving_end = s.t_request + _DURATION_FRACTION[s.command] * s.T
    since = v.t - s.t_request
    if v.t < moving_end:
        stage = f"moving ({since:.2f} of {moving_end - s.t_request:.2f} s)"
    elif v.t < s.t_done:
        stage = f"settling (until {s.t_done:.2f} s)"
    else:
        stage = "dwell" + (f" (next at {shifts[k + 1].t_request:.2f} s)" if k + 1 < len(shifts) else "")
    return Text(f"shift {k + 1}/{len(shifts)}: {s.command} T={s.T:g} s, sent {s.t_request:.3f} s: {stage}")


def _so_far_line(data: DashboardData) -> Text:
    v = data.view
    timeouts = sum(m.timeouts for m in data.monitors.values())
    e2e = sum(m.e2e.errors for m in data.monitors.values() if m.e2e is not None)
    text = Text("so far: ")
    done = sum(1 for s in data.shifts if v.t >= s.t_done)
    text.append(f"{done}/{len(data.shifts)} shifts done  ")
    text.append(f"timeouts {timeouts}  ", style="red" if timeouts else "green")
    text.append(f"E2E err {e2e}", style="red" if e2e else "green")
    k = v.shift_index
    if 0 <= k < len(data.so_far) and data.so_far[k].n:
        f, th = data.so_far[k], data.shifts[k].thresholds
        bad = f.rms > th.get("rms_error", math.inf) or f.max_abs > th.get("max_error", math.inf)
        text.append(f"  x-x* rms {f.rms * MM:.3f} max {f.max_abs * MM:.3f} mm",
                    style="red" if bad else "green")
    return text


def render(data: DashboardData | None, width: int = 80) -> RenderableType:
    """The run dashboard for one snapshot (pure: reads only ``data``)."""
    if data is None:
        return Text("starting the nodes ...")
    v = data.view
    head = Text(f"clutch-bench {data.scenario}", style="bold")
    head.append(f"  {data.clock}  t={v.t:6.3f}/{data.duration:.3f} s  ")
    head.append(f"ECU {_ECU_STATES.get(v.ecu_state, v.ecu_state)}",
                style="red" if v.ecu_state == 5 else "green")
    if v.fault_code:
        head.append(f" fault {_ECU_FAULTS.get(v.fault_code, v.fault_code)}", style="bold red")
    load = bus_load(data.monitors, data.frame_bits, data.bitrate)
    info = Text(f"bus {data.bus}  load {load * 100:.1f} % of {data.bitrate / 1e3:g} kbit/s (worst case)")
    if data.clock == "realtime" and not data.realtime:
        info.append("  realtime loop: not started")
    tr = data.history if data.history.get("t") else data.view.trace
    ts = tr.get("t", [])
    if data.history.get("t"):
        t_range = (0.0, data.duration)
        window = f"whole run, {data.duration:.2f} s"
    else:
        t_range = (ts[0], max(ts[-1], ts[0] + 1e-3)) if ts else (0.0, 1.0)
        window = f"last {t_range[1] - t_range[0]:.2f} s" if ts else "no data yet"
    x_hi = max([8.5e-3, *tr.get("x", []), *tr.get("x_ref", [])])
    p_hi = max([1e6, *tr.get("p2", []), *tr.get("p2_ref", [])]) * 1.05
    pos = _plot_block(f"position [mm] ({window})", [("x", v.x, "cyan"), ("x*", v.x_ref, "yellow")],
                      [(ts, tr.get("x_ref", []), "yellow"), (ts, tr.get("x", []), "cyan")], width, 3,
                      t_range, (0.0, x_hi), MM, "mm")
    pres = _plot_block("chamber pressure [MPa]", [("p2", v.p2, "cyan"), ("p2*", v.p2_ref, "yellow")],
                       [(ts, tr.get("p2_ref", []), "yellow"), (ts, tr.get("p2", []), "cyan")], width, 2,
                       t_range, (0.0, p_hi), MPA, "MPa")
    loop = [realtime_table(data.realtime)] if data.clock == "realtime" and data.realtime else []
    return Group(head, _shift_line(data), _so_far_line(data), info, *pos, *pres, *loop, messages_table(data.monitors))


# -- run display -------------------------------------------------------------------------
LATE_REFRESHES = 4  #: a realtime snapshot this many refresh periods late is made without waiting for slack
#: a realtime snapshot's pieces, each in the loop's slack: the bench's view (and the so-far figures from
#: it), the rest of the copy, its pickle for the renderer process, the hand-over
PIECES = 4


class LiveDashboard:
    """``rich.live.Live`` fed from ``update(orchestrator)``; the summary table at the end.

    Args:
        scenario: the run's scenario.
        settings: the run's bus (unused; the same signature as :class:`PlainProgress`).
        console: where to draw.
        refresh_hz: snapshots per second at most.
        renderer: "process" (draw in :mod:`bench.dashboard_process`), "thread" (draw in the
            caller's thread), or "auto": a process when the console writes to a real terminal.
    """

    def __init__(self, scenario, settings, console: Console | None = None, refresh_hz: float = 8.0,
                 renderer: str = "auto"):
        if renderer not in ("auto", "process", "thread"):
            raise ValueError(f"renderer must be 'auto', 'process' or 'thread', got {renderer!r}")
        self.scenario = scenario
        self.console = console or Console()
        self.refresh_s = 1.0 / refresh_hz
        self.running = RunningFigures(scenario.shifts, scenario.duration)
        self.renderer = renderer if renderer != "auto" else ("process" if _own_terminal(self.console) else "thread")
        self.process = None  #: the bench.dashboard_process.RenderProcess, while the run lasts
        self._bits: dict | None = None
        self._bitrate: int | None = None
        self._last = -math.inf
        self._data: DashboardData | None = None
        self._live = None
        #: a realtime run's snapshot under way: the next piece (see :meth:`update`), what the last ones copied
        self._piece, self._view, self._pending, self._encoded = 0, None, None, None
        self._asked: float | None = None  #: when :meth:`due` was first asked (a realtime run's first snapshot due)

    def __rich__(self) -> RenderableType:
        return render(self._data, self.console.width)

    def __enter__(self):
        if self.renderer == "process":
            from bench.dashboard_process import RendererUnavailable, RenderProcess

            try:
                self.process = RenderProcess(stderr=self.console.stderr)
            except RendererUnavailable as exc:
                logging.getLogger(__name__).warning("%s: drawing in the run's thread instead (a realtime run's "
                                                    "deadlines pay for it)", exc)
                self.renderer = "thread"
            else:
                self.process.redirect_output()
                return self
        from rich.live import Live

        self._live = Live(self, console=self.console, auto_refresh=False, transient=True,
                          vertical_overflow="crop", redirect_stdout=True, redirect_stderr=True)
        original = sys.stderr
        self._live.start(refresh=True)
        # Log handlers hold the stderr of their creation time and would write straight through
        # the live display (leaving torn frames); point them at Live's redirected stderr.
        self._handlers = [(h, h.setStream(sys.stderr)) for h in logging.getLogger().handlers
                          if type(h) is logging.StreamHandler and h.stream in (original, sys.__stderr__)]
        return self

    def __exit__(self, *exc):
        if self.process is not None:
            self.process.close()
            summary = self.process.summary()
            if summary["dropped"]:
                logging.getLogger(__name__).info("dashboard: %d of %d snapshots dropped (the renderer was behind)",
                                                 summary["dropped"], summary["dropped"] + summary["sent"])
        if self._live is not None:
            self._live.stop()
        for handler, stream in getattr(self, "_handlers", []):
            handler.setStream(stream)
        return False

    def update(self, orchestrator) -> None:
        """Copy a snapshot and hand it to the renderer at most ``refresh_hz`` times a second.

        In lockstep every call copies a whole snapshot (the so-far figures see every trace point).
        In a realtime run with a renderer process a call does one piece of the next snapshot
        (:data:`PIECES`), when :meth:`due`. The loop's housekeeping runs a task only in slack that
        fits it; a whole snapshot (0.7-1.3 ms measured) fitted none, so it ran forced every 0.4 s,
        making the nodes' next deadlines late.
        """
        if orchestrator.bench is None:
            return
        if self._bits is None:
            self._bits = frame_bits(orchestrator.codec)
            from hil_common.contract import bitrate

            self._bitrate = bitrate(orchestrator.codec.db)
        if orchestrator.clock == "realtime" and self.in_pieces:
            if self.due():
                self._next_piece(orchestrator)
            return
        data = collect(orchestrator, self.running, self._bits, self._bitrate)
        if time.monotonic() - self._last >= self.refresh_s:
            self._show(data)

    @property
    def in_pieces(self) -> bool:
        """A realtime run's snapshots are copied in pieces: with a renderer process only (drawing in the
        run's thread, the last piece would be the whole draw, milliseconds, which no slack holds)."""
        return self.process is not None

    def due(self) -> bool:
        """A piece of a realtime run's snapshot waits: one is under way, or the next one is due."""
        now = time.monotonic()
        if self._asked is None:
            self._asked = now
        return self._piece > 0 or now - self._last >= self.refresh_s

    def late(self) -> bool:
        """The last snapshot was handed over (or the first one was due) more than
        :data:`LATE_REFRESHES` refresh periods ago: its pieces found no slack."""
        since = self._last if self._last > -math.inf else self._asked
        return since is not None and time.monotonic() - since > LATE_REFRESHES * self.refresh_s

    def _next_piece(self, orchestrator) -> None:
        piece = self._piece
        self._piece = (piece + 1) % PIECES
        if piece == 0:
            self._view = orchestrator.bench.snapshot()
            self.running.ingest(self._view.trace)
        elif piece == 1:
            self._pending = collect(orchestrator, self.running, self._bits, self._bitrate, view=self._view)
            self._view = None
        elif piece == 2:
            self._encoded = self.process.encode("data", self._pending)
        else:
            self._last, self._data, self._pending = time.monotonic(), self._pending, None
            encoded, self._encoded = self._encoded, None
            self.process.send_encoded(encoded)

    def _show(self, data: DashboardData) -> None:
        self._last, self._data = time.monotonic(), data
        if self.process is not None:
            self.process.send("data", data)
        elif self._live is not None:
            self._live.refresh()

    def final(self, result) -> None:
        print_summary(self.console, result)


def _own_terminal(console: Console) -> bool:
    """The console writes to a real terminal (one a renderer process can draw on too)."""
    if not console.is_terminal or console.is_dumb_terminal:
        return False
    try:
        return os.isatty(console.file.fileno())
    except (AttributeError, OSError, ValueError):
        return False


class PlainProgress:
    """One line per second of progress; the summary table at the end."""

    def __init__(self, scenario, settings, console: Console | None = None):
        self.scenario = scenario
        self.console = console or Console()
        self._last = -math.inf

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, orchestrator) -> None:
        now = time.monotonic()
        if now - self._last < 1.0 or orchestrator.bench is None:
            return
        self._last = now
        v = orchestrator.bench.snapshot()
        print(f"t={v.t:7.3f} s  x={v.x * 1e3:6.3f} mm  x*={v.x_ref * 1e3:6.3f} mm  p2={v.p2 * 1e-6:5.2f} MPa  "
              f"{v.phase}", file=self.console.file, flush=True)

    def final(self, result) -> None:
        print_summary(self.console, result)


def _limit(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def summary_table(metrics: dict, passed: bool, verdict: str | None = None) -> Table:
    """The per-shift table, narrow enough for 80 columns (no padding, space separators)."""
    verdict = verdict or ("PASS" if passed else "FAIL")
    table = Table(title=f"{metrics['scenario']}: {verdict}", box=box.SIMPLE_HEAD, padding=0,
                  show_edge=False, pad_edge=False, title_style="bold", title_justify="left")
    for col in SUMMARY_HEADER:
        table.add_column(col, no_wrap=True, justify="left" if col in ("#", "kind", "verdict") else "right")
    for row in summary_rows(metrics):
        table.add_row(*row[:-1], Text(row[-1], style="green" if row[-1] == "PASS" else "bold red"))
    return table


def print_summary(console: Console, result) -> None:
    metrics = result.metrics
    judged = result.status in ("completed", "failed")  # an error or an interrupt is no verdict on the ECU
    console.print(summary_table(metrics, result.passed, None if judged else result.status.upper()))
    for v in metrics["verdicts"]:
        style = "green" if v["passed"] else ("bold red" if judged else "yellow")
        console.print(Text.assemble(("  PASS" if v["passed"] else ("  FAIL" if judged else "  ----"), style),
                                    f"  {v['name']}: {_limit(v['value'])} (limit {_limit(v['limit'])})"))
    console.print(f"run folder: {result.run_dir}", soft_wrap=True, highlight=False)
    if result.error:
        console.print(Text(f"{result.status}: {result.error}", style="bold red"))


def make_progress(scenario, settings, enabled: bool = True, console: Console | None = None):
    """The live dashboard on a terminal (unless disabled), plain progress lines otherwise."""
    console = console or Console()
    if enabled and console.is_terminal and not console.is_dumb_terminal:
        return LiveDashboard(scenario, settings, console)
    return PlainProgress(scenario, settings, console)
