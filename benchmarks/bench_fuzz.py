"""Random frames at every id each node consumes: nothing may escape a node, and it keeps working.

For each node (PLANT, ECU, BENCH), 100,000 frames at the ids it consumes: random length and
payload; for the E2E-protected messages half carry a valid CRC and counter (so their random
content reaches the node's checks); LOCKSTEP_SYNC frames are random too. Between them, every
ten frames, the bench's valid syncs advance the lockstep clock by one tick, so the node runs
and sends while it is fuzzed. Printed per node: frames absorbed per second, exceptions that
escaped (must be 0), the counts of rejected frames by kind, refused syncs, clipped values, and
whether the node still sends every periodic frame, with valid E2E, afterwards.
"""

from __future__ import annotations

import logging
import random
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import can

from bench.bench_node import BenchNode
from bench.drivers import bench_taker
from bench.metrics import expected_periods
from bench.orchestrator import build_ecu_node, build_plant_node
from bench.recorder import Recorder
from bench.scenario import load
from hil_common.bus import embedded_settings, open_bus
from hil_common.clock import SYNC_MESSAGE, LockstepRunner
from hil_common.codec import Codec
from hil_common.e2e import E2EChecker, E2EConfig, E2EProtector, E2EStatus
from hil_common.node import Phase
from plant_emulator.fault_frames import fault_signals

FRAMES = 100_000
TICK_EVERY = 10
CODEC = Codec()


def random_frames(ids: list[int], n: int, rng: random.Random):
    """``n`` frames at ``ids``: random length and payload; half of the protected ones with valid E2E."""
    protectors = {}
    for frame_id in ids:
        config = E2EConfig.of(CODEC.by_id[frame_id].message)
        if config is not None:
            protectors[frame_id] = E2EProtector(config)
    for _ in range(n):
        frame_id = rng.choice(ids)
        length = CODEC.by_id[frame_id].length
        if frame_id in protectors and rng.random() < 0.5:
            data = bytearray(rng.getrandbits(8) for _ in range(length))
            data[1] = (data[1] & 0xF0) | protectors[frame_id].next_counter()
            data = protectors[frame_id].protect(data)
        else:
            size = length if rng.random() < 0.5 else rng.randint(0, 8)
            data = bytes(rng.getrandbits(8) for _ in range(size))
        yield can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


class SyncSource:
    """The bench's valid lockstep syncs (what the master sends), one tick at a time."""

    def __init__(self, tick_us: int):
        self.tick_us, self.tick = tick_us, 0
        self.codec = CODEC[SYNC_MESSAGE]

    def frames(self) -> list[can.Message]:
        out = [can.Message(arbitration_id=self.codec.frame_id, is_extended_id=False,
                           data=self.codec.encode({"SyncTick": self.tick, "SyncPhase": phase, "TickPeriod": self.tick_us}))
               for phase in (Phase.SENSE, Phase.ACT)]
        self.tick += 1
        return out


def fuzz_node(node, drive, rng: random.Random, n: int = FRAMES) -> dict:
    """Feed ``n`` random frames through ``drive`` (a node's receive path) and time it."""
    escaped = Counter()
    started = time.perf_counter()
    for k, msg in enumerate(random_frames(sorted({i for i, extended in node.rx_keys() if not extended} | {CODEC[SYNC_MESSAGE].frame_id}), n, rng)):
        try:
            drive(msg, k)
        except Exception as exc:  # what the benchmark is looking for: must stay empty
            escaped[f"{type(exc).__name__}: {exc}"[:120]] += 1
    return {"seconds": time.perf_counter() - started, "escaped": escaped}


def still_sends(peer: can.BusABC, node, ticks: int, advance) -> str:
    """After the fuzz: run ``ticks`` valid ticks; does every periodic frame come, with valid E2E?"""
    while peer.recv(0) is not None:
        pass
    for _ in range(ticks):
        advance()
    seen, checkers, bad = Counter(), {}, 0
    while (msg := peer.recv(0)) is not None:
        mc = CODEC.by_id.get(msg.arbitration_id)
        if mc is None or mc.name not in node.tx:
            continue
        seen[mc.name] += 1
        config = E2EConfig.of(mc.message)
        if config is not None:
            checker = checkers.setdefault(mc.name, E2EChecker(config))
            bad += checker.check(bytes(msg.data)) is not E2EStatus.OK
    periodic = {name for name, entry in node.tx.items() if entry.period_ns is not None}
    missing = sorted(periodic - set(seen))
    if missing or bad:
        return f"NO: missing {missing}, E2E errors {bad}"
    return f"sends every periodic frame, E2E valid ({sum(seen.values())} frames in {ticks} ticks)"


def run_lockstep_node(name: str, node, rng: random.Random) -> str:
    settings = embedded_settings()
    node.bus, peer = open_bus(settings), open_bus(settings)
    runner = LockstepRunner(node)
    syncs = SyncSource(1000)

    def drive(msg, k):
        runner.handle(msg)
        if k % TICK_EVERY == 0:
            for sync in syncs.frames():
                runner.handle(sync)

    def advance():
        for sync in syncs.frames():
            runner.handle(sync)

    try:
        result = fuzz_node(node, drive, rng)
        if "PLANT_FAULT" in node.monitors:  # injected faults (silence, CRC corruption...) are obeyed: clear them
            runner.handle(can.Message(arbitration_id=CODEC["PLANT_FAULT"].frame_id, is_extended_id=False,
                                      data=CODEC["PLANT_FAULT"].encode(fault_signals("NONE"))))
        after = still_sends(peer, node, 100, advance)  # longer than any period a PLANT_CONFIG can set
        return _line(name, node, result, after, bad_syncs=runner.bad_syncs)
    finally:
        node.bus.shutdown()
        peer.shutdown()


def run_bench_node(rng: random.Random, scenario) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        recorder = Recorder(Path(tmp), lockstep=True)
        settings = embedded_settings()
        bus = open_bus(settings)
        node = BenchNode(bus, scenario, periods=expected_periods(scenario, CODEC), codec=CODEC)
        take = bench_taker(node, recorder)  # the recorder and the bench node, as the drivers hand them frames
        node.start(0)
        now = {"ns": 0}

        def drive(msg, k):
            take(msg, now["ns"])
            if k % TICK_EVERY == 0:
                now["ns"] += 1_000_000
                node.step(now["ns"])

        try:
            result = fuzz_node(node, drive, rng)
            after = (f"recorded every frame handed to it ({recorder.frames}), "
                     f"view at t = {node.snapshot().t:.3f} s")
            return _line("BENCH", node, result, after)
        finally:
            recorder.close()
            bus.shutdown()


def _line(name: str, node, result: dict, after: str, bad_syncs: int | None = None) -> str:
    stats = node.rx_stats
    kinds = {k: sum(getattr(stats, k).values()) for k in ("decode_errors", "e2e_rejected",
                                                            "out_of_range", "refused", "unknown_ids")}
    escaped = sum(result["escaped"].values())
    lines = [f"{name:<6} {FRAMES} frames in {result['seconds']:.2f} s = {FRAMES / result['seconds']:,.0f} frames/s "
             f"absorbed; exceptions escaped: {escaped}",
             "       rejected: " + ", ".join(f"{k} {v}" for k, v in kinds.items())
             + ("" if bad_syncs is None else f"; bad syncs refused {bad_syncs}"),
             f"       values clipped: {node.values_clipped} {dict(node.tx_stats.clipped) or ''}".rstrip(),
             f"       afterwards: {after}"]
    lines += [f"       ESCAPED {count}x {text}" for text, count in result["escaped"].most_common(5)]
    return "\n".join(lines)


def main() -> int:
    logging.disable(logging.WARNING)  # the nodes' rate-limited warnings are not the figures
    rng = random.Random(20260909)
    scenario = load("demo")
    print(f"fuzz: {FRAMES} random frames per node at the ids it consumes, a valid lockstep tick every {TICK_EVERY}")
    report = [run_lockstep_node("PLANT", build_plant_node(None, scenario, scenario.lockstep_tick_s), rng),
              run_lockstep_node("ECU", build_ecu_node(None, scenario), rng),
              run_bench_node(rng, scenario)]
    print("\n".join(report))
    return 1 if "ESCAPED" in "".join(report) or " NO:" in "".join(report) else 0


if __name__ == "__main__":
    if main():
        raise SystemExit("bench_fuzz: a node let an exception escape or stopped sending")
