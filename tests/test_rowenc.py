"""Block-encoded rows (tsrsim.rowenc) give the bytes LogWriter.write gives the same dicts."""
from __future__ import annotations

import numpy as np
import pytest

from tsrsim import mcaplog
from tsrsim.rowenc import NUM, RowTemplate

NAMES = ("base_x", "base_y", "arm_a_1")


def _messages(row):
    """The dicts the skeletons below stand for, with ``row``'s numbers in order."""
    it = iter(row.tolist())
    a = {"t": next(it), "q": {n: next(it) for n in NAMES}, "tag": "fixed", "ok": True}
    b = {"P": [next(it), next(it), next(it)], "E": next(it), "n": 3}
    return a, b


SKELETONS = (
    {"t": NUM, "q": {n: NUM for n in NAMES}, "tag": "fixed", "ok": True},
    {"P": [NUM, NUM, NUM], "E": NUM, "n": 3},
)
WIDTH = 1 + len(NAMES) + 4


def _values(rng, k):
    v = rng.standard_normal((k, WIDTH)) * 10.0 ** rng.integers(-300, 300, size=(k, WIDTH))
    v[0, 1], v[1, 2], v[2, 3], v[3, 4] = np.nan, np.inf, -0.0, 5e-324  # null, null, -0.0, subnormal
    return v


def _write(path, rows, block: bool, chunk_size=4096):
    with mcaplog.LogWriter(path, chunk_size=chunk_size, flush_every_s=0.05) as log:
        ca = log.channel("/a", "A", {"type": "object"})
        cb = log.channel("/b", "B", {"type": "object"})
        t_ns = np.arange(len(rows), dtype=np.int64) * 5_000_000
        if block:
            tmpl = RowTemplate([(ca, SKELETONS[0]), (cb, SKELETONS[1])])
            for i in range(0, len(rows), 7):  # blocks of 7 rows
                log.write_rows(tmpl, t_ns[i:i + 7], rows[i:i + 7])
        else:
            for t, row in zip(t_ns, rows):
                a, b = _messages(row)
                log.write(ca, int(t), a)
                log.write(cb, int(t), b)
    return path


def _records(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.sequence, m.data) for _, ch, m in make_reader(f).iter_messages()]


def test_block_encoding_matches_dict_messages(tmp_path):
    """Every record (topic, log time, sequence, JSON bytes) equal, NaN/inf/-0/subnormal included;
    the chunk indexes of both files are valid (the mcap reader walks them)."""
    rows = _values(np.random.default_rng(1), 200)
    ref = _records(_write(tmp_path / "dict.mcap", rows, block=False))
    got = _records(_write(tmp_path / "rows.mcap", rows, block=True))
    assert len(ref) == 400
    assert got == ref
    log = mcaplog.read_log(tmp_path / "rows.mcap")
    t, e = log.series("/b", "E")
    assert t.size == 200
    np.testing.assert_array_equal(e, rows[:, -1])  # round trip of the shortest repr: exact


def test_template_checks():
    with pytest.raises(ValueError, match="one message per channel"):
        RowTemplate([(1, {"a": NUM}), (1, {"b": NUM})])
    with pytest.raises(ValueError, match="no number"):
        RowTemplate([(1, {"a": "x"})])
    tmpl = RowTemplate([(1, {"a": NUM})])
    with pytest.raises(ValueError, match="expected shape"):
        tmpl.encode(np.zeros((2, 2)), np.zeros(2, dtype=np.uint64), np.zeros(1, dtype=np.int64))


def test_write_rows_refuses_time_going_back(tmp_path):
    with mcaplog.LogWriter(tmp_path / "x.mcap") as log:
        c = log.channel("/a", "A", {"type": "object"})
        tmpl = RowTemplate([(c, {"t": NUM})])
        log.write_rows(tmpl, [10, 20], np.zeros((2, 1)))
        with pytest.raises(ValueError, match="non-decreasing"):
            log.write_rows(tmpl, [15], np.zeros((1, 1)))


def test_inserts_and_chunk_size_row_by_row(tmp_path):
    """Inserted messages land just before their row; small chunks are cut at row boundaries
    as write() cuts them at message boundaries (every record equal, several chunks)."""
    rows = _values(np.random.default_rng(2), 60)
    paths = {}
    for block in (False, True):
        path = tmp_path / f"{block}.mcap"
        with mcaplog.LogWriter(path, chunk_size=2048, flush_every_s=None) as log:
            ca = log.channel("/a", "A", {"type": "object"})
            cb = log.channel("/b", "B", {"type": "object"})
            cf = log.channel("/f", "F", {"type": "object"})
            t_ns = np.arange(len(rows), dtype=np.int64) * 5_000_000
            tmpl = RowTemplate([(ca, SKELETONS[0]), (cb, SKELETONS[1])])
            for i0 in range(0, len(rows), 25):
                inserts = [(i - i0, cf, {"frame": i}) for i in range(i0, min(i0 + 25, len(rows))) if i % 4 == 0]
                if block:
                    log.write_rows(tmpl, t_ns[i0:i0 + 25], rows[i0:i0 + 25], inserts)
                    continue
                for i in range(i0, min(i0 + 25, len(rows))):
                    if i % 4 == 0:
                        log.write(cf, int(t_ns[i]), {"frame": i})
                    a, b = _messages(rows[i])
                    log.write(ca, int(t_ns[i]), a)
                    log.write(cb, int(t_ns[i]), b)
        paths[block] = path
    assert _records(paths[True]) == _records(paths[False])
    from mcap.reader import make_reader

    with open(paths[True], "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 5
    # Cut after the row that crosses the size (write() cuts after the message): a row's worth over.
    row_bytes = max(len(a) + len(b) for a, b in (map(__import__("orjson").dumps, _messages(r)) for r in rows))
    assert max(c.uncompressed_size for c in chunks) <= 2048 + row_bytes + 200
