"""Hostile logs (issue 12, docs/decisions/0304): wrong-shape channels, a corrupt embedded model,
a chunk inflating to 200 MB, one bad chunk among good ones. Exit 2 with one line (or 0 with a
warning for a skipped chunk), bounded memory, no traceback."""
from __future__ import annotations

import struct
import time
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest

from _hostile import assert_one_line
from tsrsim.io.log import MAX_CHUNK_BYTES, RUN_EPOCH_NS, LogWriter, read_log


def _copy_header(src, dst: Path, *, attachments=None, channels=()):
    """A log at ``dst`` with ``src``'s metadata and attachments (some replaced), and the given
    ``(topic, messages)`` as JSON channels."""
    log = read_log(src)
    with LogWriter(dst) as w:
        for name, data in log.metadata.items():
            w.add_metadata(name, data)
        for name, data in {**log.attachments, **(attachments or {})}.items():
            w.add_attachment(name, data, log.attachment_media_types.get(name, "application/octet-stream"))
        ids = [w.channel(topic, "hostile.Wrong", {"type": "object"}) for topic, _ in channels]
        for i in range(max((len(m) for _, m in channels), default=0)):
            for cid, (_, messages) in zip(ids, channels):
                if i < len(messages):
                    w.write(cid, i * 5_000_000, messages[i])
    return dst


@pytest.mark.parametrize("command", ["summary", "plot", "replay"])
def test_a_wrong_shape_momentum_channel_is_one_line(tmp_path, cli, real_logs, command):
    bad = _copy_header(real_logs["detumble"], tmp_path / "wrong.mcap",
                       channels=[("/dual_arm/momentum", [{"L_z": "abc"}, {"x": [1, 2, 3]}]),
                                 ("/dual_arm/state", [{"q": 3}])])
    args = [command, bad] + (["--out", tmp_path / "figs"] if command == "plot" else [])
    code, _, err = cli(*args)
    assert code == 2, err
    assert_one_line(err)


def test_a_corrupt_embedded_model_is_one_line_in_replay(tmp_path, cli, real_logs):
    bad = _copy_header(real_logs["detumble"], tmp_path / "model.mcap",
                       attachments={"model.mjb": b"\x00garbage" * 100, "model.xml": b"<mujoco><bad"},
                       channels=[("/dual_arm/state", [{"t": 0.0}])])
    code, _, err = cli("replay", bad, "--verify")
    assert code == 2 and "model" in err
    assert_one_line(err)


def _chunk_record(compressed: bytes, declared: int, compression: str, t_ns: int) -> bytes:
    comp = compression.encode()
    body = (struct.pack("<QQQI", t_ns, t_ns, declared, 0) + struct.pack("<I", len(comp)) + comp
            + struct.pack("<Q", len(compressed)) + compressed)
    return struct.pack("<BQ", 0x06, len(body)) + body


def _zstd_zeros(n: int) -> bytes:
    import zstandard

    c = zstandard.ZstdCompressor(level=19).compressobj()
    block = bytes(1 << 20)
    return b"".join(c.compress(block) for _ in range(n >> 20)) + c.flush()


def _spliced(real: Path, record: bytes) -> bytes:
    """``real`` with ``record`` inserted before its second chunk."""
    from mcap.reader import make_reader

    data = real.read_bytes()
    with open(real, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    at = chunks[1].chunk_start_offset
    return data[:at] + record + data[at:]


@pytest.mark.parametrize("declared", ["honest", "lying"])
def test_a_chunk_inflating_to_200_MB_is_skipped_in_bounded_memory(tmp_path, cli, real_logs, declared):
    zeros = _zstd_zeros(200 << 20)
    assert len(zeros) < 100_000  # a small file, a 200 MB chunk
    size = 200 << 20 if declared == "honest" else 1000
    p = tmp_path / "bomb.mcap"
    p.write_bytes(_spliced(real_logs["detumble"], _chunk_record(zeros, size, "zstd", 1_700_000_000 * 10**9)))
    full = read_log(real_logs["detumble"]).load("/dual_arm/state")
    tracemalloc.start()
    t0 = time.perf_counter()
    with pytest.warns(UserWarning, match="damaged chunk"):
        log = read_log(p)
        got = log.load("/dual_arm/state")
    elapsed = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 50e6 and elapsed < 10, (peak, elapsed)
    assert got == full  # every real chunk is read
    (why,) = log.bad_chunks.values()
    assert ("declares" in why) if size > MAX_CHUNK_BYTES else ("decompresses to more" in why), why
    code, _, err = cli("summary", p)
    assert code == 0 and "damaged chunk" in err and "Traceback" not in err


def test_one_bad_chunk_does_not_hide_the_later_ones(tmp_path, real_logs):
    from mcap.reader import make_reader

    data = bytearray(real_logs["detumble"].read_bytes())
    with open(real_logs["detumble"], "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    c = chunks[1]
    data[c.chunk_start_offset + c.chunk_length - 20] ^= 0xFF
    for name, blob in (("indexed", bytes(data)), ("no_summary", bytes(data[:chunks[-1].chunk_start_offset
                                                                            + chunks[-1].chunk_length]))):
        p = tmp_path / f"{name}.mcap"
        p.write_bytes(blob)
        with pytest.warns(UserWarning, match="damaged chunk"):
            log = read_log(p)
            t, _ = log.series("/dual_arm/state", "q.base_x")
        assert log.truncated and len(log.bad_chunks) == 1
        t_ns = np.round(t * 1e9).astype(np.int64) + RUN_EPOCH_NS
        assert t_ns[-1] == chunks[-1].message_end_time  # the last chunk is read
        assert not np.any((t_ns >= c.message_start_time) & (t_ns <= c.message_end_time))  # the bad one skipped
        assert np.any(t_ns < c.message_start_time)


def test_a_crc_mismatch_inside_an_uncompressed_chunk_is_skipped(tmp_path, real_logs):
    raw = b"\x05" + struct.pack("<Q", 3) + b"abc"  # an unknown record type, well framed
    rec = _chunk_record(raw, len(raw), "", 1_700_000_000 * 10**9)
    rec = rec[:9 + 24] + struct.pack("<I", zlib.crc32(raw) ^ 1) + rec[9 + 28:]
    p = tmp_path / "crc.mcap"
    p.write_bytes(_spliced(real_logs["detumble"], rec))
    with pytest.warns(UserWarning, match="damaged chunk"):
        log = read_log(p)
        assert log.count("/dual_arm/state") == read_log(real_logs["detumble"]).count("/dual_arm/state")


# ------------------------------------------ messages checked against the log's own schemas
def _crafted(src, dst: Path, topic: str, schema: dict, messages: list) -> Path:
    """``src``'s metadata and attachments, and one JSON channel ``topic`` with ``schema``."""
    log = read_log(src)
    with LogWriter(dst) as w:
        for name, data in log.metadata.items():
            w.add_metadata(name, data)
        for name, data in log.attachments.items():
            w.add_attachment(name, data, log.attachment_media_types.get(name, "application/octet-stream"))
        cid = w.channel(topic, "hostile.Crafted", schema)
        for i, m in enumerate(messages):
            w.write(cid, i * 5_000_000, m)
    return dst


_NUMBERS = {"type": "object", "required": ["t", "L_z"],
            "properties": {"t": {"type": "number"}, "L_z": {"type": "number"}, "P": {"type": "array", "items": {"type": "number"}}}}
_CASES = {  # name: (system, topic, schema, messages, what the line says)
    "wrong_type": ("detumble", "/dual_arm/momentum", _NUMBERS, [{"t": 0.0, "L_z": 1.0}, {"t": 0.005, "L_z": "abc"}],
                   "message at t=0.005 s: field 'L_z' expected number, got str"),
    "missing_field": ("detumble", "/dual_arm/momentum", _NUMBERS, [{"t": 0.0}],
                      "message at t=0 s: field 'L_z' expected (required), got nothing"),
    "wrong_item": ("detumble", "/dual_arm/momentum", _NUMBERS, [{"t": 0.0, "L_z": 1.0, "P": [1.0, "x", 3.0]}],
                   "field 'P.1' expected number, got str"),
    "wrong_shape": ("detumble", "/dual_arm/momentum", {"type": "object"}, [{"t": [0.0, 1.0]}, {"t": 0.005}],
                    "message at t=0 s: field 't' expected a number, got list"),
    "tsr_missing_field": ("vbar_capture", "/tsr/state", {"type": "object"}, [{"x": 1.0}],
                          "message at t=0 s: field 't' expected a number, got nothing"),
    "tsr_wrong_type": ("vbar_capture", "/tsr/command", {"type": "object", "properties": {"T": {"type": "number"}}},
                       [{"t": 0.0, "T": "high"}], "field 'T' expected number, got str"),
}


@pytest.mark.parametrize("command", ["summary", "plot"])
@pytest.mark.parametrize("case", list(_CASES))
def test_a_message_its_schema_does_not_accept_is_named_in_one_line(tmp_path, cli, real_logs, monkeypatch, command, case):
    """Checked as the messages are decoded (not by the command line's last-resort catch-all,
    which is disabled here): the channel, the message's time, the field, expected and got."""
    import tsrsim.cli

    system, topic, schema, messages, says = _CASES[case]
    bad = _crafted(real_logs[system], tmp_path / "crafted.mcap", topic, schema, messages)
    monkeypatch.setattr(tsrsim.cli, "_LOG_READERS", ())  # no catch-all: a traceback would escape
    args = [command, bad] + (["--out", tmp_path / "figs"] if command == "plot" else [])
    code, _, err = cli(*args)
    assert code == 2, err
    assert_one_line(err)
    if command == "summary":
        assert f"channel {topic}" in err and says in err, err
    else:  # (plot names a field its figures need and the message lacks in its own words)
        assert topic in err and (says in err or "has no field" in err), err


def test_a_partial_log_whose_first_chunk_is_damaged_keeps_its_channels(tmp_path):
    """A killed run's ``.partial`` (no summary) with its first chunk bit-flipped: the channel
    definitions are outside the chunks (decision 0308), so the later chunks are read."""
    import signal
    import time as _time

    from mcap.exceptions import McapError
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    from _hostile import tsrsim_process

    out = tmp_path / "killed.mcap"
    proc = tsrsim_process("run", "detumble", "--duration", "3000", "--out", out, "--quiet")
    partial = Path(str(out) + ".partial")
    deadline = _time.monotonic() + 120
    while not (partial.exists() and partial.stat().st_size > 800_000) and _time.monotonic() < deadline:
        _time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    data = bytearray(partial.read_bytes())
    with open(partial, "rb") as f:
        stream = StreamReader(f, emit_chunks=True)
        starts, first = [], None
        try:
            for record in stream.records:
                if isinstance(record, Chunk):
                    starts.append(record)
                    if first is None:
                        first = f.tell()
        except McapError:  # (the killed run's last record is cut short)
            pass
    assert len(starts) >= 3, len(starts)
    data[first - 100] ^= 0xFF  # inside the first chunk's records
    damaged = tmp_path / "damaged.mcap.partial"
    damaged.write_bytes(bytes(data))
    with pytest.warns(UserWarning, match="damaged chunk"):
        log = read_log(damaged)
        t, _ = log.series("/dual_arm/state", "q.base_x")
    assert len(log.bad_chunks) == 1 and log.truncated
    t_ns = np.round(t * 1e9).astype(np.int64) + RUN_EPOCH_NS
    assert t_ns[0] > starts[0].message_end_time  # the first chunk's messages are gone ...
    assert t_ns[-1] >= starts[-2].message_end_time  # ... the later chunks are read
