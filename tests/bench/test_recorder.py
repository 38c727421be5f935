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


def test_a_realtime_recorder_makes_its_copies_in_pieces_off_the_frames_path(tmp_path):
    """In realtime a full chunk is only cut when a frame is logged; its ASC lines, BLF objects, BLF
    containers and MF4 records are made a piece per copy_step (the loop's housekeeping), in order."""
    recorder = Recorder(tmp_path, lockstep=False)
    frames = [(can.Message(arbitration_id=0x100 + k % 16, data=k.to_bytes(4, "little"), is_extended_id=False),
               k * 1e-4, bool(k % 2)) for k in range(3000)]
    for msg, t, rx in frames[:640]:
        recorder.record(msg, t, rx)
    assert recorder.copies_pending() == 10 and recorder._blf is None  # nothing copied on the frames' path
    recorder.flush()  # the ASC lines of the pending chunks and of the columns, in order
    assert len(read_bus_log(tmp_path / "bus.asc").frames) == 640
    steps = 0
    for msg, t, rx in frames[640:]:
        recorder.record(msg, t, rx)
        if recorder.copies_pending():
            recorder.copy_step()
            steps += 1
    while recorder.copies_pending():
        recorder.copy_step()
        steps += 1
    assert steps >= 2 * (3000 // 64)  # BLF objects and MF4 records apart, at least
    recorder.close()
    reading = read_bus_log(tmp_path / "bus.asc")
    assert reading.complete
    assert [(f.arbitration_id, f.data, f.is_rx) for f in reading.frames] == \
        [(m.arbitration_id, bytes(m.data), rx) for m, _, rx in frames]
    blf = blf_relative(tmp_path / "bus.blf")
    assert [(m.arbitration_id, bytes(m.data), m.is_rx) for m in blf] == \
        [(m.arbitration_id, bytes(m.data), rx) for m, _, rx in frames]
    assert all(abs(m.timestamp - t) < 1e-6 for m, (_, t, _) in zip(blf, frames))


def test_realtime_chunks_waiting_for_copies_are_bounded_without_housekeeping(tmp_path):
    from bench.recorder import CHUNK_REALTIME, PENDING_CHUNKS_MAX

    recorder = Recorder(tmp_path, lockstep=False)
    n = CHUNK_REALTIME * (PENDING_CHUNKS_MAX + 3)
    for k in range(n):
        recorder.record(can.Message(arbitration_id=0x10, data=k.to_bytes(4, "little"), is_extended_id=False),
                        k * 1e-4, is_rx=True)
        assert recorder.copies_pending() <= PENDING_CHUNKS_MAX
    recorder.close()
    assert len(blf_relative(tmp_path / "bus.blf")) == n
