"""What the vcan tier's tests that capture with candump share."""

from __future__ import annotations

import time
from pathlib import Path

RCVLIST = Path("/proc/net/can/rcvlist_all")


def wait_until_listening(limit_s: float = 30.0) -> None:
    """Until a raw CAN socket is bound on a vcan interface (candump's), so no frame is sent before it listens."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if RCVLIST.exists() and "vcan" in RCVLIST.read_text():
            return
        time.sleep(0.1)
