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


def test_on_the_embedded_bus_a_batch_is_taken_as_its_frames_one_by_one():
    """The lockstep scheduler's batch form (take_all) gives the recorder and the bench node what take gives them."""
    from types import SimpleNamespace

    from hil_common.bus import embedded_settings, open_bus

    scenario = load("demo")
    truth = CODEC["PLANT_TRUTH_1"]
    values = {"TruePosition": 0.004, "TrueVelocity": 0.0, "LinePressure": 1.0e6, "TrueChamberPressure": 1.0e6}
    settings = embedded_settings("bench-batch")
    buses = [open_bus(settings, receive_own_messages=True) for _ in range(2)]
    sender = open_bus(settings)
    try:
        benches, logs = [], []
        for bus in buses:
            bench = BenchNode(bus, scenario, periods=expected_periods(scenario, CODEC))
            bench.start(0)
            log = []
            benches.append((bench, bench_taker(bench, SimpleNamespace(on_message_received=log.append))))
            logs.append(log)
        channel = buses[0]._chan
        for k, stamp in enumerate((0.001, 0.001, 0.0015, 0.002)):  # the tick's stamp and one off it (a wire delay)
            channel.set_time(stamp)
            data = truth.encode({**values, "TruePosition": k * 1e-3})
            sender.send(can.Message(arbitration_id=truth.frame_id, data=data, is_extended_id=False))
        for bus in buses:  # each bench's own frame (logged as sent, not handled) and the other's (received)
            bus.send(can.Message(arbitration_id=CODEC["SHIFT_REQUEST"].frame_id, data=bytes(4), is_extended_id=False))
        for bench, take in benches[:1]:
            for msg in bench.bus.take_pending():
                take(msg, int(round(msg.timestamp * 1e9)))
        bench, take = benches[1]
        take.take_all(bench.bus.take_pending(), 0.001, 1_000_000)
    finally:
        for bus in (*buses, sender):
            bus.shutdown()
    (one, _), (other, _) = benches
    assert len(logs[0]) == 6 and sorted((m.timestamp, m.is_rx) for m in logs[0]) == \
        sorted((m.timestamp, m.is_rx) for m in logs[1])
    assert one.monitor_snapshots() == other.monitor_snapshots()
    assert one.snapshot() == other.snapshot() and one.snapshot().trace["t"] == [0.001, 0.001, 0.0015, 0.002]
    assert one.monitors["PLANT_TRUTH_1"].last_arrival_ns == other.monitors["PLANT_TRUTH_1"].last_arrival_ns == 2_000_000
