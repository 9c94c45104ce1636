"""The results table: one Parquet row per point, safe against interruption.

Each finished point is written at once as its own small Parquet part
(``<out>/parts/<key>.parquet``, written to a temporary name and renamed, so a part is
either whole or absent). :meth:`ResultsTable.consolidate` merges the parts into
``<out>/results.parquet`` (again through a rename) and then removes them; a crash between
the two leaves duplicates that :func:`read_table` resolves (one row per key, the newest).
So the table on disk is readable at every instant, and a killed sweep loses only the
points that were running.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["ResultsTable", "read_table", "TABLE_FILE", "PARTS_DIR", "rows_to_table"]

TABLE_FILE = "results.parquet"
PARTS_DIR = "parts"
NOT_DONE = ("interrupted",)  # outcomes that a rerun runs again


def rows_to_table(rows: list[dict[str, Any]]) -> pa.Table:
    """Rows (dicts) to a table whose columns are the union of the rows' keys, in first-seen order."""
    cols: dict[str, list[Any]] = {}
    for r in rows:
        for k in r:
            cols.setdefault(k, [])
    for r in rows:
        for k, v in cols.items():
            v.append(r.get(k))
    arrays = {}
    for k, v in cols.items():
        try:
            arrays[k] = pa.array(v)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed types in one column: keep them as text
            arrays[k] = pa.array([None if x is None else str(x) for x in v])
    return pa.table(arrays)


def _write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def _concat(tables: list[pa.Table]) -> pa.Table:
    tables = [t for t in tables if t.num_rows]
    if not tables:
        return pa.table({})
    return pa.concat_tables(tables, promote_options="permissive")


def _dedupe_sorted(t: pa.Table) -> pa.Table:
    """One row per key (the last one), ordered by point then repeat."""
    if not t.num_rows or "key" not in t.column_names:
        return t
    keys = t.column("key").to_pylist()
    last = {k: i for i, k in enumerate(keys)}
    t = t.take(sorted(last.values()))
    order = sorted(range(t.num_rows), key=lambda i: (t.column("point")[i].as_py(), t.column("repeat")[i].as_py()))
    return t.take(order)


def read_table(out_dir: str | Path) -> pa.Table:
    """Every row of a sweep folder: results.parquet plus any parts not yet merged."""
    out_dir = Path(out_dir)
    tables = []
    main = out_dir / TABLE_FILE
    if main.exists():
        tables.append(pq.read_table(main))
    parts = out_dir / PARTS_DIR
    if parts.is_dir():
        for p in sorted(parts.glob("*.parquet")):
            try:
                tables.append(pq.read_table(p))
            except (pa.ArrowInvalid, OSError):  # not whole (a crash mid-write): that point reruns
                continue
    return _dedupe_sorted(_concat(tables))


class ResultsTable:
    """The table of one sweep folder: append rows as points finish, consolidate at the end."""

    def __init__(self, out_dir: str | Path):
        self.out_dir = Path(out_dir)
        self.parts = self.out_dir / PARTS_DIR
        self.parts.mkdir(parents=True, exist_ok=True)

    def done_keys(self) -> set[str]:
        """Keys of the points that have a final row (interrupted ones do not count)."""
        t = read_table(self.out_dir)
        if not t.num_rows:
            return set()
        return {k for k, o in zip(t.column("key").to_pylist(), t.column("outcome").to_pylist()) if o not in NOT_DONE}

    def append(self, row: dict[str, Any]) -> None:
        _write_atomic(rows_to_table([row]), self.parts / f"{row['key']}.parquet")

    def consolidate(self) -> pa.Table:
        """Merge the parts into results.parquet (atomically), then remove the merged parts."""
        merged = [p for p in sorted(self.parts.glob("*.parquet"))]
        t = read_table(self.out_dir)
        if t.num_rows:
            _write_atomic(t, self.out_dir / TABLE_FILE)
        for p in merged:
            p.unlink(missing_ok=True)
        return t
