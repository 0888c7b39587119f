"""The results table: rows streamed to Parquet part files while the campaign runs, merged
into ``results.parquet`` (a row per sample, in sample order) at the end or on interruption.

The driver holds at most one batch of rows; the parts are what a resumed campaign reads to
know which samples are done."""
from __future__ import annotations

import os
import time
from pathlib import Path

FIXED = ["sample", "seed", "status", "error", "success", "t_end_s"]


def _pa():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        from tsrsim.errors import TsrsimError

        raise TsrsimError("campaigns write Parquet with pyarrow: pip install 'tsrsim[campaign]'") from None
    return pa, pq


class ResultStore:
    """``DIR/results.parquet`` and ``DIR/parts/part-*.parquet``."""

    def __init__(self, out: Path, flush_rows: int = 32, flush_s: float = 10.0):
        self.out = Path(out)
        self.parts = self.out / "parts"
        self.path = self.out / "results.parquet"
        self.flush_rows, self.flush_s = flush_rows, flush_s
        self._rows: list[dict] = []
        self._last = time.monotonic()

    def _files(self) -> list[Path]:
        return ([self.path] if self.path.exists() else []) + sorted(self.parts.glob("part-*.parquet"))

    def done(self) -> set[int]:
        """Samples with a row (an interrupted sample has none)."""
        _, pq = _pa()
        out: set[int] = set()
        for f in self._files():
            out.update(pq.read_table(f, columns=["sample"]).column("sample").to_pylist())
        return out

    def successes(self) -> int:
        """The number of successful samples in ``results.parquet`` (its one column read)."""
        _, pq = _pa()
        import pyarrow.compute as pc

        column = pq.read_table(self.path, columns=["success"]).column("success")
        return 0 if column.type == "null" else int(pc.sum(column).as_py() or 0)

    def add(self, row: dict) -> None:
        self._rows.append(row)
        if len(self._rows) >= self.flush_rows or time.monotonic() - self._last >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if not self._rows:
            return
        pa, pq = _pa()
        self.parts.mkdir(parents=True, exist_ok=True)
        n = len(list(self.parts.glob("part-*.parquet")))
        while (self.parts / f"part-{n:06d}.parquet").exists():
            n += 1
        tmp = self.parts / f".part-{n:06d}.tmp"
        pq.write_table(_table(pa, list(dict.fromkeys(k for r in self._rows for k in r)), self._rows), tmp)
        os.replace(tmp, self.parts / f"part-{n:06d}.parquet")
        self._rows, self._last = [], time.monotonic()

    def merge(self, set_columns: list[str]) -> int:
        """Write ``results.parquet`` from everything so far (sample order, a sample's last row;
        columns: the fixed ones, ``set.*`` in the campaign's order, ``metric.*`` in order of
        first appearance, ``wall_time_s`` last; one type per column as :func:`_schema` gives
        it), then remove the parts. Returns the number of rows.

        Streamed: the files' schemas and sample numbers first (8 bytes a row), then the table
        in blocks of :data:`MERGE_BLOCK` rows, each from the few files that hold its samples
        (a small cache of them): the driver's memory does not grow with the table
        (docs/decisions/0352)."""
        self.flush()
        pa, pq = _pa()
        import numpy as np

        files = self._files()
        if not files:  # (no sample done: a table with the columns and no row)
            cols = FIXED + [f"set.{k}" for k in set_columns] + ["wall_time_s"]
            tmp = self.out / ".results.parquet.tmp"
            pq.write_table(_table(pa, cols, []), tmp)
            os.replace(tmp, self.path)
            return 0
        kinds: dict[str, set] = {}
        metrics_of: list[tuple] = []  # each file's metric columns (one tuple shared by the files alike)
        shared: dict[tuple, tuple] = {}
        for f in files:
            sc = pq.read_schema(f)
            for field in sc:
                kinds.setdefault(field.name, set()).add(_kind(pa, field.type))
            names = tuple(c for c in sc.names if c.startswith("metric."))
            metrics_of.append(shared.setdefault(names, names))
        samples = [pq.read_table(f, columns=["sample"]).column("sample").to_numpy() for f in files]
        start = np.cumsum([0] + [len(x) for x in samples])
        samples = np.concatenate(samples)
        # a sample's last row (later files and rows win), in sample order
        _, first_in_rev = np.unique(samples[::-1], return_index=True)
        take = len(samples) - 1 - first_in_rev
        del samples, first_in_rev
        source = np.searchsorted(start, take, side="right") - 1  # the file of each kept row
        metric_cols: dict[str, None] = {}
        used, first = np.unique(source, return_index=True)
        for k in used[np.argsort(first)]:  # files in order of their first kept sample
            metric_cols.update(dict.fromkeys(metrics_of[k]))
        cols = FIXED + [f"set.{k}" for k in set_columns] + list(metric_cols) + ["wall_time_s"]
        schema = pa.schema([pa.field(c, _type_of(pa, kinds.get(c, set()))) for c in cols])
        cache: dict[int, object] = {}  # file -> its table in the merged schema (the last few used)
        tmp = self.out / ".results.parquet.tmp"
        with pq.ParquetWriter(tmp, schema) as writer:
            for a in range(0, len(take), MERGE_BLOCK):
                rows, where = take[a:a + MERGE_BLOCK], source[a:a + MERGE_BLOCK]
                pieces, order = [], []
                for k in np.unique(where):
                    if k not in cache:
                        if len(cache) >= 8:
                            cache.pop(next(iter(cache)))
                        t = pq.read_table(files[k])
                        cache[k] = pa.Table.from_arrays(
                            [_as(pa, t.column(c) if c in t.column_names else pa.nulls(t.num_rows), field.type)
                             for c, field in zip(cols, schema)], schema=schema)
                    mine = np.flatnonzero(where == k)
                    pieces.append(cache[k].take(pa.array(rows[mine] - start[k])))
                    order.append(mine)
                block = pa.concat_tables(pieces).take(pa.array(np.argsort(np.concatenate(order), kind="stable")))
                writer.write_table(block.combine_chunks())
        os.replace(tmp, self.path)
        for f in self.parts.glob("part-*.parquet"):
            f.unlink()
        if self.parts.exists() and not any(self.parts.iterdir()):
            self.parts.rmdir()
        return len(take)


MERGE_BLOCK = 1024  # rows of the merged table written at a time (a row group each; few files a block: a
# small Arrow table costs tens of kB, whatever its rows)


def _kind(pa, tp):
    """The kind of Python value a part's column type holds (None: all null)."""
    if tp == pa.null():
        return None
    return {pa.bool_(): bool, pa.int64(): int, pa.float64(): float}.get(tp, str)


def _type_of(pa, kinds: set):
    """A column's type from the kinds of its values (Python types; None: null only): bool,
    int64, float64 for ints and floats mixed, else text. One rule for a part's rows
    (:func:`_schema`) and across parts (the merge, from each part's type: :func:`_kind`)."""
    kinds = kinds - {None}
    if not kinds:
        return pa.null()
    if kinds == {bool}:
        return pa.bool_()
    if kinds <= {int}:
        return pa.int64()
    if kinds <= {int, float}:
        return pa.float64()
    return pa.string()


def _as(pa, column, tp):
    """A part's column as type ``tp``: Arrow's cast, except to text from another type, which is
    Python's ``str`` of each value as :func:`_table` writes it ("True", not Arrow's "true")."""
    if column.type != tp:
        if tp == pa.string() and column.type != pa.null():
            return pa.array([None if v is None else str(v) for v in column.to_pylist()], type=tp)
        column = column.cast(tp)
    return column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column


def _table(pa, cols: list[str], rows: list[dict]):
    """The rows as a table with the columns ``cols`` (a row without a column: null there).
    (pyarrow's own inference would take the columns of the first row only.)"""
    schema = _schema(pa, cols, rows)
    text = {f.name for f in schema if f.type == pa.string()}
    return pa.Table.from_pylist(
        [{c: (str(r.get(c)) if c in text and r.get(c) is not None else r.get(c)) for c in cols} for r in rows],
        schema=schema)


def _schema(pa, cols: list[str], rows: list[dict]):
    """One type per column from its values (bool, int, float, str; int and float mixed -> float;
    all null -> null), so that the table's types do not depend on which part came first."""
    return pa.schema([pa.field(c, _type_of(pa, {type(r.get(c)) for r in rows} - {type(None)})) for c in cols])


def read_results(out: Path):
    """``DIR/results.parquet`` as a pyarrow Table."""
    _, pq = _pa()
    return pq.read_table(Path(out) / "results.parquet")
