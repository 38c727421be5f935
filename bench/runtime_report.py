"""How the run's machinery did: realtime lateness and compute per node, the bus's timing, their verdicts.

A scenario can set a budget for a realtime run in ``[thresholds]``: ``overruns`` (deadlines a node
may skip, per node) and ``lateness_p99`` (seconds: each node's 99th percentile of step start minus
deadline). A realtime run that exceeds either fails with that verdict; a lockstep run has no
deadlines and gets neither verdict. :func:`runtime_markdown` is the summary.md section of both
(and of ``--bus-timing``'s per message delays).
"""

from __future__ import annotations

RUNTIME_THRESHOLDS = ("overruns", "lateness_p99")


def runtime_verdicts(thresholds: dict, realtime: dict, clock: str) -> list[dict]:
    """One verdict per runtime threshold the scenario sets, over every node of a realtime run."""
    if clock != "realtime":
        return []
    nodes = realtime.get("nodes", {})
    verdicts = []
    if "overruns" in thresholds:
        worst = max((n.get("overruns", 0) for n in nodes.values()), default=0)
        verdicts.append({"name": "overruns per node", "passed": bool(nodes) and worst <= thresholds["overruns"],
                         "value": worst, "limit": thresholds["overruns"]})
    if "lateness_p99" in thresholds:
        p99 = [n.get("lateness", {}).get("p99_s") for n in nodes.values()]
        worst = max((p for p in p99 if p is not None), default=None)
        verdicts.append({"name": "lateness p99 per node", "passed": worst is not None and
                         worst <= thresholds["lateness_p99"], "value": worst, "limit": thresholds["lateness_p99"]})
    return verdicts


def _us(seconds) -> str:
    return "-" if seconds is None else f"{seconds * 1e6:.0f}"


def runtime_markdown(metrics: dict) -> list[str]:
    """The summary.md lines of the realtime loop figures and the bus timing (none when neither applies)."""
    lines: list[str] = []
    nodes = metrics.get("run", {}).get("realtime", {}).get("nodes", {})
    if nodes:
        lines += ["", "## Realtime loop", "", "| node | period [us] | steps | overruns | lateness p50 / p99 / p99.9 / "
                  "max [us] | compute p50 / p99 / max [us] |", "|---|---|---|---|---|---|"]
        for name, n in sorted(nodes.items()):
            late, comp = n.get("lateness", {}), n.get("compute", {})
            lines.append(f"| {name} | {_us(n.get('period_s'))} | {n.get('steps')} | {n.get('overruns')} | "
                         f"{_us(late.get('p50_s'))} / {_us(late.get('p99_s'))} / {_us(late.get('p999_s'))} / "
                         f"{_us(late.get('max_s'))} | {_us(comp.get('p50_s'))} / {_us(comp.get('p99_s'))} / "
                         f"{_us(comp.get('max_s'))} |")
        lines += ["", "Lateness histogram (steps per bin of step start minus deadline):", ""]
        for name, n in sorted(nodes.items()):
            hist = {k: v for k, v in n.get("lateness", {}).get("histogram", {}).items() if v}
            lines.append(f"- {name}: " + ", ".join(f"{k} {v}" for k, v in hist.items()))
    timing = metrics.get("bus_timing")
    if timing:
        rate = timing["bitrate"] / 1e3
        data = f", data phase {timing['data_bitrate'] / 1e3:g} kbit/s" if timing.get("data_bitrate") else ""
        lines += ["", f"## Bus timing ({rate:g} kbit/s{data}, worst-case stuffing)", "",
                  "| message | delivered | missed | late | delay mean / max [us] | latency max [us] | deadline [us] |",
                  "|---|---|---|---|---|---|---|"]
        for name, t in timing["messages"].items():
            lines.append(f"| {name} | {t['delivered']} | {t['missed']} | {t['late']} | {_us(t['delay_mean_s'])} / "
                         f"{_us(t['delay_max_s'])} | {_us(t['latency_max_s'])} | {_us(t['deadline_s'])} |")
        lines.append(f"\nFrames still on the wire or waiting at the end: {timing['in_flight']}.")
    return lines
