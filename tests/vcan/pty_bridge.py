"""A null-modem cable between two pseudo-terminals (what ``socat pty pty`` does), for the SLCAN test.

Run as ``python pty_bridge.py``: it opens two pseudo-terminal pairs in raw mode, prints the two
device paths (``/dev/pts/A /dev/pts/B``) on one line, then copies every byte written to one
device to the other until it is terminated. The kernel's slcan line discipline (``slcand``) sits
on one device, python-can's ``slcan`` interface (a node of the bench) opens the other: each side
sees the other as its serial SLCAN adapter. The bridge holds both devices open, so either side
may close and reopen its own without the other seeing a hang-up.

The bridge never blocks in a read or a write: its ends are non-blocking, bytes a device cannot
take yet (nobody reads it) wait in the bridge, and past ``BACKLOG_MAX`` of them it stops reading
the other device (flow control, as a cable's), so SIGTERM always finds it in ``select`` and ends
it at once, without the interpreter's teardown.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import tty

BACKLOG_MAX = 65536  # bytes waiting for one device before the bridge stops reading the other


def main() -> int:
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    pairs = [os.openpty() for _ in range(2)]
    for master, slave in pairs:
        tty.setraw(slave)
        os.set_blocking(master, False)
    (a, a_slave), (b, b_slave) = pairs
    print(os.ttyname(a_slave), os.ttyname(b_slave), flush=True)
    peer = {a: b, b: a}
    pending = {a: bytearray(), b: bytearray()}  # bytes waiting to be written to each end
    while True:
        readable_wanted = [fd for fd in (a, b) if len(pending[peer[fd]]) < BACKLOG_MAX]
        writable_wanted = [fd for fd, data in pending.items() if data]
        readable, writable, _ = select.select(readable_wanted, writable_wanted, [])
        for fd in readable:
            try:
                pending[peer[fd]] += os.read(fd, 65536)
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:  # EIO: nobody has the device open right now (the bridge still does: rare)
                pass
        for fd in writable:
            try:
                del pending[fd][:os.write(fd, pending[fd])]
            except (BlockingIOError, InterruptedError):
                pass


if __name__ == "__main__":
    sys.exit(main())
