"""AUTOSAR E2E profile 1 protection and checking, written once for every node.

Layout (profile 1, data ID mode BOTH): byte 0 holds a CRC-8 with polynomial 0x1D (the SAE
J1850 polynomial), initial value 0x00 and no final XOR, computed over the data ID's low byte,
its high byte and bytes 1..n-1; the low nibble of byte 1 holds the alive counter 0..14.
The CRC itself comes from the ``autosar-e2e`` package (C implementation of the AUTOSAR
library). The data ID of each protected message is the DBC attribute ``E2EDataID``; the DBC
states the other parameters too (``E2EDataIDMode``, ``E2ECRCOffset``, ``E2ECounterOffset``,
``E2EDataLength``, ``E2ECRCPolynomial``, ``E2ECRCInitValue``, ``E2ECRCFinalXor``), and a
message whose attributes ask for anything else is refused.

Every other profile (2, 4, 5, 6, 7, 11), AUTOSAR's check statuses and E2E settings from a mapping
or an ARXML are in :mod:`hil_common.e2e_profiles`, which keeps its counts in :class:`E2ECounters`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from cantools.database.can import Message
from e2e.p01 import e2e_p01_check, e2e_p01_protect

from hil_common.contract import attribute
from hil_common.errors import E2EError

COUNTER_MODULO = 15  # profile 1 counters run 0..14; 15 is invalid

#: The profile 1 variant implemented here, as the DBC's E2E attributes state it.
IMPLEMENTED = {"E2EDataIDMode": "BOTH", "E2ECRCOffset": 0, "E2ECounterOffset": 8,
               "E2ECRCPolynomial": 0x1D, "E2ECRCInitValue": 0x00, "E2ECRCFinalXor": 0x00}


class E2EStatus(enum.Enum):
    """Outcome of checking one received frame."""

    OK = "ok"
    CRC_ERROR = "crc_error"  #: data rejected
    REPEATED = "repeated"  #: same counter as the previous frame; data rejected as stale
    JUMP = "jump"  #: counter skipped values (frames lost); data accepted, loss counted


@dataclass(frozen=True)
class E2EConfig:
    """Which messages are protected, from the DBC attributes ``E2EProfile`` and ``E2EDataID``."""

    profile: str
    data_id: int
    crc_signal: str  #: the signal at bits 0..7 (profile 1 layout)
    counter_signal: str  #: the signal at bits 8..11 (profile 1 layout)

    @classmethod
    def of(cls, message: Message) -> "E2EConfig | None":
        """The message's E2E configuration, or None for an unprotected message."""
        profile = attribute(message, "E2EProfile", "")
        if not profile:
            return None
        if profile != "P01":
            raise E2EError(f'message "{message.name}": E2E profile {profile!r} is not supported, expected "P01"')
        expected = dict(IMPLEMENTED, E2EDataLength=8 * message.length)
        for name, value in expected.items():
            got = attribute(message, name)
            if got is not None and got != value:
                raise E2EError(f'message "{message.name}": attribute {name} is {got!r}, but the E2E profile 1 '
                               f"implementation needs {value!r}")
        by_place = {(s.start, s.length): s.name for s in message.signals}
        try:
            crc, counter = by_place[(0, 8)], by_place[(8, 4)]
        except KeyError:
            raise E2EError(
                f'message "{message.name}": profile 1 needs an 8-bit CRC signal at bit 0 '
                "and a 4-bit counter signal at bit 8"
            ) from None
        return cls(profile, int(attribute(message, "E2EDataID")), crc, counter)


class E2EProtector:
    """Sender side: stamps counter and CRC into an encoded payload."""

    def __init__(self, config: E2EConfig):
        self.config = config
        self.counter = COUNTER_MODULO - 1  # first frame carries counter 0
        self.frozen = False  #: every frame repeats the last counter (see :meth:`freeze`)

    def next_counter(self) -> int:
        """Advance and return the counter for the next frame (the same one again while frozen)."""
        if not self.frozen:
            self.counter = (self.counter + 1) % COUNTER_MODULO
        return self.counter

    def freeze(self) -> None:
        """From now on every frame repeats the counter of the last one (a sender whose counter is stuck).

        The CRC is still computed over each frame's new data: what a receiver sees is a valid frame
        with a repeated counter (AUTOSAR REPEATED). A fault to inject, never a way to send.
        """
        self.frozen = True

    def release(self) -> None:
        """The counter advances again, from the value it was frozen at."""
        self.frozen = False

    def protect(self, payload: bytes | bytearray) -> bytearray:
        """Write the CRC over ``payload`` (whose counter nibble is already set); returns a copy."""
        data = bytearray(payload)
        e2e_p01_protect(data, self.config.data_id, length=len(data), increment_counter=False)
        return data


@dataclass
class E2ECounters:
    """Receiver-side error counts, kept separately as the contract asks."""

    ok: int = 0
    crc_errors: int = 0
    repeated: int = 0
    jumps: int = 0
    lost_frames: int = 0
    #: jumps beyond the receiver's max_delta_counter (AUTOSAR WRONGSEQUENCE; hil_common.e2e_profiles)
    wrong_sequence: int = 0
    #: receiver cycles without a frame (AUTOSAR NONEWDATA; hil_common.e2e_profiles)
    no_new_data: int = 0

    @property
    def errors(self) -> int:
        """All detected E2E errors (CRC, repeated counter, counter jump)."""
        return self.crc_errors + self.repeated + self.jumps


@dataclass
class E2EChecker:
    """Receiver side: verifies CRC and counter sequence of each frame."""

    config: E2EConfig
    counters: E2ECounters = field(default_factory=E2ECounters)
    last_counter: int | None = None
    _rejected_since_ok: int = 0  #: CRC errors since the last good frame (their counters are unknown)

    def check(self, data: bytes | bytearray) -> E2EStatus:
        """Check one frame and update the counts."""
        counter = data[1] & 0x0F
        if counter >= COUNTER_MODULO or not e2e_p01_check(bytearray(data), self.config.data_id, length=len(data)):
            self.counters.crc_errors += 1
            self._rejected_since_ok += 1
            return E2EStatus.CRC_ERROR
        previous, self.last_counter = self.last_counter, counter
        if previous is None:
            self.counters.ok += 1
            return E2EStatus.OK
        delta = (counter - previous) % COUNTER_MODULO
        if delta == 0:
            self.counters.repeated += 1
            return E2EStatus.REPEATED
        # frames rejected for their CRC account for part of the gap; only the rest was lost
        lost = delta - 1 - self._rejected_since_ok
        self._rejected_since_ok = 0
        if lost > 0:
            self.counters.jumps += 1
            self.counters.lost_frames += lost
            return E2EStatus.JUMP
        self.counters.ok += 1
        return E2EStatus.OK
