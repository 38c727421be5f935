"""On a shared bus the bench tells its own frames from the others' by identifier.

python-can's SocketCAN interface marks every frame made on the local host as sent
(``is_rx=False``, from ``MSG_DONTROUTE``): on vcan, where every node is a local process, the
plant's frames arrive looking like the bench's own. Before this was handled, the lockstep master
ignored the plant's acknowledgement (as if the bench had sent it) and every run with node
processes on vcan waited for it until its timeout. A python-can ``virtual`` handle stands in for
the shared bus here; the frames are given the flags SocketCAN gives them on vcan.
"""

from __future__ import annotations

import can

from bench.bench_node import BenchNode
from bench.drivers import bench_taker, own_keys
from bench.metrics import expected_periods
from bench.recorder import Recorder, read_bus_log
from bench.scenario import load
from hil_common.codec import Codec

CODEC = Codec()


def test_frames_of_other_local_nodes_are_received_and_the_benchs_own_are_logged_as_sent(tmp_path):
    scenario = load("demo")
    bus = can.Bus(interface="virtual", channel="bench-direction")
    recorder = Recorder(tmp_path, lockstep=True)
    try:
        bench = BenchNode(bus, scenario, periods=expected_periods(scenario, CODEC))
        take = bench_taker(bench, recorder)
        bench.start(0)
        truth = CODEC["PLANT_TRUTH_1"]
        values = {"TruePosition": 0.004, "TrueVelocity": 0.0, "LinePressure": 1.0e6, "TrueChamberPressure": 1.0e6}
        from_plant = can.Message(timestamp=0.001, arbitration_id=truth.frame_id, data=truth.encode(values),
                                 is_extended_id=False, is_rx=False)  # as SocketCAN flags a frame of another local socket
        sync = CODEC["LOCKSTEP_SYNC"]
        own = can.Message(timestamp=0.001, arbitration_id=sync.frame_id, is_extended_id=False, is_rx=False,
                          data=sync.encode({"SyncTick": 1, "SyncPhase": 0, "TickPeriod": 1000}))
        take(from_plant, 1_000_000)
        take(own, 1_000_000)
    finally:
        recorder.close()
        bus.shutdown()
    assert bench.monitors["PLANT_TRUTH_1"].snapshot().frames == 1  # the bench node received it
    assert abs(bench.snapshot().x - 0.004) < 1e-6
    logged = read_bus_log(tmp_path / "bus.asc").frames
    assert [(f.arbitration_id, f.is_rx) for f in logged] == [(truth.frame_id, True), (sync.frame_id, False)]
    assert (CODEC["SHIFT_REQUEST"].frame_id, False) in own_keys(bench)
    assert (truth.frame_id, False) not in own_keys(bench)
