"""``clutch-bench plant`` and ``clutch-bench ecu``: one node alone on a shared bus.

``plant`` is what a test engineer starts for a production ECU on a real bus; ``ecu`` runs the
soft ECU alone (for example against another plant). In lockstep each waits for the bench's
LOCKSTEP_SYNC frames and exits on STOP; in realtime it runs until Ctrl-C (or ``--duration``).
Each opens the bus with kernel id filters for exactly what it consumes, builds its node (which
runs every compiled path once), then prints READY. A node the bench started (``--bench-pid``)
also ends when the bench is gone. At the end it prints SUMMARY and a JSON line of its counts.
Stopping by SIGINT/SIGTERM or STOP is the normal end: exit status 0.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
import threading

from bench.commands.common import add_scenario_arguments, bus_settings, load_scenario, positive_float, positive_int
from bench.commands.common import add_realtime_arguments, realtime_options, require_shared_bus
from hil_common.bus import open_bus
from hil_common.clock import SYNC_MESSAGE, LockstepRunner, RealtimeRunner
from hil_common.codec import Codec
from hil_common.errors import ConfigError
from hil_common.realtime_gc import no_gc_pauses
from hil_common.realtime_os import apply, restore

log = logging.getLogger(__name__)
PARENT_POLL_S = 0.5


def add_subparsers(sub) -> None:
    for role, text in (("plant", "run only the plant emulator (PLANT node), for a real ECU on a real bus"),
                       ("ecu", "run only the soft ECU (ECU node)")):
        p = sub.add_parser(role, help=text, description=text + ".")
        add_scenario_arguments(p, positional=False)
        p.add_argument("--duration", type=positive_float, default=None, help="realtime: stop after this many seconds")
        p.add_argument("--quiet", action="store_true", help="no dashboard, no progress (used when the bench starts it)")
        add_realtime_arguments(p)
        p.add_argument("--bench-pid", type=positive_int, default=None, help=argparse.SUPPRESS)  # set by the bench
        if role == "ecu":
            from soft_ecu.ecu_logic import CONTROLLERS

            p.add_argument("--controller", choices=CONTROLLERS, default=None,
                           help="control law: paper (docs/model.md 7.7) or enhanced; default: the scenario's [ecu] controller")
        p.set_defaults(func=run, role=role)


def build_node(role: str, bus, scenario, clock: str):
    from bench.node_host import build_role

    return build_role(role, bus, scenario, clock)


def load_node_scenario(args):
    """The scenario of a node command, with ``--controller`` (ecu) overriding its [ecu] controller."""
    scenario = load_scenario(args)
    if getattr(args, "controller", None):
        scenario = dataclasses.replace(scenario, ecu={**scenario.ecu, "controller": args.controller})
    return scenario


def run(args, argv) -> int:
    from bench.bus_check import check_fd

    scenario = load_node_scenario(args)
    settings = bus_settings(args)
    require_shared_bus(settings, args.role)
    clock = args.clock or scenario.clock
    stop = args.stop_flag.event if getattr(args, "stop_flag", None) is not None else threading.Event()
    if args.bench_pid is not None:
        _stop_when_gone(args.bench_pid, stop)
    check_fd(scenario.mapping, settings)
    try:
        node = build_node(args.role, None, scenario, clock)  # a bad combination fails before the bus is opened
    except ValueError as exc:
        raise ConfigError(f"scenario {scenario.name!r}: {exc}") from exc
    rx_ids = node.rx_keys()
    if clock == "realtime":  # the lockstep sync is not consumed on the wall clock: keep it out in the kernel
        rx_ids.remove((Codec()[SYNC_MESSAGE].frame_id, False))
    bus = node.bus = open_bus(settings, rx_ids=rx_ids)
    runner = None
    try:
        if clock == "lockstep":
            runner = LockstepRunner(node)
            print("READY", flush=True)
            runner.run(stop)
        else:
            runner = _run_realtime(node, args, stop)
    finally:
        print("SUMMARY " + json.dumps({**node_summary(node, runner), "bus": settings.describe()}), flush=True)
        bus.shutdown()
    return 0


def _stop_when_gone(bench_pid: int, stop: threading.Event) -> None:
    """Set ``stop`` once the bench that started this process is gone (killed, even by SIGKILL)."""
    def watch():
        while not stop.wait(PARENT_POLL_S):
            if os.getppid() != bench_pid:
                log.warning("the bench (pid %d) is gone: stopping", bench_pid)
                stop.set()

    threading.Thread(target=watch, daemon=True, name="bench-watch").start()


def node_summary(node, runner=None) -> dict:
    """What the node received, per message, and what it could not use (printed at exit)."""
    messages = {}
    for name, snap in node.monitor_snapshots().items():
        entry = {"frames": snap.frames, "timeouts": snap.timeouts}
        if snap.e2e is not None:
            entry["e2e"] = vars(snap.e2e)
        messages[name] = entry
    summary = {"node": node.NAME, "messages": messages, **node.rx_stats.as_dict(),
               "frames_rejected": node.frames_rejected, "values_clipped": dict(node.tx_stats.clipped)}
    if isinstance(runner, LockstepRunner):
        summary["bad_syncs"] = runner.bad_syncs
    if isinstance(runner, RealtimeRunner):
        summary["realtime"] = runner.stats.summary()
        summary["realtime"]["not_applied"] = getattr(runner, "rt_notes", [])
    return summary


def _run_realtime(node, args, stop: threading.Event) -> RealtimeRunner:
    options = realtime_options(args)
    runner = RealtimeRunner(node, node.grid_ns * 1e-9, spin_s=options.spin_s)
    with no_gc_pauses():
        print("READY", flush=True)  # only now: the first full collection stalls, and frames pile up
        if args.quiet or not sys.stdout.isatty():
            applied = apply(options)
            runner.rt_notes = applied.notes
            try:
                runner.run(stop, args.duration)
            finally:
                restore(applied)
            return runner
        from bench.node_dashboard import node_dashboard

        node_dashboard(node, runner, stop, args.duration, options)
    return runner
