"""The phase schedule of a tick: which node acts when, from each node's own ``PHASE``.

A tick of the closed loop has two phases (the DBC's LOCKSTEP_SYNC.Phase table): in SENSE the
nodes that measure act (the plant advances to the tick's time and publishes its sensors; the
bench sends what its scenario has due), in ACT the nodes that control act (the ECU computes from
the frames of SENSE and publishes its command, held by the plant until the next tick). Frames
sent in a phase are delivered before the next phase starts, never within it: the nodes of one
phase act on the same information, in any order.

One :class:`PhaseSchedule` is built from the nodes of a run (``NodeABC.PHASE``; a node the bench
does not host, a process or an attached ECU, brings its class's phase) and used by everything
that steps them: the lockstep driver (which phases to run and whom to wait for), the realtime
loop (the order of the nodes due at one deadline), and the batch closed loop, whose compiled
kernel runs the plant before the controller (it checks that order with :meth:`PhaseSchedule.
require_before`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

from hil_common.enums import Phase  #: the DBC's LOCKSTEP_SYNC.SyncPhase table (SENSE, ACT, STOP)


STEP_PHASES = (Phase.SENSE, Phase.ACT)  #: the phases in which nodes step, in order
PHASE_NAMES = {Phase.SENSE: "SENSE", Phase.ACT: "ACT", Phase.STOP: "STOP"}


@dataclass(frozen=True)
class PhaseSchedule:
    """The phases of a tick in order, each with the nodes acting in it (in the order given)."""

    phases: tuple[tuple[int, tuple[str, ...]], ...]

    @classmethod
    def of(cls, nodes: Iterable[tuple[str, int]]) -> "PhaseSchedule":
        """The schedule of ``(name, phase)`` pairs; phases without a node are left out.

        Raises:
            ValueError: a phase in which no node can step (STOP, or not in the DBC's table), or a
                name given twice.
        """
        by_phase: dict[int, list[str]] = {p: [] for p in STEP_PHASES}
        seen = set()
        for name, phase in nodes:
            if phase not in by_phase:
                raise ValueError(f"`{name}.PHASE` must be one of {[PHASE_NAMES[p] for p in STEP_PHASES]}, "
                                 f"got {phase!r}")
            if name in seen:
                raise ValueError(f"`nodes` must name each node once, got {name!r} twice")
            seen.add(name)
            by_phase[phase].append(name)
        return cls(tuple((p, tuple(names)) for p, names in by_phase.items() if names))

    @classmethod
    def of_nodes(cls, nodes: Iterable) -> "PhaseSchedule":
        """The schedule of node objects or classes (their ``NAME`` and ``PHASE``)."""
        return cls.of((n.NAME, n.PHASE) for n in nodes)

    @property
    def names(self) -> tuple[str, ...]:
        """Every node, in the order they act."""
        return tuple(n for _, names in self.phases for n in names)

    def phase_of(self, name: str) -> int:
        for phase, names in self.phases:
            if name in names:
                return phase
        raise KeyError(name)

    def acting(self, phase: int) -> tuple[str, ...]:
        """The nodes acting in ``phase`` (empty when none)."""
        return dict(self.phases).get(phase, ())

    def without(self, names: Iterable[str]) -> "PhaseSchedule":
        """The same schedule with some nodes left out (a real ECU is one node fewer)."""
        drop = set(names)
        return PhaseSchedule(tuple((p, tuple(n for n in ns if n not in drop)) for p, ns in self.phases
                                   if any(n not in drop for n in ns)))

    def require_before(self, first: str, then: str) -> None:
        """Check that ``first`` acts in an earlier phase than ``then`` (what a sampled-data loop needs).

        Raises:
            ValueError: it does not (the loop would read the measurement of the tick before).
        """
        a, b = self.phase_of(first), self.phase_of(then)
        if not a < b:
            raise ValueError(f"{first} acts in {PHASE_NAMES[a]} and {then} in {PHASE_NAMES[b]}: {first} must act "
                             "in an earlier phase")
