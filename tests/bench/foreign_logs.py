"""A run's frames written as other tools write bus logs, for the log layer, report and export tests.

* :func:`write_candump`: python-can's ``CanutilsLogWriter`` (the ``candump -L`` form), at any
  epoch, optionally with wall-clock times that have nothing to do with a lockstep run's ticks
  (what ``candump -L`` captures of one);
* :func:`write_with_python_can`: any of python-can's writers by suffix (``can.Logger``), as
  ``python -m can.logger`` writes a capture;
* :func:`canoe_asc`: ASC in the form CANoe and CANalyzer write (``// version`` line, 12-hour date
  with "PM", ``Start of measurement``, chip status and statistic events, frame lines with
  ``Length = ... BitCount = ... ID = ...`` attributes, CR LF line ends); CANoe itself is not
  available here, so this follows Vector's documented ASC format.
"""

from __future__ import annotations

from pathlib import Path

import can

EPOCH = 1_765_432_100.0  #: 2025-12-11, a real-time capture's epoch


def messages(frames, epoch: float = 0.0, wall_clock: bool = False) -> list[can.Message]:
    """The frames as python-can messages at ``epoch + t`` (or at made-up wall-clock times)."""
    out, wall = [], epoch
    for k, f in enumerate(frames):
        if wall_clock:
            wall += 37e-6 + (k % 7) * 11e-6  # frames come as fast as the processes send them
        out.append(can.Message(timestamp=wall if wall_clock else epoch + f.t, arbitration_id=f.arbitration_id,
                               data=f.data, is_extended_id=False, is_rx=f.is_rx, channel=0))
    return out


def write_candump(path: Path, msgs: list[can.Message], channel: str = "vcan0") -> Path:
    with can.CanutilsLogWriter(str(path), channel=channel) as writer:
        for m in msgs:
            m.channel = channel if m.channel in (None, 0) else m.channel
            writer.on_message_received(m)
    return path


def write_with_python_can(path: Path, msgs: list[can.Message]) -> Path:
    with can.Logger(str(path)) as writer:
        for m in msgs:
            writer.on_message_received(m)
    return path


def canoe_asc(msgs: list[can.Message], *, extra_channel: list[can.Message] = (), relative: bool = False) -> bytes:
    """CANoe's form of an ASC log: the messages on channel 1 (``extra_channel`` on channel 2)."""
    lines = ["date Thu Dec 11 05:48:20.000 PM 2025", f"base hex  timestamps {'relative' if relative else 'absolute'}",
             "internal events logged", "// version 13.0.0", "Begin Triggerblock Thu Dec 11 05:48:20.000 PM 2025"]
    events = [(0.0, "Start of measurement"), (0.0, "CAN 1 Status:chip status error active"),
              (0.0, "CAN 2 Status:chip status error active")]
    events += [(m.timestamp, _canoe_frame(m, 1)) for m in msgs]
    events += [(m.timestamp, _canoe_frame(m, 1).replace(" Tx ", " TxRq", 1)) for m in msgs  # transmit requests
               if not m.is_rx and not m.is_error_frame]
    events += [(m.timestamp, _canoe_frame(m, 2)) for m in extra_channel]
    end = max((m.timestamp for m in msgs), default=0.0)
    events += [(t / 10, "1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 12.50%") for t in range(int(end * 10) + 1)]
    events.sort(key=lambda e: e[0])
    last = 0.0
    for t, text in events:
        shown = t - last if relative else t
        last = t
        lines.append(f"{shown:11.6f} {text}")
    lines.append("End TriggerBlock")
    return ("\r\n".join(lines) + "\r\n").encode("ascii")


def _canoe_frame(m: can.Message, channel: int) -> str:
    ident = f"{m.arbitration_id:X}" + ("x" if m.is_extended_id else "")
    direction = "Rx" if m.is_rx else "Tx"
    if m.is_error_frame:
        return f"{channel}  ErrorFrame"
    if m.is_remote_frame:
        return f"{channel}  {ident:<15} {direction}   r {m.dlc:X}  Length = 60000 BitCount = 47 ID = {m.arbitration_id}"
    data = " ".join(f"{b:02X}" for b in m.data)
    return (f"{channel}  {ident:<15} {direction}   d {len(m.data):X} {data}  Length = 228000 BitCount = 118 "
            f"ID = {m.arbitration_id}")


def with_lockstep_syncs(frames, tick_s: float) -> list:
    """The frames of a lockstep run whose nodes the bench hosted, as a run with node processes puts
    them on the bus: per tick, the frames the bench sends, LOCKSTEP_SYNC (tick, SENSE), the plant's
    frames, LOCKSTEP_SYNC (tick, ACT), the ECU's (what ``candump -L`` captures of such a run)."""
    from bench.recorder import Frame
    from hil_common.codec import Codec
    from hil_common.contract import BENCH, ECU, messages_sent_by
    from hil_common.enums import Phase

    codec = Codec()
    sync = codec["LOCKSTEP_SYNC"]
    tick_ns = round(tick_s * 1e9)
    senders = {m.frame_id: BENCH for m in messages_sent_by(BENCH, codec.db)}
    senders.update({m.frame_id: ECU for m in messages_sent_by(ECU, codec.db)})
    by_tick: dict[int, list] = {}
    for f in frames:
        by_tick.setdefault(round(f.t * 1e9 / tick_ns), []).append(f)
    out = []
    for tick in range(max(by_tick, default=-1) + 1):
        here = by_tick.get(tick, [])
        t = (tick * tick_ns) * 1e-9

        def sync_frame(phase):
            data = sync.encode({"SyncTick": tick, "SyncPhase": int(phase), "TickPeriod": tick_ns // 1000})
            return Frame(t, sync.frame_id, data, False)

        out += [f for f in here if senders.get(f.arbitration_id) == BENCH] + [sync_frame(Phase.SENSE)]
        out += [f for f in here if senders.get(f.arbitration_id) not in (BENCH, ECU)] + [sync_frame(Phase.ACT)]
        out += [f for f in here if senders.get(f.arbitration_id) == ECU]
    return out
