"""Compiled frame kernels: one call packs a bound message and stamps its E2E header, one call checks a
received frame's E2E header and unpacks it, range check included.

The per-frame path of the nodes spent most of its time in Python glue around small calls (the
generated packing, the E2E library's call, a dict of values); measured on the bench machine, the
generated Python packing of SENSOR_FRAME costs 1.7-3.5 us, the ``autosar-e2e`` protect call alone
0.7 us (its keyword arguments are parsed on every call), and one numba call with array arguments
about 0.5 us whatever it does. So the message's layout becomes a table (one row per signal:
where it sits, how it scales, its range) read by one compiled function, cached once for every
message of every catalogue.

The arithmetic is the generated code's (:mod:`hil_common.binding_codegen`), term for term and in
the same order, so the frames are bit-identical: ``round((v - offset) / scale)`` (Python's
``round`` rounds half to even, as ``np.rint``) to pack, ``gain * (raw * scale + offset) + offset`` to
unpack; ``tests/test_frame_kernel.py`` compares the two paths on every message of the catalogues.

The kernels carry frames of up to 8 bytes whose signals have finite ranges and values that a
float64 holds exactly (every classic frame of the suite's catalogues); anything else keeps the
generated Python path (:func:`carried` says which). E2E: profile 1 only (the project's
catalogues), computed here because the library's per-call cost was the problem (above); the CRC is
the library's CRC-8 (polynomial 0x1D, start 0, no final XOR, over the data ID bytes of the mode,
then every byte but the CRC's), checked against ``e2e.p01`` in the tests. Other profiles keep the
library (the kernel skips the header and the caller stamps or checks it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil_common.e2e_profiles import (R_LAST, R_LOST, R_REJECTED, S_COUNTER, S_FROZEN, ST_ERROR,
                                     ST_OK, ST_OKSOMELOST, ST_REPEATED, ST_WRONGSEQUENCE)
from hil_common.fastcodec import FieldLayout

MAX_BYTES = 8
MAX_SIGNALS = 62  #: signals per message (the clipped mask is one int64)
_EXACT_BITS, _EXACT = 52, float(1 << 53)  #: integers below 2**53 are exact in a float64

# A layout is one float64 array: row 0 the header (H_*), then one row per signal (E_* to encode, D_* to
# decode), then, for decoding, the enumerations' (ECU value, bench code) pairs, one per row. One
# array, not several: each argument of a compiled call costs ~60 ns to dispatch.
COLS = 17
(H_LENGTH, H_PROFILE, H_DATA_ID, H_MODE, H_E2E_LENGTH, H_OFFSET, H_MODULO, H_MAX_DELTA, H_SIGNALS, H_WORDS) = range(10)
#: H_WORDS..H_WORDS+7: the constant little- and big-endian words, 16 bits a column (exact in a float64)
# encode rows: one per driven signal, in the order the caller fills ``q``
(E_CONV, E_CONV_OFF, E_CONV_GAIN, E_MIN, E_MAX, E_IDENTITY, E_OFFSET, E_SCALE, E_LENGTH, E_SHIFT, E_BIG,
 E_SOURCE) = range(12)
#: E_SOURCE: where the row's value sits in ``q`` (-1: at the row's own index, what a gather filled)
# decode rows: one per bound quantity, in the order of ``out``
(D_KIND, D_CONV_OFF, D_CONV_GAIN, D_LO, D_HI, D_CHECK, D_IDENTITY, D_OFFSET, D_SCALE, D_LENGTH, D_SHIFT, D_BIG,
 D_SIGNED, D_ENUM_START, D_ENUM_COUNT) = range(15)
KIND_REAL, KIND_ENUM, KIND_COUNT = 0, 1, 2
MODES = {"BOTH": 0, "ALT": 1, "LOW": 2, "NIBBLE": 3}  #: e2e.p01's E2E_P01_DATAID_* values
# the E2E sender's and receiver's state arrays, and the statuses in the low 3 bits of what check_frame
# returns, are laid out where the state lives (hil_common.e2e_profiles); then the flags
STATUS_MASK = 7
F_OUT_OF_RANGE = 8  #: a quantity outside its signal's declared range
F_UNMAPPED = 16  #: an enumerated value without a bench name (the caller counts it)


def _crc8_table() -> np.ndarray:
    table = np.zeros(256, np.uint8)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[byte] = crc
    return table


_CRC8 = _crc8_table()


@njit(cache=True, nogil=True)
def _header(layout):
    """The E2E header's parameters: profile (1, or 0: none here), data ID, mode, protected length,
    byte offset, counter modulo, max delta counter."""
    h = layout[0]
    return (np.int64(h[H_PROFILE]), np.int64(h[H_DATA_ID]), np.int64(h[H_MODE]), np.int64(h[H_E2E_LENGTH]),
            np.int64(h[H_OFFSET]), np.int64(h[H_MODULO]), np.int64(h[H_MAX_DELTA]))


@njit(cache=True, nogil=True)
def p01_crc(data, data_id, mode, length, o, counter):
    """AUTOSAR profile 1's CRC of ``data`` (as e2e.p01 computes it: the data ID bytes of the mode, then
    every protected byte but the CRC byte)."""
    lo, hi = data_id & 0xFF, (data_id >> 8) & 0xFF
    crc = 0
    if mode == 0:  # BOTH
        crc = _CRC8[crc ^ lo]
        crc = _CRC8[crc ^ hi]
    elif mode == 2:  # LOW
        crc = _CRC8[crc ^ lo]
    elif mode == 1:  # ALT
        crc = _CRC8[crc ^ (lo if counter % 2 == 0 else hi)]
    else:  # NIBBLE: the low byte, then a zero byte
        crc = _CRC8[crc ^ lo]
        crc = _CRC8[crc]
    for k in range(o):
        crc = _CRC8[crc ^ data[k]]
    for k in range(o + 1, length):
        crc = _CRC8[crc ^ data[k]]
    return crc


@njit(cache=True, nogil=True)
def _word(h, first):
    w = np.uint64(0)
    for j in range(4):
        w |= np.uint64(h[first + j]) << np.uint64(16 * j)
    return w


@njit(cache=True, nogil=True)
def encode_frame(q, layout, buf, state):
    """Pack ``q`` (one value per signal row of ``layout``) into ``buf`` over the constant words, then
    stamp profile 1's header when the layout has one (counter and frozen flag in ``state``); returns
    the mask of the rows clipped to their range (bit i: row i)."""
    h = layout[0]
    n = np.int64(h[H_LENGTH])
    le = _word(h, H_WORDS)
    be = _word(h, H_WORDS + 4)
    clipped = 0
    for i in range(np.int64(h[H_SIGNALS])):
        row = layout[1 + i]
        v = q[i] if row[E_SOURCE] < 0.0 else q[np.int64(row[E_SOURCE])]
        if row[E_CONV] != 0.0:
            v = (v - row[E_CONV_OFF]) / row[E_CONV_GAIN]
        lo, hi = row[E_MIN], row[E_MAX]
        if not (lo <= v <= hi):
            clipped |= 1 << i
            if v != v:
                v = min(max(0.0, lo), hi)
            else:
                v = min(max(v, lo), hi)
        if row[E_IDENTITY] != 0.0:
            raw = np.int64(np.rint(v))
        else:
            raw = np.int64(np.rint((v - row[E_OFFSET]) / row[E_SCALE]))
        length = np.int64(row[E_LENGTH])
        bits = np.uint64(raw & ((np.int64(1) << length) - 1)) << np.uint64(row[E_SHIFT])
        if row[E_BIG] != 0.0:
            be |= bits
        else:
            le |= bits
    for k in range(n):
        buf[k] = np.uint8(((le >> np.uint64(8 * k)) | (be >> np.uint64(8 * (n - 1 - k)))) & np.uint64(0xFF))
    profile, data_id, mode, length, o, modulo, _ = _header(layout)
    if profile == 1:
        if state[S_FROZEN] == 0:
            state[S_COUNTER] = (state[S_COUNTER] + 1) % modulo
        counter = state[S_COUNTER]
        buf[o + 1] = (buf[o + 1] & 0xF0) | counter
        if mode == 3:  # NIBBLE: the data ID's bits 8..11 in the high nibble
            buf[o + 1] = (buf[o + 1] & 0x0F) | ((data_id >> 4) & 0xF0)
        buf[o] = p01_crc(buf, data_id, mode, length, o, counter)
    return clipped


@njit(cache=True, nogil=True)
def _e2e_status(data, layout, state):
    """Profile 1's check of one frame with the receiver's sequence logic (hil_common.e2e_profiles.E2EReceiver)."""
    _, data_id, mode, length, o, modulo, max_delta = _header(layout)
    counter = data[o + 1] & 0x0F
    good = counter <= 14
    if good and mode == 3:
        good = (data[o + 1] >> 4) == ((data_id >> 8) & 0x0F)
    if good:
        good = data[o] == p01_crc(data, data_id, mode, length, o, counter)
    if not good:
        state[R_REJECTED] += 1
        return ST_ERROR
    previous = state[R_LAST]
    state[R_LAST] = counter
    if previous < 0:
        return ST_OK
    delta = (counter - previous) % modulo
    if delta == 0:
        return ST_REPEATED
    lost = delta - 1 - state[R_REJECTED]
    state[R_REJECTED] = 0
    if lost <= 0:
        return ST_OK
    state[R_LOST] = lost
    if delta > max_delta:
        return ST_WRONGSEQUENCE
    return ST_OKSOMELOST


@njit(cache=True, nogil=True)
def check_frame(data, layout, state, out):
    """Check a received frame of the right length (profile 1's header when the layout has one, its
    receiver's sequence in ``state``) and unpack its quantities into ``out`` (one per signal row);
    returns the E2E status (low 3 bits; OK when not checked here) and the flags F_OUT_OF_RANGE,
    F_UNMAPPED. A rejected frame is not unpacked."""
    status = ST_OK
    if layout[0, H_PROFILE] == 1.0:
        status = _e2e_status(data, layout, state)
        if status != ST_OK and status != ST_OKSOMELOST:
            return status
    n = len(data)
    le = np.uint64(0)
    be = np.uint64(0)
    for k in range(n):
        b = np.uint64(data[k])
        le |= b << np.uint64(8 * k)
        be |= b << np.uint64(8 * (n - 1 - k))
    flags = 0
    for i in range(np.int64(layout[0, H_SIGNALS])):
        row = layout[1 + i]
        length = np.int64(row[D_LENGTH])
        word = be if row[D_BIG] != 0.0 else le
        raw = np.int64((word >> np.uint64(row[D_SHIFT])) & np.uint64((np.int64(1) << length) - 1))
        if row[D_SIGNED] != 0.0:
            sign = np.int64(1) << (length - 1)
            raw = (raw ^ sign) - sign
        if row[D_IDENTITY] != 0.0:
            physical = np.float64(raw)
        else:
            physical = raw * row[D_SCALE] + row[D_OFFSET]
        kind = row[D_KIND]
        if kind == KIND_REAL:
            v = row[D_CONV_GAIN] * physical + row[D_CONV_OFF]
        elif kind == KIND_ENUM:
            v = -1.0  # UNMAPPED
            start = np.int64(row[D_ENUM_START])
            for j in range(start, start + np.int64(row[D_ENUM_COUNT])):
                if layout[j, 0] == physical:
                    v = layout[j, 1]
                    break
            if v == -1.0:
                flags |= F_UNMAPPED
        else:
            v = np.float64(np.int64(physical))  # int(): towards zero
        out[i] = v
        if row[D_CHECK] != 0.0 and not (row[D_LO] <= v <= row[D_HI]):
            flags |= F_OUT_OF_RANGE
    return status | flags


#: what :func:`check_e2e_many` counts, by index: :meth:`hil_common.e2e_profiles.E2EReceiver.record`'s counters
(C_OK, C_REPEATED, C_CRC_ERRORS, C_JUMPS, C_LOST_FRAMES, C_WRONG_SEQUENCE) = range(6)


@njit(cache=True, nogil=True)
def check_e2e_many(payloads, layout, state, counts):
    """Profile 1's check of each row of ``payloads`` in turn (the receiver's sequence in ``state``),
    counted in ``counts`` as :meth:`hil_common.e2e_profiles.E2EReceiver.record` counts one status."""
    for i in range(payloads.shape[0]):
        status = _e2e_status(payloads[i], layout, state)
        if status == ST_OK:
            counts[C_OK] += 1
        elif status == ST_REPEATED:
            counts[C_REPEATED] += 1
        elif status == ST_ERROR:
            counts[C_CRC_ERRORS] += 1
        else:
            counts[C_JUMPS] += 1
            counts[C_LOST_FRAMES] += state[R_LOST]
            if status == ST_WRONGSEQUENCE:
                counts[C_WRONG_SEQUENCE] += 1


def e2e_layout(receiver) -> np.ndarray | None:
    """The layout :func:`check_e2e_many` checks ``receiver``'s frames with (an
    :class:`hil_common.e2e_profiles.E2EReceiver`), or None when the kernels do not check its
    profile or its frames are longer than :data:`MAX_BYTES`."""
    if receiver.settings.profile != 1 or receiver.frame_length > MAX_BYTES:
        return None
    return layout(header_row(receiver.frame_length, receiver.settings, 0), [])


def count_e2e(receiver, e2e_rows: np.ndarray, payloads: np.ndarray) -> None:
    """Check the frames ``payloads`` (rows of ``receiver.frame_length`` bytes or more) in turn with the
    layout ``e2e_rows`` (:func:`e2e_layout`), and add the statuses to ``receiver``'s counters."""
    counts = np.zeros(6, np.int64)
    check_e2e_many(payloads, e2e_rows, receiver.state, counts)
    c = receiver.counters
    ok, repeated, crc, jumps, lost, wrong = counts.tolist()
    c.ok += ok
    c.repeated += repeated
    c.crc_errors += crc
    c.jumps += jumps
    c.lost_frames += lost
    c.wrong_sequence += wrong


def _fits(f: FieldLayout) -> bool:
    """True when the kernels carry the field exactly: a finite range, and every raw value and every
    physical value it decodes to an integer a float64 holds exactly (what makes the float arithmetic
    here equal to the generated code's, which is exact integer arithmetic for integer scales)."""
    if f.length > _EXACT_BITS or not (math.isfinite(f.minimum) and math.isfinite(f.maximum)):
        return False
    scale, offset = (1, 0) if f.identity else (f.scale, f.offset)
    if not (1 << f.length) * abs(scale) + abs(offset) < _EXACT:
        return False
    # what the encoder rounds: a value clipped to the declared range, which may exceed the signal's bits
    return all(abs((bound - offset) / scale) < _EXACT for bound in (f.minimum, f.maximum))


def encode_row(f: FieldLayout, conv_offset: float = 0.0, conv_gain: float = 1.0, convert: bool = False,
               source: int = -1) -> list:
    """The encode row of field ``f`` (``convert``: its value is a quantity, (x - conv_offset) / conv_gain;
    ``source``: where the value sits in the value array, -1 at the row's own index)."""
    row = [0.0] * COLS
    row[E_SOURCE] = float(source)
    row[E_CONV], row[E_CONV_OFF], row[E_CONV_GAIN] = float(convert), float(conv_offset), float(conv_gain)
    row[E_MIN], row[E_MAX] = float(f.minimum), float(f.maximum)
    row[E_IDENTITY], row[E_OFFSET], row[E_SCALE] = float(f.identity), float(f.offset), float(f.scale)
    row[E_LENGTH], row[E_SHIFT], row[E_BIG] = float(f.length), float(f.shift), float(f.big_endian)
    return row


def header_row(length: int, settings, signals: int, words: tuple[int, int] = (0, 0)) -> list:
    """Row 0 of a layout: the frame's length, its E2E header (``settings``: an E2ESettings, or None;
    only profile 1 is stamped and checked in the kernels), the number of signal rows, the constant words."""
    row = [0.0] * COLS
    row[H_LENGTH], row[H_SIGNALS] = float(length), float(signals)
    if settings is not None and settings.profile == 1:
        row[H_PROFILE], row[H_DATA_ID], row[H_MODE] = 1.0, float(settings.data_id), float(MODES[settings.data_id_mode])
        row[H_E2E_LENGTH], row[H_OFFSET] = float(settings.length), float(settings.offset)
        row[H_MODULO], row[H_MAX_DELTA] = float(settings.spec.counter_modulo), float(settings.max_delta_counter)
    for k, word in enumerate(words):
        for j in range(4):
            row[H_WORDS + 4 * k + j] = float((word >> (16 * j)) & 0xFFFF)
    return row


def carried(fields: list[FieldLayout], length: int) -> bool:
    """True when the kernels can carry a message of ``length`` bytes with these fields."""
    return length <= MAX_BYTES and len(fields) <= MAX_SIGNALS and all(_fits(f) for f in fields)


def layout(header: list, rows: list[list]) -> np.ndarray:
    return np.array([header] + rows, dtype=np.float64).reshape(1 + len(rows), COLS)


_warm = False


def warm_up() -> None:
    """Run both kernels once on scratch frames (with the argument types of the nodes' calls), so that
    they are compiled, or loaded from numba's cache, when a node is built rather than at its first frame."""
    global _warm
    if _warm:
        return
    lay = layout(header_row(2, None, 1), [encode_row(FieldLayout("s", False, 0, 8, False, True, 1, 0, 0.0, 255.0))])
    lay[0, H_PROFILE], lay[0, H_E2E_LENGTH], lay[0, H_MODULO], lay[0, H_MAX_DELTA] = 1.0, 2.0, 15.0, 14.0
    buf = np.zeros(2, np.uint8)
    encode_frame(np.zeros(1), lay, buf, np.zeros(2, np.int64))
    check_frame(buf.tobytes(), lay, np.array([-1, 0, 0], np.int64), np.zeros(1))
    check_e2e_many(np.zeros((1, 8), np.uint8), lay, np.array([-1, 0, 0], np.int64), np.zeros(6, np.int64))
    _warm = True
