"""What a dedicated bench PC's operating system can give a realtime loop, asked for explicitly.

* ``SCHED_FIFO`` priority (``priority``, 1..99): the loop's thread preempts every normal thread
  and wakes without the kernel's timer slack. Needs root or CAP_SYS_NICE (or an RLIMIT_RTPRIO).
* CPU affinity (``cpus``): the loop's thread stays on the given cores (isolate them with
  ``isolcpus=`` or a cpuset for the full effect).
* ``mlockall`` (``lock_memory``): every page of the process is locked in RAM, now and later, so
  no page fault waits for the disk. Needs root or CAP_IPC_LOCK (or a large enough RLIMIT_MEMLOCK).
* A spin finish (``spin_s``, :class:`hil_common.clock.RealtimeRunner`): the last stretch before a
  deadline is spent spinning instead of sleeping: less lateness, one core busy for that stretch.
* The garbage collector's full collections are kept out of the loop in any case
  (:mod:`hil_common.realtime_gc`).

Each is applied to the calling thread (affinity, priority) or process (memory) by
:func:`apply` and undone by :func:`restore`; one that is not permitted is not applied, and the
reason is returned as one line that says what to do about it (the run goes on without it).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import logging
import os
from dataclasses import dataclass, field

from hil_common.errors import must_be

log = logging.getLogger(__name__)

MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class RealtimeOptions:
    """The options of a realtime loop on a bench PC (all off by default)."""

    priority: int | None = None  #: SCHED_FIFO priority 1..99
    cpus: frozenset[int] | None = None  #: cores for the loop's thread
    lock_memory: bool = False  #: mlockall(MCL_CURRENT | MCL_FUTURE)
    spin_s: float = 0.0  #: spin finish before each deadline

    def __post_init__(self):
        if self.priority is not None and (isinstance(self.priority, bool) or not isinstance(self.priority, int)
                                          or not 1 <= self.priority <= 99):
            raise ValueError(must_be("priority", "a SCHED_FIFO priority 1..99", self.priority))
        if self.cpus is not None and (not self.cpus or any(not isinstance(c, int) or c < 0 for c in self.cpus)):
            raise ValueError(must_be("cpus", "a non-empty set of CPU numbers", self.cpus))
        if isinstance(self.spin_s, bool) or not isinstance(self.spin_s, (int, float)) or not 0 <= self.spin_s < 0.1:
            raise ValueError(must_be("spin_s", "a duration in 0..0.1 s", self.spin_s))

    def describe(self) -> dict:
        return {"priority": self.priority, "cpus": sorted(self.cpus) if self.cpus is not None else None,
                "lock_memory": self.lock_memory, "spin_s": self.spin_s}


@dataclass
class Applied:
    """What :func:`apply` did, to undo it and to report it."""

    options: RealtimeOptions
    notes: list[str] = field(default_factory=list)  #: one line per option that could not be applied
    effective: dict = field(default_factory=dict)  #: what the thread/process has now (read back)
    _scheduler: tuple | None = None
    _affinity: set[int] | None = None
    _locked: bool = False


def parse_cpus(text: str) -> frozenset[int]:
    """``"1"``, ``"0,1"`` or ``"0-3"`` as a set of CPU numbers.

    Raises:
        ValueError: anything else, naming ``--cpu-affinity``.
    """
    cpus = set()
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            cpus.update(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise ValueError(must_be("--cpu-affinity", "CPU numbers such as 1, 0,1 or 0-3", text)) from None
    if not cpus or min(cpus) < 0:
        raise ValueError(must_be("--cpu-affinity", "CPU numbers such as 1, 0,1 or 0-3", text))
    return frozenset(cpus)


def apply(options: RealtimeOptions) -> Applied:
    """Apply ``options`` to the calling thread (priority, affinity) and the process (memory lock)."""
    done = Applied(options)
    if options.cpus is not None:
        _affinity(options.cpus, done)
    if options.priority is not None:
        _priority(options.priority, done)
    if options.lock_memory:
        _lock_memory(done)
    done.effective = effective()
    for note in done.notes:
        log.warning("%s", note)
    return done


def restore(done: Applied) -> None:
    """Undo what :func:`apply` did (on the same thread)."""
    if done._scheduler is not None:
        policy, priority = done._scheduler
        try:
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        except OSError:
            pass
    if done._affinity is not None:
        try:
            os.sched_setaffinity(0, done._affinity)
        except OSError:
            pass
    if done._locked:
        _libc().munlockall()


def effective() -> dict:
    """The calling thread's scheduling policy, priority and cores, and the process's locked memory."""
    policy = os.sched_getscheduler(0)
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    return {"policy": names.get(policy, str(policy)), "priority": os.sched_getparam(0).sched_priority,
            "cpus": sorted(os.sched_getaffinity(0)), "locked_kib": locked_kib()}


def locked_kib() -> int | None:
    """VmLck of this process (kB), from /proc; None where /proc cannot tell."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmLck:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _affinity(cpus: frozenset[int], done: Applied) -> None:
    available = os.sched_getaffinity(0)
    missing = sorted(set(cpus) - available)
    if missing:
        done.notes.append(f"--cpu-affinity {sorted(cpus)}: CPU {missing} not available to this process (it may use "
                          f"{sorted(available)}); running without affinity")
        return
    before = set(available)
    try:
        os.sched_setaffinity(0, cpus)
    except OSError as exc:
        done.notes.append(f"--cpu-affinity {sorted(cpus)}: not permitted ({exc.strerror}); running without affinity")
        return
    done._affinity = before


def _priority(priority: int, done: Applied) -> None:
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        done.notes.append(f"--rt-priority {priority}: SCHED_FIFO not permitted (needs root or CAP_SYS_NICE, or "
                          "an RLIMIT_RTPRIO: ulimit -r); running with normal scheduling")
        return
    except OSError as exc:
        done.notes.append(f"--rt-priority {priority}: SCHED_FIFO refused ({exc.strerror}); running with normal "
                          "scheduling")
        return
    done._scheduler = before


def _lock_memory(done: Applied) -> None:
    libc = _libc()
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        why = {errno.EPERM: "not permitted (needs root or CAP_IPC_LOCK)",
               errno.ENOMEM: "more than RLIMIT_MEMLOCK allows (ulimit -l)"}.get(err, os.strerror(err))
        done.notes.append(f"--mlockall: {why}; running with pageable memory")
        return
    done._locked = True


_LIBC = None


def _libc():
    global _LIBC
    if _LIBC is None:
        _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    return _LIBC
