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


def _mixed_frames(n: int) -> list[tuple[can.Message, float, bool]]:
    """Classic and CAN FD frames of every kind the recorder logs: 11- and 29-bit, empty, full, Rx and Tx, BRS."""
    out = []
    for k in range(n):
        fd = k % 5 == 3
        length = (0, 1, 8, 12, 64)[k % 5] if fd else k % 9
        msg = can.Message(arbitration_id=(0x1ABCDE00 + k % 7) if k % 3 == 0 else 0x100 + k % 16,
                          data=bytes((k + j) % 256 for j in range(length)), is_extended_id=k % 3 == 0, is_fd=fd,
                          bitrate_switch=fd and k % 2 == 0)
        out.append((msg, (k // 3) * 1e-4 + (k % 3) * 1.7e-7, k % 4 != 1))
    return out


def test_the_logs_are_byte_for_byte_what_python_cans_writers_write(tmp_path):
    from datetime import datetime, timezone

    from bench.recorder import _ASCWriter

    epoch = datetime(2000, 1, 1, 12, 0, 0, 250000, tzinfo=timezone.utc)
    frames = _mixed_frames(9000)  # more than two lockstep chunks
    (tmp_path / "run").mkdir()
    recorder = Recorder(tmp_path / "run", lockstep=True, log_epoch=epoch, fd=True)
    recorder.start_clock()
    for k, (msg, t, is_rx) in enumerate(frames):
        recorder.record(msg, t, is_rx)
        if k % 777 == 0:
            recorder.flush()  # lines written mid-chunk, the rest after
    recorder.close()

    ref = tmp_path / "ref"
    ref.mkdir()
    with open(ref / "bus.asc", "w", encoding="ascii", newline="\n") as file:
        asc = _ASCWriter(file)
        asc.write_header(epoch)
        blf = can.BLFWriter(str(ref / "bus.blf"))
        blf.start_timestamp = 0.0
        for msg, t, is_rx in frames:  # python-can's own writers, message by message
            out = can.Message(timestamp=t, arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                              is_extended_id=msg.is_extended_id, is_fd=msg.is_fd,
                              bitrate_switch=msg.bitrate_switch, is_rx=is_rx, channel=0)
            can.ASCWriter.on_message_received(asc, out)
            can.BLFWriter.on_message_received(blf, out)
        asc.stop()
        blf.start_timestamp, blf.stop_timestamp = epoch.timestamp(), epoch.timestamp() + frames[-1][1]
        blf.stop()
    assert (tmp_path / "run" / "bus.asc").read_bytes() == (ref / "bus.asc").read_bytes()
    assert (tmp_path / "run" / "bus.blf").read_bytes() == (ref / "bus.blf").read_bytes()
    reading = read_bus_log(tmp_path / "run" / "bus.asc")
    assert reading.complete and len(reading.frames) == len(frames)


def test_a_flush_puts_every_frame_so_far_in_the_log_before_its_chunk_is_full(tmp_path):
    recorder = Recorder(tmp_path, lockstep=True)
    frames = _mixed_frames(100)
    for msg, t, is_rx in frames:
        recorder.record(msg, t, is_rx)
    recorder.flush()
    reading = read_bus_log(tmp_path / "bus.asc")  # what a SIGKILL now would leave
    assert not reading.complete and len(reading.frames) == 100
    assert [(f.arbitration_id, f.data, f.is_rx, f.is_fd) for f in reading.frames] == \
        [(m.arbitration_id, bytes(m.data), is_rx, m.is_fd) for m, _, is_rx in frames]
    recorder.close()
    assert read_bus_log(tmp_path / "bus.asc").complete
