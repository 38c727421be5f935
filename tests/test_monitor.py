"""Monitors on synthetic timestamps: no sleeps, no wall clock."""

from hil_common.monitor import MessageMonitor

MS = 1_000_000


def test_silenced_sender_is_reported_after_its_timeout_once():
    mon = MessageMonitor("SENSOR_FRAME", period_ns=1 * MS, timeout_factor=5)
    for k in range(10):
        mon.observe(k * MS, k * MS)
        assert not mon.update(k * MS)
    last = 9 * MS
    assert mon.is_valid(last + 5 * MS)
    assert not mon.update(last + 5 * MS)
    assert not mon.is_valid(last + 5 * MS + 1)
    assert mon.update(last + 5 * MS + 1)  # the timeout event
    assert not mon.update(last + 50 * MS)  # counted once while silent
    assert mon.timeouts == 1 and mon.snapshot().timed_out
    mon.observe(last + 60 * MS, last + 60 * MS)  # sender back
    assert mon.is_valid(last + 60 * MS) and not mon.snapshot().timed_out
    mon.update(last + 100 * MS)
    assert mon.timeouts == 2


def test_armed_monitor_times_out_when_nothing_ever_arrives():
    mon = MessageMonitor("SENSOR_FRAME", period_ns=MS, timeout_factor=10)
    assert not mon.update(100 * MS)  # not armed: nothing expected yet
    mon.arm(100 * MS)
    assert not mon.update(110 * MS)
    assert mon.update(111 * MS)


def test_queries_do_not_change_state():
    mon = MessageMonitor("X", period_ns=MS, timeout_factor=2)
    mon.observe(0, 0)
    for _ in range(3):
        assert not mon.is_valid(10 * MS)
        mon.snapshot()
    assert mon.timeouts == 0


def test_cycle_statistics_from_frame_timestamps():
    mon = MessageMonitor("X", period_ns=MS)
    stamps = [0, 1.0, 2.2, 2.9, 4.0]  # ms: intervals 1.0, 1.2, 0.7, 1.1
    for i, ts in enumerate(stamps):
        mon.observe(i * 7 * MS, int(ts * MS))  # arrival times deliberately unrelated
    snap = mon.snapshot()
    assert snap.frames == 5
    assert abs(snap.cycle_mean_s - 1.0e-3) < 1e-12
    assert abs(snap.cycle_min_s - 0.7e-3) < 1e-12 and abs(snap.cycle_max_s - 1.2e-3) < 1e-12
    assert abs(snap.rate_hz - 1000.0) < 1e-6
    import statistics

    assert abs(snap.cycle_std_s - statistics.stdev([1.0e-3, 1.2e-3, 0.7e-3, 1.1e-3])) < 1e-12


def test_event_message_never_times_out():
    mon = MessageMonitor("SHIFT_REQUEST", period_ns=None)
    mon.observe(0, 0)
    assert not mon.update(10**12)
    assert mon.timeouts == 0
