"""AUTOSAR E2E protection for every profile the ``autosar-e2e`` package implements: 1, 2, 4, 5, 6, 7, 11.

The CRCs are the library's (its C implementation of the AUTOSAR E2E library); this module adds what
a bench needs around them: the header layout of each profile (where the counter, CRC, length and
data ID sit, as the library writes them), a sender that stamps counter and CRC into a
preallocated frame buffer, and a receiver that checks each frame and reports AUTOSAR's status
names (OK, REPEATED, WRONGSEQUENCE, ERROR, OKSOMELOST, NONEWDATA) with the counts the monitors
keep (CRC errors, repeated counters, jumps and lost frames, separately).

Layouts (``o`` is the header's byte offset, ``offset_bits / 8``; multi-byte fields are
big-endian except profile 5's CRC, as the library writes them):

========  ===========================================================  =============  =========
profile   header                                                       counter        data ID
========  ===========================================================  =============  =========
1, 11     byte o: CRC-8 (0x1D); low nibble of byte o+1: counter         0..14          16 bit
          (NIBBLE mode: high nibble of byte o+1: data ID bits 8..11)
2         byte 0: CRC-8H2F (0x2F); low nibble of byte 1: counter        0..15          list of 16
4         bytes o..o+11: length 16, counter 16, data ID 32, CRC-32P4    0..65535       32 bit
5         bytes o..o+1: CRC-16 (little-endian); byte o+2: counter       0..255         16 bit
6         bytes o..o+4: CRC-16, length 16, counter 8                    0..255         16 bit
7         bytes o..o+19: CRC-64, length 32, counter 32, data ID 32      0..2**32-1     32 bit
========  ===========================================================  =============  =========

The library fixes profile 1's and 11's counter right after the CRC byte, and profile 2's header
at byte 0; a configuration asking for another placement is refused.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import partial
from typing import Callable

import numpy as np

from e2e import p01, p02, p04, p05, p06, p07, p11

from hil_common.e2e import E2ECounters
from hil_common.errors import E2EError

#: the sender's state array (int64, :attr:`E2ESender.state`): the last counter sent, frozen
S_COUNTER, S_FROZEN = 0, 1
#: the receiver's state array (int64, :attr:`E2EReceiver.state`): the last counter accepted (-1: none
#: yet), CRC errors since the last good frame, frames lost at the last jump
R_LAST, R_REJECTED, R_LOST = 0, 1, 2
#: the statuses the compiled check (hil_common.frame_kernel.check_frame) returns, as integers
ST_OK, ST_OKSOMELOST, ST_REPEATED, ST_WRONGSEQUENCE, ST_ERROR = range(5)


class E2ECheckStatus(enum.Enum):
    """AUTOSAR's check status of one reception (E2E_PXXCheckStatusType)."""

    OK = "OK"  #: CRC good, counter advanced by one (or the first frame)
    REPEATED = "REPEATED"  #: CRC good, same counter as the previous frame: stale, rejected
    WRONGSEQUENCE = "WRONGSEQUENCE"  #: CRC good, counter jumped more than max_delta_counter: rejected
    ERROR = "ERROR"  #: CRC, length or data ID wrong: rejected
    OKSOMELOST = "OKSOMELOST"  #: CRC good, some frames lost (jump within max_delta_counter): accepted
    NONEWDATA = "NONEWDATA"  #: no frame arrived in the receiver's cycle

    @property
    def accepted(self) -> bool:
        """True when the frame's data may be used."""
        return self in (E2ECheckStatus.OK, E2ECheckStatus.OKSOMELOST)


@dataclass(frozen=True)
class ProfileSpec:
    """What is fixed for one profile (AUTOSAR E2E library, as ``autosar-e2e`` implements it)."""

    number: int
    header_bytes: int  #: bytes of the header from its offset
    counter_modulo: int  #: number of counter values (the counter wraps to 0)
    data_id_bits: int  #: 0 for profile 2 (a list of 16 8-bit data IDs)
    modes: tuple[str, ...]  #: data ID inclusion modes ("BOTH": every data ID bit, the only one of 2, 4-7)
    movable: bool  #: the library takes a header offset
    crc: str


PROFILES: dict[int, ProfileSpec] = {
    1: ProfileSpec(1, 2, 15, 16, ("BOTH", "ALT", "LOW", "NIBBLE"), True, "CRC-8 SAE J1850 (0x1D)"),
    2: ProfileSpec(2, 2, 16, 0, ("BOTH",), False, "CRC-8H2F (0x2F)"),
    4: ProfileSpec(4, 12, 1 << 16, 32, ("BOTH",), True, "CRC-32P4 (0xF4ACFB13)"),
    5: ProfileSpec(5, 3, 1 << 8, 16, ("BOTH",), True, "CRC-16 CCITT-FALSE (0x1021)"),
    6: ProfileSpec(6, 5, 1 << 8, 16, ("BOTH",), True, "CRC-16 CCITT-FALSE (0x1021)"),
    7: ProfileSpec(7, 20, 1 << 32, 32, ("BOTH",), True, "CRC-64 (0x42F0E1EBA9EA3693)"),
    11: ProfileSpec(11, 2, 15, 16, ("BOTH", "NIBBLE"), True, "CRC-8 SAE J1850 (0x1D)"),
}
_P01_MODES = {"BOTH": p01.E2E_P01_DATAID_BOTH, "ALT": p01.E2E_P01_DATAID_ALT, "LOW": p01.E2E_P01_DATAID_LOW,
              "NIBBLE": p01.E2E_P01_DATAID_NIBBLE}
_P11_MODES = {"BOTH": p11.E2E_P11_DATAID_BOTH, "NIBBLE": p11.E2E_P11_DATAID_NIBBLE}
DEFAULT_MAX_DELTA_COUNTER = 14  #: a jump of up to 14 counts is OKSOMELOST (the 4-bit profiles' whole cycle)


@dataclass(frozen=True)
class E2ESettings:
    """The E2E protection of one message, resolved and checked against its frame length."""

    profile: int
    data_id: int  #: 0 for profile 2
    length: int  #: protected bytes from the frame's start (the library's ``length``)
    offset_bits: int = 0  #: bit offset of the header
    data_id_mode: str = "BOTH"
    data_id_list: tuple[int, ...] = ()  #: profile 2 only: 16 data IDs, one per counter value
    max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER
    source: str = ""  #: where the settings came from ("mapping", "ARXML", "DBC attributes", ...)

    @property
    def spec(self) -> ProfileSpec:
        return PROFILES[self.profile]

    @property
    def offset(self) -> int:
        """The header's byte offset."""
        return self.offset_bits // 8

    @property
    def crc_byte(self) -> int:
        """The frame byte holding the CRC's first byte (profile 4's CRC follows length, counter, data ID)."""
        return self.offset + 8 if self.profile == 4 else self.offset

    def header_bits(self) -> frozenset[int]:
        """Frame bits (byte * 8 + bit, bit 0 the byte's LSB) the protection writes."""
        o = self.offset
        if self.profile in (1, 2, 11):
            bits = set(range(8 * o, 8 * o + 12))
            if self.data_id_mode == "NIBBLE":
                bits |= set(range(8 * o + 12, 8 * o + 16))
            return frozenset(bits)
        return frozenset(range(8 * o, 8 * (o + self.spec.header_bytes)))

    def problems(self, frame_length: int) -> list[str]:
        """What is wrong with these settings for a frame of ``frame_length`` bytes (empty: nothing)."""
        spec, out = self.spec, []
        if self.data_id_mode not in spec.modes:
            out.append(f"data ID mode {self.data_id_mode!r} is not one of profile {self.profile}'s {list(spec.modes)}")
        if self.offset_bits % 8:
            out.append(f"header offset {self.offset_bits} bits is not a whole byte")
        if self.offset_bits and not spec.movable:
            out.append(f"profile {self.profile}'s header sits at byte 0 (the autosar-e2e library takes no offset), "
                       f"got offset {self.offset_bits} bits")
        if not 0 < self.length <= frame_length:
            out.append(f"protected length {self.length} bytes is not within the frame's 1..{frame_length} bytes")
        elif self.offset + spec.header_bytes > self.length:
            out.append(f"the {spec.header_bytes}-byte profile {self.profile} header at byte {self.offset} does not "
                       f"fit in the protected {self.length} bytes")
        if self.profile == 2:
            if len(self.data_id_list) != 16 or not all(0 <= d <= 0xFF for d in self.data_id_list):
                out.append(f"profile 2 needs a data ID list of 16 values 0..255, got {list(self.data_id_list)}")
        else:
            top = (1 << spec.data_id_bits) - 1
            if self.data_id_mode == "NIBBLE":
                top = 0x0FFF
            if not 0 <= self.data_id <= top:
                out.append(f"data ID {self.data_id:#x} is outside 0..{top:#x}")
        if not 1 <= self.max_delta_counter < spec.counter_modulo:
            out.append(f"max_delta_counter {self.max_delta_counter} is not within 1..{spec.counter_modulo - 1}")
        return out

    def describe(self) -> str:
        """One line for tables: profile, data ID, header offset, protected length."""
        ident = f"ids {list(self.data_id_list)}" if self.profile == 2 else f"id 0x{self.data_id:04X}"
        mode = f" {self.data_id_mode}" if self.profile in (1, 11) else ""
        return f"P{self.profile:02d} {ident}{mode} @byte {self.offset} len {self.length}"


def _counter_access(settings: E2ESettings) -> tuple[Callable[[bytes], int], Callable[[bytearray, int], None]]:
    """Read and write the counter where the library keeps it."""
    o, p = settings.offset, settings.profile
    if p in (1, 2, 11):
        i = 1 if p == 2 else o + 1

        def read(data, i=i):
            return data[i] & 0x0F

        def write(buf, c, i=i):
            buf[i] = (buf[i] & 0xF0) | c
        return read, write
    i, width = {4: (o + 2, 2), 5: (o + 2, 1), 6: (o + 4, 1), 7: (o + 12, 4)}[p]

    def read_wide(data, i=i, j=i + width):
        return int.from_bytes(data[i:j], "big")

    def write_wide(buf, c, i=i, j=i + width, width=width):
        buf[i:j] = c.to_bytes(width, "big")
    return read_wide, write_wide


def _library(settings: E2ESettings) -> tuple[Callable[[bytearray], None], Callable[[bytes], bool], bool]:
    """The library's protect and check, bound to the settings (``functools.partial``: no Python frame
    between a caller and the C code); and whether check needs a mutable buffer."""
    s, n, o = settings, settings.length, settings.offset
    if s.profile == 1:
        mode = _P01_MODES[s.data_id_mode]
        return (partial(p01.e2e_p01_protect, data_id=s.data_id, data_id_mode=mode, length=n, offset=o,
                        increment_counter=False),
                partial(p01.e2e_p01_check, data_id=s.data_id, data_id_mode=mode, length=n, offset=o), True)
    if s.profile == 11:
        mode = _P11_MODES[s.data_id_mode]
        return (partial(p11.e2e_p11_protect, data_id=s.data_id, data_id_mode=mode, length=n, offset=o,
                        increment_counter=False),
                partial(p11.e2e_p11_check, data_id=s.data_id, data_id_mode=mode, length=n, offset=o), True)
    if s.profile == 2:
        ids = bytes(s.data_id_list)
        return (partial(p02.e2e_p02_protect, data_id_list=ids, length=n, increment_counter=False),
                partial(p02.e2e_p02_check, data_id_list=ids, length=n), False)
    module = {4: p04, 5: p05, 6: p06, 7: p07}[s.profile]
    protect = getattr(module, f"e2e_p{s.profile:02d}_protect")
    check = getattr(module, f"e2e_p{s.profile:02d}_check")
    return (partial(protect, data_id=s.data_id, length=n, offset=o, increment_counter=False),
            partial(check, data_id=s.data_id, length=n, offset=o), False)


def _checked(settings: E2ESettings, frame_length: int) -> E2ESettings:
    if settings.profile not in PROFILES:
        raise E2EError(f"E2E profile {settings.profile!r} is not one of {sorted(PROFILES)}")
    problems = settings.problems(frame_length)
    if problems:
        raise E2EError(f"E2E profile {settings.profile}: " + "; ".join(problems))
    return settings


class E2ESender:
    """Sender side: stamps the next counter and the CRC (and length, data ID) into a frame buffer.

    Args:
        settings: the message's protection.
        frame_length: the frame's length in bytes.
    """

    def __init__(self, settings: E2ESettings, frame_length: int):
        self.settings = _checked(settings, frame_length)
        self.modulo = settings.spec.counter_modulo
        #: the last counter sent and the frozen flag, in the layout the compiled encoder
        #: (hil_common.frame_kernel.encode_frame) stamps profile 1's header with
        self.state = np.zeros(2, np.int64)  # S_COUNTER, S_FROZEN
        self.counter = self.modulo - 1  #: the last counter sent; the first frame carries 0
        self.frozen = False  #: every frame repeats the last counter (see :meth:`freeze`)
        _, self._write_counter = _counter_access(settings)
        self._protect, _, _ = _library(settings)

    @property
    def counter(self) -> int:
        """The last counter sent."""
        return int(self.state[S_COUNTER])

    @counter.setter
    def counter(self, value: int) -> None:
        self.state[S_COUNTER] = value

    @property
    def frozen(self) -> bool:
        """Every frame repeats the last counter (see :meth:`freeze`)."""
        return bool(self.state[S_FROZEN])

    @frozen.setter
    def frozen(self, value: bool) -> None:
        self.state[S_FROZEN] = bool(value)

    def freeze(self) -> None:
        """From now on every frame repeats the last counter, with a valid CRC over its new data (a fault)."""
        self.frozen = True

    def release(self) -> None:
        """The counter advances again, from the value it was frozen at."""
        self.frozen = False

    def protect(self, buf: bytearray, counter: int | None = None) -> int:
        """Protect ``buf`` in place with the next counter (or ``counter``); returns the counter written."""
        if counter is None:
            if not self.frozen:
                self.counter = (self.counter + 1) % self.modulo
            counter = self.counter
        self._write_counter(buf, counter)
        self._protect(buf)
        return counter


@dataclass
class E2EReceiver:
    """Receiver side: checks CRC (length, data ID) and counter sequence of each frame.

    Args:
        settings: the message's protection.
        frame_length: the frame's length in bytes.
    """

    settings: E2ESettings
    frame_length: int
    counters: E2ECounters = field(default_factory=E2ECounters)

    def __post_init__(self):
        _checked(self.settings, self.frame_length)
        #: the last counter accepted (-1: none yet), the frames rejected for their CRC since the last good
        #: one, the frames lost at the last jump: the layout the compiled check
        #: (hil_common.frame_kernel.check_frame) keeps the sequence in
        self.state = np.array([-1, 0, 0], np.int64)  # R_LAST, R_REJECTED, R_LOST
        self.modulo = self.settings.spec.counter_modulo
        self._read_counter, _ = _counter_access(self.settings)
        _, self._check, mutable = _library(self.settings)
        self._scratch = bytearray(self.frame_length) if mutable else None

    @property
    def last_counter(self) -> int | None:
        """The counter of the last frame accepted (None before the first)."""
        last = int(self.state[R_LAST])
        return None if last < 0 else last

    @last_counter.setter
    def last_counter(self, value: int | None) -> None:
        self.state[R_LAST] = -1 if value is None else value

    @property
    def _rejected_since_ok(self) -> int:
        return int(self.state[R_REJECTED])

    @_rejected_since_ok.setter
    def _rejected_since_ok(self, value: int) -> None:
        self.state[R_REJECTED] = value

    def record(self, status: int) -> E2ECheckStatus:
        """Count a status the compiled check returned (:data:`ST_OK` ...), as :meth:`check` does."""
        c = self.counters
        if status == ST_OK:
            c.ok += 1
            return E2ECheckStatus.OK
        if status == ST_REPEATED:
            c.repeated += 1
            return E2ECheckStatus.REPEATED
        if status == ST_ERROR:
            c.crc_errors += 1
            return E2ECheckStatus.ERROR
        c.jumps += 1
        c.lost_frames += int(self.state[R_LOST])
        if status == ST_WRONGSEQUENCE:
            c.wrong_sequence += 1
            return E2ECheckStatus.WRONGSEQUENCE
        return E2ECheckStatus.OKSOMELOST

    def check(self, data: bytes | bytearray) -> E2ECheckStatus:
        """Check one received frame and update the counts."""
        if len(data) != self.frame_length:
            return self._error()
        if self._scratch is not None:  # the library's profile 1/11 check wants a mutable buffer
            self._scratch[:] = data
            data = self._scratch
        if not self._check(data):
            return self._error()
        counter = self._read_counter(data)
        previous, self.last_counter = self.last_counter, counter
        if previous is None:
            self.counters.ok += 1
            return E2ECheckStatus.OK
        delta = (counter - previous) % self.modulo
        if delta == 0:
            self.counters.repeated += 1
            return E2ECheckStatus.REPEATED
        lost = delta - 1 - self._rejected_since_ok  # frames rejected for their CRC were not lost
        self._rejected_since_ok = 0
        if lost <= 0:
            self.counters.ok += 1
            return E2ECheckStatus.OK
        self.counters.jumps += 1
        self.counters.lost_frames += lost
        if delta > self.settings.max_delta_counter:
            self.counters.wrong_sequence += 1
            return E2ECheckStatus.WRONGSEQUENCE
        return E2ECheckStatus.OKSOMELOST

    def no_new_data(self) -> E2ECheckStatus:
        """The receiver's cycle passed without a frame: counted, NONEWDATA."""
        self.counters.no_new_data += 1
        return E2ECheckStatus.NONEWDATA

    def _error(self) -> E2ECheckStatus:
        self.counters.crc_errors += 1
        self._rejected_since_ok += 1
        return E2ECheckStatus.ERROR
