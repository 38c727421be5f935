"""What a shift request asks for: the kinds of shift and how the shift time T divides between them.

A full shift of time T opens over its first 0.45 T and closes over the remaining 0.55 T
(docs/model.md 8.1: r = x_open for 0 <= tau < 0.45); an "open" request is the first part alone,
a "close" request the second (docs/departures.md D15). The ECU serves the request, the bench
judges it, the dashboard follows it: all take the fractions from here.
"""

from __future__ import annotations

from hil_common.enums import ShiftCommand

SHIFT_KINDS = ("full", "open", "close")
OPEN_FRACTION = 0.45  #: a full shift opens over [0, 0.45 T); its closing command is at 0.45 T
CLOSE_FRACTION = 0.55  #: and closes over [0.45 T, T): a close request lasts 0.55 T
#: the length of each kind's movement, as a fraction of T
DURATION_FRACTION = {"full": 1.0, "open": OPEN_FRACTION, "close": CLOSE_FRACTION}
#: when the closing starts, as a fraction of T after the request (none for "open")
CLOSING_COMMAND_FRACTION = {"full": OPEN_FRACTION, "close": 0.0}
#: the ECU's reference settles over 0.3 T after the movement before the state machine moves on
SETTLE_FRACTION = 0.3

COMMAND_OF_KIND = {"full": ShiftCommand.FULL_SHIFT, "open": ShiftCommand.OPEN, "close": ShiftCommand.CLOSE}
KIND_OF_COMMAND = {int(c): k for k, c in COMMAND_OF_KIND.items()}

__all__ = ["SHIFT_KINDS", "OPEN_FRACTION", "CLOSE_FRACTION", "DURATION_FRACTION", "CLOSING_COMMAND_FRACTION",
           "SETTLE_FRACTION", "COMMAND_OF_KIND", "KIND_OF_COMMAND"]
