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
        """Write ``results.parquet`` from everything so far (sample order; columns: the fixed
        ones, ``set.*`` in the campaign's order, ``metric.*`` in order of first appearance,
        ``wall_time_s`` last), then remove the parts. Returns the number of rows."""
        self.flush()
        pa, pq = _pa()
        rows: dict[int, dict] = {}
        for f in self._files():
            for r in pq.read_table(f).to_pylist():
                rows[r["sample"]] = {k: v for k, v in r.items()}
        ordered = [rows[i] for i in sorted(rows)]
        metric_cols: dict[str, None] = {}
        for r in ordered:
            for k, v in r.items():
                if k.startswith("metric.") and (v is not None or k not in metric_cols):
                    metric_cols.setdefault(k, None)
        cols = FIXED + [f"set.{k}" for k in set_columns] + list(metric_cols) + ["wall_time_s"]
        table = _table(pa, cols, ordered)
        tmp = self.out / ".results.parquet.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.path)
        for f in self.parts.glob("part-*.parquet"):
            f.unlink()
        if self.parts.exists() and not any(self.parts.iterdir()):
            self.parts.rmdir()
        return len(ordered)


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
    fields = []
    for c in cols:
        kinds = {type(r.get(c)) for r in rows} - {type(None)}
        if not kinds:
            tp = pa.null()
        elif kinds == {bool}:
            tp = pa.bool_()
        elif kinds <= {int}:
            tp = pa.int64()
        elif kinds <= {int, float}:
            tp = pa.float64()
        else:
            tp = pa.string()
        fields.append(pa.field(c, tp))
    return pa.schema(fields)


def read_results(out: Path):
    """``DIR/results.parquet`` as a pyarrow Table."""
    _, pq = _pa()
    return pq.read_table(Path(out) / "results.parquet")
