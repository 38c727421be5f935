"""A null-modem cable between two pseudo-terminals (what ``socat pty pty`` does), for the SLCAN test.

Run as ``python pty_bridge.py``: it opens two pseudo-terminal pairs in raw mode, prints the two
device paths (``/dev/pts/A /dev/pts/B``) on one line, then copies every byte written to one
device to the other until it is terminated. The kernel's slcan line discipline (``slcand``) sits
on one device, python-can's ``slcan`` interface (a node of the bench) opens the other: each side
sees the other as its serial SLCAN adapter. The bridge holds both devices open, so either side
may close and reopen its own without the other seeing a hang-up.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import tty


def main() -> int:
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    pairs = [os.openpty() for _ in range(2)]
    for _, slave in pairs:
        tty.setraw(slave)
    (a, a_slave), (b, b_slave) = pairs
    print(os.ttyname(a_slave), os.ttyname(b_slave), flush=True)
    peer = {a: b, b: a}
    while True:
        readable, _, _ = select.select([a, b], [], [])
        for fd in readable:
            try:
                data = os.read(fd, 65536)
            except OSError:  # EIO: nobody has the device open right now (the bridge still does: rare)
                continue
            view = memoryview(data)
            while view:
                view = view[os.write(peer[fd], view):]


if __name__ == "__main__":
    sys.exit(main())
