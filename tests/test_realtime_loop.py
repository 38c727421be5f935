"""The realtime loop's schedule on a virtual clock: its start, the ACT phase's offset, overruns.

:class:`hil_common.clock.RealtimeRunner` reads the time and sleeps through its module's ``time``;
here that is a clock that only moves when the loop sleeps or a node computes, so every deadline,
lateness and overrun is exact and nothing depends on the machine's speed.
"""

from __future__ import annotations

import threading

import pytest

from hil_common import clock
from hil_common.clock import RealtimeRunner
from hil_common.phases import Phase

MS = 1_000_000


class VirtualTime:
    """``monotonic_ns`` and ``sleep`` of a clock that moves only when asked to."""

    def __init__(self, start_ns: int = 10**12):
        self.now = start_ns

    def monotonic_ns(self) -> int:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += max(0, int(round(seconds * 1e9)))


class Node:
    """A node that takes ``compute_ns`` of virtual time per step and notes when it started."""

    def __init__(self, name: str, phase: int, vt: VirtualTime, compute_ns: int = 0):
        self.NAME, self.PHASE, self.vt, self.compute_ns = name, phase, vt, compute_ns
        self.started_at = None
        self.steps: list[int] = []
        self.stall_at: dict[int, int] = {}  #: step index -> extra compute (a stall)

    def start(self, now_ns: int) -> None:
        self.started_at = now_ns

    def step(self, now_ns: int) -> None:
        self.steps.append(now_ns)
        self.vt.now += self.compute_ns + self.stall_at.get(len(self.steps) - 1, 0)


@pytest.fixture
def vt(monkeypatch) -> VirtualTime:
    v = VirtualTime()
    monkeypatch.setattr(clock, "time", v)
    return v


def _runner(nodes, offset_s=0.0, period_s=1e-3):
    return RealtimeRunner(nodes, periods={n.NAME: period_s for n in nodes}, receivers=[], phase_offset_s=offset_s)


def test_act_nodes_step_at_their_offset_not_behind_the_sense_nodes(vt):
    plant = Node("PLANT", Phase.SENSE, vt, compute_ns=100_000)
    ecu = Node("ECU", Phase.ACT, vt, compute_ns=40_000)
    runner = _runner([ecu, plant], offset_s=250e-6)
    runner.run(threading.Event(), 0.01)
    assert plant.steps[:3] == [0, MS, 2 * MS]
    assert ecu.steps[:3] == [250_000, MS + 250_000, 2 * MS + 250_000]
    stats = runner.all_stats()
    assert stats["ECU"].lateness.max_ns == 0 and stats["PLANT"].lateness.max_ns == 0
    assert stats["ECU"].overruns == stats["PLANT"].overruns == 0


def test_without_an_offset_the_act_node_waits_for_the_sense_nodes(vt):
    plant = Node("PLANT", Phase.SENSE, vt, compute_ns=100_000)
    ecu = Node("ECU", Phase.ACT, vt)
    runner = _runner([ecu, plant])
    runner.run(threading.Event(), 0.01)
    assert ecu.steps[:2] == [100_000, MS + 100_000]  # the plant's compute is the ECU's lateness
    assert runner.all_stats()["ECU"].lateness.quantile_ns(0.5) == 100_000


def test_the_schedule_starts_when_the_loop_is_ready_not_at_an_earlier_t0(vt):
    plant = Node("PLANT", Phase.SENSE, vt)
    ecu = Node("ECU", Phase.ACT, vt)
    runner = _runner([ecu, plant], offset_s=250e-6)
    runner.start_clock()
    vt.now += 50 * MS + 300_000  # the caller's set-up after fixing t = 0
    runner.run(threading.Event(), 0.06)
    assert plant.started_at == 51 * MS and plant.steps[0] == 51 * MS
    assert ecu.started_at == 50 * MS + 250_000 + MS and ecu.steps[0] == ecu.started_at
    assert all(s.overruns == 0 for s in runner.all_stats().values())


def test_a_stall_skips_the_missed_deadlines_and_counts_them(vt):
    plant = Node("PLANT", Phase.SENSE, vt, compute_ns=10_000)
    plant.stall_at[2] = int(3.5 * MS)
    runner = _runner([plant])
    runner.run(threading.Event(), 0.01)
    # step 2 (t = 2 ms) ends at 5.51 ms: deadlines 3 and 4 ms are skipped, the one of 5 ms is served late
    assert plant.steps[:5] == [0, MS, 2 * MS, 5_510_000, 6 * MS]
    assert runner.stats.overruns == 2 and runner.stats.lateness.max_ns == 510_000


class Queue:
    """A bus handle's queue: ``recv(0)`` as python-can's."""

    def __init__(self):
        self.frames: list = []

    def recv(self, timeout=None):
        return self.frames.pop(0) if self.frames else None


def test_frames_for_a_node_not_due_next_wait_until_after_the_act_sample(vt):
    """The bench's taker (its log and checks) of the plant's frames costs time: it runs after the
    ECU's sample, before the bench's own next step, and never between the plant's step and the ECU's."""
    bench_q, ecu_q = Queue(), Queue()
    plant = Node("PLANT", Phase.SENSE, vt, compute_ns=100_000)
    bench = Node("BENCH", Phase.SENSE, vt, compute_ns=10_000)
    ecu = Node("ECU", Phase.ACT, vt, compute_ns=20_000)
    plant_step = plant.step

    def step(now_ns):
        plant_step(now_ns)
        bench_q.frames.append(now_ns)  # its sensor frame, heard by the bench and the ECU
        ecu_q.frames.append(now_ns)
    plant.step = step
    taken, ecu_taken = [], []

    def bench_take(frame, now_ns):
        vt.now += 200_000  # the bench's record and checks of one frame
        taken.append((frame, now_ns))

    receivers = [(bench_q, bench_take, "BENCH"), (ecu_q, lambda f, now: ecu_taken.append(f), "ECU"),
                 (Queue(), lambda f, now: None, "PLANT")]
    runner = RealtimeRunner([bench, plant, ecu], periods={"PLANT": 1e-3, "BENCH": 1e-3, "ECU": 1e-3},
                            receivers=receivers, phase_offset_s=250e-6)
    runner.run(threading.Event(), 0.01)
    stats = runner.all_stats()
    assert stats["ECU"].lateness.max_ns == 0 and stats["ECU"].overruns == 0  # 100 + 10 + 200 us > 250 us before
    assert ecu_taken == plant.steps  # the ECU has each sensor frame before its sample
    assert [f for f, _ in taken] == plant.steps  # every frame reaches the bench, the last at the run's end
    # each frame of tick k taken after the ECU's sample of tick k and before the bench's step of tick k + 1
    assert all(ecu.steps[k] < now < bench.steps[k + 1] for k, (_, now) in enumerate(taken[:-1]))


@pytest.mark.parametrize("offset", [0.5e-3, 1e-3, -1e-6, True])
def test_an_offset_that_does_not_fit_the_period_is_refused(vt, offset):
    nodes = [Node("PLANT", Phase.SENSE, vt), Node("ECU", Phase.ACT, vt)]
    with pytest.raises(ValueError, match="phase_offset_s"):
        _runner(nodes, offset_s=offset)


def test_a_realtime_run_prepares_before_t0_and_leaves_the_process_as_it_found_it(tmp_path, monkeypatch):
    """The slow set-up (a full collection, the heap frozen, the bench-PC options) happens before t = 0
    and is undone however the run ends; the ACT offset is in the run's figures."""
    import gc

    from bench import drivers
    from bench.orchestrator import Orchestrator, RunOptions
    from bench.scenario import from_dict
    from hil_common.bus import embedded_settings

    order = []
    real_prepare = drivers.RealtimeDriver.prepare

    def prepare(self):
        order.append(("prepare", self.run.epoch))  # the epoch (t = 0) is not fixed yet
        real_prepare(self)
        order.append(("frozen", gc.get_freeze_count() > 0, gc.isenabled()))

    monkeypatch.setattr(drivers.RealtimeDriver, "prepare", prepare)
    scenario = from_dict({"name": "short-rt", "clock": "realtime",
                          "shift": [{"command": "full", "T": 0.25, "dwell": 0.05}]})
    was_enabled = gc.isenabled()
    orchestrator = Orchestrator(scenario, embedded_settings(), RunOptions(logs_dir=tmp_path))
    result = orchestrator.run()
    assert result.status in ("completed", "failed")
    assert order[0] == ("prepare", None) and order[1] == ("frozen", True, False)
    assert gc.get_freeze_count() == 0 and gc.isenabled() == was_enabled
    realtime = result.metrics["run"]["realtime"]
    assert realtime["phase_offset_s"] == pytest.approx(0.25e-3)
    assert set(realtime["nodes"]) == {"BENCH", "PLANT", "ECU"}


# -- the housekeeping in the loop's slack ---------------------------------------------------------
def _pieces(vt, costs_us: list[int]):
    """A task's run: each call takes the next cost of ``costs_us`` of virtual time."""
    done = []

    def run():
        vt.now += costs_us[len(done) % len(costs_us)] * 1000
        done.append(vt.now)
    return run, done


def test_a_task_of_unlike_pieces_runs_in_the_long_slack_by_its_mean_cost(vt, monkeypatch):
    from bench import drivers
    monkeypatch.setattr(drivers, "time", vt)
    costs = [100, 100, 100, 100, 100, 900]  # a BLF container now and then among short pieces
    run, done = _pieces(vt, costs)
    never = lambda: False  # noqa: E731 (never forced: the slack alone decides)
    pieces = drivers.Task("copies", 0.0, run, by_mean=True, urgent=never)
    worst = drivers.Task("worst", 0.0, _pieces(vt, costs)[0], urgent=never)
    hk = drivers.Housekeeping([pieces], margin_ns=50_000)
    for _ in range(7):
        hk(vt.now, 700 * 1000)  # the slack after the ECU's sample
    assert len(done) == 7 and pieces.need_ns() == 2 * 1_500_000 // 7
    hk(vt.now, 200 * 1000)  # the slack between the plant's step and the ECU's sample: not enough
    assert len(done) == 7
    hk_worst = drivers.Housekeeping([worst], margin_ns=50_000)
    for _ in range(7):
        hk_worst(vt.now, 700 * 1000)
    assert worst.runs == 6  # judged by its worst cost (900 us) it no longer fits 700 us unforced


def test_a_task_waits_for_work_and_runs_without_slack_when_urgent(vt, monkeypatch):
    from bench import drivers
    monkeypatch.setattr(drivers, "time", vt)
    backlog = [0]
    run, done = _pieces(vt, [300])
    task = drivers.Task("copies", 0.001, run, by_mean=True, waiting=lambda: backlog[0] > 0,
                        urgent=lambda: backlog[0] >= 4)
    hk = drivers.Housekeeping([task])
    vt.now += 10 * MS  # long overdue by its period: nothing waits, so it does not run
    hk(vt.now, 900 * 1000)
    assert not done
    backlog[0] = 1
    hk(vt.now, 900 * 1000)
    assert len(done) == 1 and task.forced == 0
    hk(vt.now + 2 * MS, 100 * 1000)  # too little slack, not urgent
    assert len(done) == 1
    backlog[0] = 4
    hk(vt.now + 2 * MS, 0)
    assert len(done) == 2 and task.forced == 1


@pytest.mark.parametrize("seed", range(20))
def test_a_distributions_quantiles_are_the_upper_edge_of_the_sampled_microsecond(seed):
    import math
    import random

    from hil_common.clock import HISTOGRAM_LIMIT_NS, CycleTimes

    rng = random.Random(seed)
    times, values = CycleTimes(), []
    for _ in range(rng.randint(1, 4000)):  # mostly tens of microseconds, a tail past the histogram's end
        v = int(rng.expovariate(1 / rng.choice([2e4, 2e5, 3e6, 9e7]))) - (rng.random() < 0.01)
        times.add(v)
        values.append(max(v, 0))
    values.sort()
    for q in (1e-6, 0.1, 0.5, 0.9, 0.99, 0.999, 1.0):
        v = values[max(1, math.ceil(q * len(values))) - 1]
        expected = times.max_ns if v >= HISTOGRAM_LIMIT_NS else min((v // 1000 + 1) * 1000, times.max_ns)
        assert times.quantile_ns(q) == expected, (q, v)
