"""Block encoding of fixed-layout JSON messages straight into MCAP message records.

A control step of the dual-arm robot logs a few messages whose JSON text differs from step to
step only in its numbers: ``{"t":0.005,"q":{"base_x":0.1,...},...}``. Building a dict per
message and encoding it costs more than the physics step. Here the text between the numbers
(the *pieces*) is fixed once per layout, the numbers of a block of rows are formatted by one
``orjson.dumps`` of a 2-D array (the same shortest round-trip formatting orjson gives a Python
float; NaN and inf become ``null`` in both), and one numba kernel splices numbers and pieces
and frames each message as an MCAP ``Message`` record (opcode, length, channel id, sequence,
log time, publish time, data). The result is byte-for-byte the record
:meth:`tsrsim.mcaplog.LogWriter.write` makes of the equivalent dict (tests/test_rowenc.py).

Skeletons describe a message: nested dicts and lists whose number leaves are :data:`NUM`;
other leaves (strings, booleans, integers) are fixed text.
"""
from __future__ import annotations

import numba
import numpy as np
import orjson


class _Num:
    def __repr__(self) -> str:
        return "NUM"


NUM = _Num()
"""A number's place in a message skeleton."""

_HEAD = 31  # opcode u8, record length u64, channel u16, sequence u32, log_time u64, publish_time u64


def _pieces(skeleton) -> tuple[list[bytes], int]:
    parts: list[bytes] = []
    cur = bytearray()

    def walk(obj):
        nonlocal cur
        if obj is NUM:
            parts.append(bytes(cur))
            cur = bytearray()
        elif isinstance(obj, dict):
            cur += b"{"
            for i, (k, v) in enumerate(obj.items()):
                if not isinstance(k, str):
                    raise TypeError(f"skeleton key {k!r}: expected a string")
                cur += (b"," if i else b"") + orjson.dumps(k) + b":"
                walk(v)
            cur += b"}"
        elif isinstance(obj, (list, tuple)):
            cur += b"["
            for i, v in enumerate(obj):
                if i:
                    cur += b","
                walk(v)
            cur += b"]"
        else:
            cur += orjson.dumps(obj)

    walk(skeleton)
    parts.append(bytes(cur))
    return parts, len(parts) - 1


class RowTemplate:
    """The messages of one row: ``[(channel_id, skeleton), ...]``, numbers in skeleton order.

    ``n_numbers`` is the width of a row of values: the numbers of the first message, then of
    the second, and so on.
    """

    def __init__(self, messages):
        messages = list(messages)
        if not messages:
            raise ValueError("RowTemplate: no messages")
        pieces, counts, channels = [], [], []
        for channel_id, skeleton in messages:
            p, n = _pieces(skeleton)
            if n == 0:
                raise ValueError(f"RowTemplate: the message on channel {channel_id} has no number")
            pieces += p
            counts.append(n)
            channels.append(int(channel_id))
        if len(set(channels)) != len(channels):
            raise ValueError(f"RowTemplate: one message per channel (got channels {channels})")
        self.channels = np.array(channels, dtype=np.int64)
        self.counts = np.array(counts, dtype=np.int64)
        self.n_numbers = int(self.counts.sum())
        self.n_messages = len(channels)
        lengths = np.array([len(p) for p in pieces], dtype=np.int64)
        self._poff = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        self._pieces = np.frombuffer(b"".join(pieces), dtype=np.uint8).copy()
        self._fixed = int(lengths.sum())

    def encode(self, values: np.ndarray, log_times: np.ndarray, sequences: np.ndarray):
        """MCAP records of ``values`` (rows x n_numbers) at ``log_times`` (ns, one per row).

        ``sequences[j]`` is the last sequence number used on message j's channel; updated in
        place. Returns ``(records bytes, offsets)``: the offset of every message's record, in
        row order.
        """
        values = np.ascontiguousarray(values, dtype=np.float64)
        k = values.shape[0]
        if values.ndim != 2 or values.shape[1] != self.n_numbers:
            raise ValueError(f"values: expected shape (rows, {self.n_numbers}), got {values.shape}")
        text = np.frombuffer(orjson.dumps(values, option=orjson.OPT_SERIALIZE_NUMPY), dtype=np.uint8)
        out = np.empty(text.size + k * (self._fixed + _HEAD * self.n_messages), dtype=np.uint8)
        offsets = np.empty(k * self.n_messages, dtype=np.int64)
        times = np.ascontiguousarray(log_times, dtype=np.uint64)
        if times.shape != (k,):
            raise ValueError(f"log_times: expected shape ({k},), got {times.shape}")
        n = _encode(text, k, self.counts, self.channels, sequences, times, self._pieces, self._poff,
                    out, offsets)
        return out[:n].tobytes(), offsets


@numba.njit(cache=True)
def _put_le(out, pos, value, nbytes):
    for b in range(nbytes):
        out[pos + b] = (value >> (8 * b)) & 0xFF


@numba.njit(cache=True)
def _encode(text, k, counts, channels, seq, times, pieces, poff, out, offsets):
    p = 1  # after the outer '['
    o = 0
    m = counts.size
    for r in range(k):
        p += 1  # the row's '['
        piece = 0
        for j in range(m):
            start = o
            offsets[r * m + j] = start
            o += _HEAD
            for i in range(counts[j]):
                for q in range(poff[piece], poff[piece + 1]):
                    out[o] = pieces[q]
                    o += 1
                piece += 1
                while text[p] != 44 and text[p] != 93:  # ',' or ']'
                    out[o] = text[p]
                    o += 1
                    p += 1
                p += 1
            for q in range(poff[piece], poff[piece + 1]):
                out[o] = pieces[q]
                o += 1
            piece += 1
            seq[j] = (seq[j] + 1) & 0xFFFFFFFF
            t = times[r]
            out[start] = 5  # Opcode.MESSAGE
            _put_le(out, start + 1, o - start - 9, 8)
            _put_le(out, start + 9, channels[j], 2)
            _put_le(out, start + 11, seq[j], 4)
            _put_le(out, start + 15, t, 8)
            _put_le(out, start + 23, t, 8)
        p += 1  # ',' between rows, or the final ']'
    return o


def index_records(raw: np.ndarray):
    """(channel, log_time, offset) arrays of every Message record in a chunk's uncompressed
    bytes (``raw``: uint8). The kernels return no new arrays: boxing one runs Python code, which
    an interrupt could hit."""
    n = _count_records(raw)
    chan = np.empty(n, dtype=np.int64)
    ltime = np.empty(n, dtype=np.uint64)
    off = np.empty(n, dtype=np.int64)
    _fill_index(raw, chan, ltime, off)
    return chan, ltime, off


@numba.njit(cache=True)
def _count_records(raw):
    n = 0
    p = 0
    while p < raw.size:
        length = 0
        for b in range(8):
            length |= np.int64(raw[p + 1 + b]) << (8 * b)
        n += 1
        p += 9 + length
    return n


@numba.njit(cache=True)
def _fill_index(raw, chan, ltime, off):
    p = 0
    for i in range(chan.size):
        length = 0
        for b in range(8):
            length |= np.int64(raw[p + 1 + b]) << (8 * b)
        c = 0
        for b in range(2):
            c |= np.int64(raw[p + 9 + b]) << (8 * b)
        t = np.uint64(0)
        for b in range(8):
            t |= np.uint64(raw[p + 15 + b]) << np.uint64(8 * b)
        chan[i] = c
        ltime[i] = t
        off[i] = p
        p += 9 + length


# Load the compiled kernels now (from numba's cache after the first run): a first call made
# later would run numba's Python-level loading inside a log write, where an interrupt
# (Ctrl-C) would surface as a SystemError instead of KeyboardInterrupt.
index_records(np.zeros(0, dtype=np.uint8))
index_records(np.frombuffer(b"", dtype=np.uint8))  # chunks arrive as read-only buffers
RowTemplate([(0, [NUM])]).encode(np.zeros((1, 1)), np.zeros(1, dtype=np.uint64), np.zeros(1, dtype=np.int64))
