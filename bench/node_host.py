"""Where the nodes of a run live: hosted in the bench's process, in node processes it starts, or attached.

The bench always hosts its own node (BENCH). The plant emulator and the soft ECU are each, by
the run's options:

* **hosted**: built here and stepped by the driver on the bench's thread (the default on the
  embedded bus; in realtime all hosted nodes share one loop, see :class:`hil_common.clock.
  RealtimeRunner`);
* **a node process** the bench starts on the shared bus (``clutch-bench plant|ecu``, the same CLI a
  user runs; :mod:`bench.processes`), waited for until it prints READY, watched (dead or slow),
  stopped at the end;
* **attached**: started by someone else on the same (or a bridged) bus. In lockstep an attached
  node follows the bench's LOCKSTEP_SYNC like a node process (``clutch-bench plant --clock
  lockstep`` started by a user); in realtime it is simply there (a production ECU: ``--real-ecu``
  is ``--attach ecu``). A real ECU is one node fewer, not a mode.

Each node's lockstep phase is its class's ``PHASE`` wherever it lives, so the phase schedule of
the run does not depend on where the nodes are.
"""

from __future__ import annotations

import logging
from pathlib import Path

from bench.processes import NodeProcess
from bench.scenario import Scenario
from hil_common.bus import BusSettings, open_bus, settings_to_json
from hil_common.contract import ECU, PLANT
from hil_common.errors import ConfigError, NodeFailure, OutputError, must_be
from hil_common.phases import PhaseSchedule
from plant_emulator.node import PlantNode
from soft_ecu.design_model import DesignModel
from soft_ecu.node import EcuNode

log = logging.getLogger(__name__)

ROLES = {"plant": PlantNode, "ecu": EcuNode}  #: the nodes a run can have besides the bench, by CLI role


def build_plant_node(bus, scenario: Scenario, grid_s: float | None) -> PlantNode:
    """The PLANT node a scenario asks for (``grid_s``: the lockstep tick; None: realtime)."""
    return PlantNode(bus, scenario.plant_config(), mapping=scenario.mapping, sensor_period_s=scenario.sensor_period_s,
                     truth_period_s=scenario.truth_period_s, command_period_s=scenario.Ts,
                     grid_s=grid_s if grid_s is not None else scenario.realtime_grid_s)


def build_ecu_node(bus, scenario: Scenario) -> EcuNode:
    """The soft ECU node a scenario asks for."""
    design = DesignModel.from_plant_config(scenario.plant_config())
    return EcuNode(bus, design, scenario.Ts, mapping=scenario.mapping, computation_delay=scenario.ecu["computation_delay"],
                   controller=scenario.ecu.get("controller", "paper"),
                   sensor_period_s=scenario.sensor_period_s, status_period_s=scenario.status_period_s)


def build_role(role: str, bus, scenario: Scenario, clock: str):
    """The node of ``role`` ("plant" or "ecu") for a run in ``clock``."""
    if role == "plant":
        return build_plant_node(bus, scenario, scenario.lockstep_tick_s if clock == "lockstep" else None)
    return build_ecu_node(bus, scenario)


def parse_roles(text: str | None, what: str = "--attach") -> tuple[str, ...]:
    """``"plant,ecu"`` as roles; ConfigError naming ``what`` for anything else."""
    if not text:
        return ()
    roles = tuple(r.strip() for r in text.split(","))
    for role in roles:
        if role not in ROLES:
            raise ConfigError(must_be(what, f"a comma-separated list of {sorted(ROLES)}", text))
    if len(set(roles)) != len(roles):
        raise ConfigError(must_be(what, "each node once", text))
    return roles


class NodeHost:
    """The plant and ECU of one run, hosted, as processes or attached (see the module docstring).

    Args:
        scenario: the run's scenario.
        settings: the bus.
        clock: "lockstep" or "realtime".
        processes: start the nodes that are not attached as processes (a shared bus), else host them.
        attached: roles started by someone else.
        stall_timeout_s: see :class:`bench.processes.NodeProcess`.

    Raises:
        ConfigError: a node the scenario cannot build (every node is built once here, on no bus,
            attached ones and processes included, so that a bad combination fails before anything
            is opened).
    """

    def __init__(self, scenario: Scenario, settings: BusSettings, clock: str, *, processes: bool,
                 attached: tuple[str, ...] = (), stall_timeout_s: float = 120.0):
        self.scenario, self.settings, self.clock = scenario, settings, clock
        self.attached = tuple(attached)
        self.spawned = tuple(r for r in ROLES if r not in attached) if processes else ()
        self.hosted_roles = tuple(r for r in ROLES if r not in attached and r not in self.spawned)
        self.stall_timeout_s = stall_timeout_s
        self.procs: dict[str, NodeProcess] = {}
        try:
            built = {role: build_role(role, None, scenario, clock) for role in ROLES if role != "ecu" or
                     "ecu" not in attached or clock == "lockstep"}
        except ValueError as exc:  # what scenario validation let through and a node refuses
            raise ConfigError(f"scenario {scenario.name!r}: {exc}") from exc
        self.hosted = [built[r] for r in self.hosted_roles]

    @property
    def attached_names(self) -> tuple[str, ...]:
        return tuple(ROLES[r].NAME for r in self.attached)

    @property
    def remote(self) -> dict[str, int]:
        """Nodes elsewhere (processes, attached): name -> lockstep phase."""
        return {ROLES[r].NAME: ROLES[r].PHASE for r in self.spawned + self.attached}

    def schedule(self, bench) -> PhaseSchedule:
        """The run's phase schedule: the bench first, then every node by its class's phase."""
        return PhaseSchedule.of([(bench.NAME, bench.PHASE)] + [(ROLES[r].NAME, ROLES[r].PHASE) for r in ROLES
                                                                if r not in self.attached or self.clock == "lockstep"])

    def describe(self) -> dict[str, str]:
        """Where each node lives: hosted, process or attached."""
        out = {ROLES[r].NAME: "hosted" for r in self.hosted_roles}
        out.update({ROLES[r].NAME: "process" for r in self.spawned})
        out.update({ROLES[r].NAME: "attached" for r in self.attached})
        return out

    # -- start, watch, stop ----------------------------------------------------------------------
    def start(self, run_dir: Path, open_handle, *, ready_timeout_s: float, stop) -> None:
        """Give hosted nodes their handles (``open_handle(settings)``), start node processes, wait for READY."""
        for node in self.hosted:
            node.bus = open_handle(self.settings)
        if not self.spawned:
            return
        try:
            (run_dir / "bus.json").write_text(settings_to_json(self.settings))
        except OSError as exc:
            raise OutputError(f"{run_dir / 'bus.json'}: cannot write: {exc.strerror or exc}") from exc
        argv = ["--scenario-json", str(run_dir / "scenario.json"), "--bus-json", str(run_dir / "bus.json"),
                "--clock", self.clock, "--quiet"]
        for role in self.spawned:
            proc = NodeProcess(role, argv, run_dir / f"{role}.log", stall_timeout_s=self.stall_timeout_s)
            self.procs[proc.name] = proc
            proc.wait_ready(ready_timeout_s, stop)

    def probe(self, open_handle=open_bus) -> None:
        """Open and close the bus once (the bench's own trouble with it is told before any node starts)."""
        if self.spawned:
            open_handle(self.settings).shutdown()

    def liveness(self, name: str, since: float) -> str | None:
        """None while node ``name`` is alive (or cannot be watched: attached), else why it is not."""
        proc = self.procs.get(name)
        return None if proc is None else proc.liveness(since)

    def check(self) -> None:
        """Raise NodeFailure for a node process that exited."""
        for name, proc in self.procs.items():
            code = proc.proc.poll()
            if code is not None:
                raise NodeFailure(f"{name} process exited with status {code} (see {proc.log_path.name})", node=name)

    def stop(self, *, told_to_stop: bool) -> None:
        """Stop the node processes (bounded; ``told_to_stop``: the lockstep STOP went out, they end by themselves)."""
        for proc in self.procs.values():
            proc.stop(grace_s=10.0 if told_to_stop else 0.0)

    def summaries(self) -> dict:
        """What each node received and could not use (SUMMARY of processes, the hosted nodes' own)."""
        from bench.commands.node_cmds import node_summary

        out = {name: proc.summary for name, proc in self.procs.items() if proc.summary is not None}
        out.update({node.NAME: node_summary(node) for node in self.hosted})
        return out


__all__ = ["NodeHost", "build_plant_node", "build_ecu_node", "build_role", "parse_roles", "ROLES", "PLANT", "ECU"]
