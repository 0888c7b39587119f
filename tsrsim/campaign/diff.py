"""``tsrsim campaign diff DIR1 DIR2``: are two campaign tables the same (every column but
``wall_time_s``)? The reproducibility claim across worker counts and engines, checked on the
files: the same samples, the same columns, every value equal (floats bit for bit; NaN equals
NaN, None equals None)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from tsrsim.errors import TsrsimError

#: columns that may differ between two runs of one campaign
IGNORED = ("wall_time_s",)


@dataclass(frozen=True)
class TableDiff:
    """The comparison of two tables: ``identical``, the rows and columns compared, and the
    first difference (``sample``, ``column``, the two values; or ``reason``) when not."""
    identical: bool
    rows: int
    columns: int
    sample: int | None = None
    column: str | None = None
    values: tuple = ()
    reason: str = ""

    def __str__(self):
        if self.identical:
            return (f"identical: yes, {self.rows} rows x {self.columns} columns compared "
                    f"({', '.join(IGNORED)} ignored)")
        if self.sample is not None:
            a, b = self.values
            return f"identical: no; first difference at sample {self.sample}, column '{self.column}': {a!r} vs {b!r}"
        return f"identical: no; {self.reason}"


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


def _rows(out: Path) -> tuple[list[str], dict[int, dict]]:
    from tsrsim.campaign.store import read_results

    path = Path(out) / "results.parquet"
    if not path.exists():
        raise TsrsimError(f"{path}: not found; give the folder of a campaign run (tsrsim campaign run)")
    try:
        table = read_results(out)
    except Exception as exc:  # (a damaged or foreign file: one line)
        raise TsrsimError(f"{path}: not a readable campaign table ({type(exc).__name__}: {exc})") from None
    cols = [c for c in table.column_names if c not in IGNORED]
    if "sample" not in cols:
        raise TsrsimError(f"{path}: not a campaign table (no 'sample' column)")
    rows = {}
    for r in table.to_pylist():
        rows[r["sample"]] = {c: r[c] for c in cols}
    return cols, rows


def diff_tables(dir1: str | Path, dir2: str | Path) -> TableDiff:
    """Compare the results tables of campaign folders ``dir1`` and ``dir2`` (rows by sample)."""
    cols1, rows1 = _rows(Path(dir1))
    cols2, rows2 = _rows(Path(dir2))
    only = [c for c in cols1 if c not in cols2] or [c for c in cols2 if c not in cols1]
    if only:
        where = dir2 if only[0] in cols1 else dir1
        return TableDiff(False, 0, 0, reason=f"column '{only[0]}' is missing from {where}")
    missing = sorted(set(rows1) ^ set(rows2))
    if missing:
        where = dir2 if missing[0] in rows1 else dir1
        return TableDiff(False, 0, len(cols1), reason=f"sample {missing[0]} is missing from {where} "
                                                       f"({len(rows1)} rows there, {len(rows2)} here)")
    for s in sorted(rows1):
        a, b = rows1[s], rows2[s]
        for c in cols1:
            if not _same(a[c], b[c]):
                return TableDiff(False, len(rows1), len(cols1), sample=s, column=c, values=(a[c], b[c]))
    return TableDiff(True, len(rows1), len(cols1))
