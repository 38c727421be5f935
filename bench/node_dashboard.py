"""The dashboard of one node run alone (``clutch-bench plant`` / ``ecu`` in realtime on a terminal).

The node's realtime loop runs in a thread of its own; the main thread copies a snapshot ten times a
second (:func:`collect_node`) and, on a real terminal, hands it to the renderer process
(:mod:`bench.dashboard_process`), so that the drawing never holds the interpreter lock the loop
needs; elsewhere it draws itself.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

from rich.console import Console, Group, RenderableType
from rich.text import Text

from bench.dashboard import _DRIVER, MM, MPA, _plot_block, messages_table

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class NodeData:
    """One frame of the single-node dashboard."""

    name: str
    t: float
    duration: float | None
    stats: dict
    monitors: dict
    trace: dict  #: t, x, p2 sampled by the dashboard (plant only; empty otherwise)
    state: dict  #: label -> value text


def collect_node(node, runner, trace: dict, duration: float | None) -> NodeData:
    """Copy what the node dashboard shows (reads only; the node keeps running)."""
    state = {}
    sample = getattr(node, "sample", None)
    if sample is not None:  # the plant: its true state
        truth = sample.truth
        state = {"x": f"{truth.x * MM:.3f} mm", "p2": f"{truth.p2 * MPA:.2f} MPa", "i": f"{truth.i:.3f} A",
                 "demand": f"{getattr(node, 'demand', 0.0):.3f} A",
                 "driver": _DRIVER.get(getattr(node, "driver_state", 1), "?"),
                 "fault": str(getattr(node, "fault", 0)),
                 "cmd timeouts": str(getattr(node, "command_timeouts", 0))}
    t = runner.now_ns() * 1e-9 if runner._t0 is not None else 0.0
    return NodeData(node.NAME, t, duration, runner.stats.live(), node.monitor_snapshots(),
                    {k: list(v) for k, v in trace.items()}, state)


def render_node(data: NodeData | None, width: int = 80) -> RenderableType:
    """The single-node dashboard (pure)."""
    if data is None:
        return Text("starting the node ...")
    head = Text(f"clutch-bench {data.name.lower()}", style="bold")
    head.append(f"  realtime  t={data.t:8.3f} s" + (f"/{data.duration:g} s" if data.duration else "  (Ctrl-C stops)"))
    stats = data.stats
    late = " ".join(f"{label} {_ms(stats.get(key))}" for label, key in
                    (("p50", "lateness_p50_s"), ("p99", "lateness_p99_s"), ("max", "max_lateness_s")))
    loop = Text(f"loop: {stats.get('steps', 0)} steps  overruns {stats.get('overruns', 0)}\n"
                f"  late {late} ms  compute p99 {_ms(stats.get('compute_p99_s'))} ms",
                style="red" if stats.get("overruns") else "")
    parts = [head, loop]
    if data.state:
        parts.append(Text("  ".join(f"{k} {v}" for k, v in data.state.items())))
    ts = data.trace.get("t", [])
    if ts:
        t_range = (ts[0], max(ts[-1], ts[0] + 1e-3))
        x_hi = max([8.5e-3, *data.trace["x"]])
        parts += _plot_block(f"position [mm] (last {t_range[1] - t_range[0]:.1f} s)",
                             [("x", data.trace["x"][-1], "cyan")], [(ts, data.trace["x"], "cyan")], width, 3,
                             t_range, (0.0, x_hi), MM, "mm")
    parts.append(messages_table(data.monitors, title="received"))
    return Group(*parts)


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.2f}"


def node_dashboard(node, runner, stop, duration, options=None, console: Console | None = None) -> None:
    """Run ``runner`` in a thread (with the bench PC ``options``) and show the node's dashboard until it ends."""
    import collections

    from rich.live import Live

    console = console or Console()
    trace = {k: collections.deque(maxlen=200) for k in ("t", "x", "p2")}
    errors: list[BaseException] = []

    def target():
        from hil_common.realtime_os import RealtimeOptions, apply, restore

        applied = apply(options or RealtimeOptions())
        runner.rt_notes = applied.notes
        try:
            runner.run(stop, duration)
        except BaseException as exc:  # re-raised on the main thread below
            errors.append(exc)
        finally:
            restore(applied)

    thread = threading.Thread(target=target, name=f"{node.NAME}-realtime", daemon=True)
    process = _render_process(console)
    last: list = [None]  #: the newest snapshot, printed when the renderer (whose display is transient) ends

    def hand_over(data) -> None:
        last[0] = data
        process.send("data", data)

    thread.start()
    try:
        if process is not None:
            _follow(node, runner, thread, trace, duration, hand_over)
        else:
            with Live(console=console, auto_refresh=False, transient=False) as live:
                _follow(node, runner, thread, trace, duration,
                        lambda data: live.update(render_node(data, console.width), refresh=True))
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        thread.join(5)
        if process is not None:
            process.close()
            if last[0] is not None:
                console.print(render_node(last[0], console.width))
    if errors and not isinstance(errors[0], KeyboardInterrupt):
        raise errors[0]


def _render_process(console: Console):
    """The renderer process on a real terminal (None elsewhere, or when it cannot start: drawn here)."""
    from bench.dashboard import _own_terminal
    from bench.dashboard_process import RendererUnavailable, RenderProcess

    if not _own_terminal(console):
        return None
    try:
        process = RenderProcess(stderr=console.stderr, view="node")
    except RendererUnavailable as exc:
        log.warning("%s: drawing in the node's process instead (its deadlines pay for it)", exc)
        return None
    process.redirect_output()
    return process


def _follow(node, runner, thread, trace, duration, show) -> None:
    """Sample the node and show a snapshot ten times a second until its loop ends."""
    while thread.is_alive():
        sample = getattr(node, "sample", None)
        if sample is not None and runner._t0 is not None:
            trace["t"].append(runner.now_ns() * 1e-9)
            trace["x"].append(sample.truth.x)
            trace["p2"].append(sample.truth.p2)
        show(collect_node(node, runner, trace, duration))
        thread.join(0.1)
