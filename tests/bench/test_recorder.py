"""The recorder: one log, one BLF copy, the same frames handed on, whatever the threads do."""

from __future__ import annotations

import threading

import can

from log_readers import blf_relative

from bench.recorder import Recorder, read_bus_log


def test_a_writer_thread_and_a_flusher_thread_leave_a_whole_log(tmp_path):
    handed: list = []  # what the recorder's sinks (the run's metrics) are handed
    recorder = Recorder(tmp_path, lockstep=False, sinks=[handed.append])
    stop = threading.Event()

    def flush():
        while not stop.is_set():
            recorder.flush()

    flusher = threading.Thread(target=flush)
    flusher.start()
    try:
        for k in range(20000):
            recorder.record(can.Message(arbitration_id=0x100 + k % 16, data=k.to_bytes(4, "little"),
                                        is_extended_id=False), k * 1e-4, is_rx=bool(k % 2))
    finally:
        stop.set()
        flusher.join()
    recorder.close()
    reading = read_bus_log(tmp_path / "bus.asc")
    assert reading.complete and len(reading.frames) == recorder.frames == len(handed) == 20000
    assert [(f.arbitration_id, f.data, f.is_rx) for f in reading.frames] == \
        [(f.arbitration_id, f.data, f.is_rx) for f in handed]
    blf = blf_relative(tmp_path / "bus.blf")
    assert [(m.arbitration_id, bytes(m.data)) for m in blf] == [(f.arbitration_id, f.data) for f in handed]
    assert all(abs(m.timestamp - f.t) < 1e-6 for m, f in zip(blf, handed))
    assert not (tmp_path / "bus.blf.part").exists()


def test_frames_after_close_are_counted_not_written(tmp_path):
    recorder = Recorder(tmp_path, lockstep=True)
    recorder.record(can.Message(arbitration_id=0x10, data=b"\0" * 8, is_extended_id=False), 0.0, is_rx=False)
    recorder.close()
    recorder.record(can.Message(arbitration_id=0x10, data=b"\0" * 8, is_extended_id=False), 0.001, is_rx=False)
    assert recorder.late_frames == 1 and recorder.frames == 1 and read_bus_log(tmp_path / "bus.asc").complete


def test_a_frame_stamped_before_time_zero_is_logged_at_zero_and_counted(tmp_path):
    recorder = Recorder(tmp_path, lockstep=False)
    recorder.record(can.Message(arbitration_id=0x10, data=b"\0" * 8, is_extended_id=False), -0.004, is_rx=True)
    recorder.close()
    reading = read_bus_log(tmp_path / "bus.asc")
    assert reading.complete and reading.frames[0].t == 0.0 and recorder.times_clamped == 1
