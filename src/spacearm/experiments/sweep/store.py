"""The sweep's results: a Parquet dataset in ``DIR/results/``, one row per run.

Each finished run is written at once as ``run-<key>.parquet`` (written to a temporary name,
then renamed: a crash or Ctrl-C leaves only whole files). At the end of a sweep the run files
are compacted into one ``part-<n>.parquet``; the dataset is read deduplicated by key, so a
crash during compaction loses nothing and counts nothing twice.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from spacearm.errors import InputError
from spacearm.experiments.sweep.metrics import METRICS
from spacearm.experiments.sweep.spec import Column
from spacearm.telemetry.outputs import create_part, output_failure, publish

_TYPES = {"float": pa.float64(), "int": pa.int64(), "str": pa.string()}
#: Columns every sweep has, before its input columns.
HEAD: tuple[tuple[str, pa.DataType], ...] = (
    ("key", pa.string()), ("index", pa.int64()), ("stage", pa.string()),
)
#: Columns every sweep has, after its input columns.
TAIL: tuple[tuple[str, pa.DataType], ...] = (
    ("mode", pa.string()), ("planner", pa.string()), ("robot", pa.string()),
    ("scenario_toml", pa.string()), ("status", pa.string()), ("reason", pa.string()),
    ("success", pa.bool_()),
    *((m.name, _TYPES[m.kind]) for m in METRICS), ("wall_time_s", pa.float64()),
)


def read_rows(f: Path, columns: list[str] | None = None) -> pa.Table:
    """One results file; a file that is not Parquet sweep rows (truncated, garbage, foreign)
    is InputError naming it (exit 2), never a traceback."""
    try:
        table = pq.read_table(f, columns=columns)
        names = set(table.column_names)
        if "key" not in names or (columns is None and "index" not in names):
            raise ValueError("no key/index columns: not rows of a spacearm sweep")
        if not pa.types.is_string(table.schema.field("key").type):
            raise ValueError("its key column is not text")
    except (OSError, ValueError, pa.ArrowException) as exc:
        why = " ".join(str(exc).split())[:200]
        raise InputError(f"{f}: not a readable file of sweep rows ({why}); move it out of "
                         f"{f.parent} (its runs are then run again by --resume)") from None
    if columns is None:
        check_metric_columns(f, table.column_names)
    return table


def check_metric_columns(f: Path, names: list[str]) -> None:
    """A results file has this version's metric columns (:data:`METRICS`): rows written by a
    spacearm before the columns took the run summary's names (``final_att_err_deg``, ...;
    CHANGELOG.md, issue 23) are InputError naming the file, never mixed with new rows."""
    missing = [m.name for m in METRICS if m.name not in names]
    if missing:
        raise InputError(f"{f}: sweep rows without the metric columns {', '.join(missing)} "
                         f"(written by an older spacearm, whose columns had other names); "
                         f"run the sweep again into a new --out")


def _concat(tables: list[pa.Table], where: Path) -> pa.Table:
    try:
        return pa.concat_tables(tables, promote_options="default")
    except (ValueError, pa.ArrowException) as exc:
        raise InputError(f"{where}: the results files do not share one schema "
                         f"({' '.join(str(exc).split())[:200]})") from None


def schema(columns: tuple[Column, ...]) -> pa.Schema:
    """The results' schema: key, index, stage, the input columns, then the fixed columns."""
    fixed = {n for n, _ in HEAD + TAIL}
    inputs = [(c.name, _TYPES[c.kind]) for c in columns if c.name not in fixed]
    return pa.schema(list(HEAD) + inputs + list(TAIL))


class ResultStore:
    """Append rows to ``DIR/results`` as they come; read the dataset back."""

    def __init__(self, out_dir: str | Path, sch: pa.Schema) -> None:
        self.dir = Path(out_dir) / "results"
        self.schema = sch

    def files(self) -> list[Path]:
        if not self.dir.is_dir():
            return []
        return sorted(p for p in self.dir.iterdir()
                      if p.suffix == ".parquet" and not p.name.startswith("."))

    def clean(self) -> None:
        """Remove temporary files a killed sweep left (never a finished row; the sweep holds
        DIR's lock, so no other sweep is writing them)."""
        if self.dir.is_dir():
            for p in [*self.dir.glob(".*.tmp"), *self.dir.glob(".*.part")]:
                p.unlink(missing_ok=True)

    def _write_table(self, table: pa.Table, dest: Path, what: str,
                     keep_on_error: bool = False) -> None:
        """``table`` to ``dest`` through a hidden temporary file of its own (O_EXCL,
        O_NOFOLLOW), then a rename."""
        tmp = None
        try:
            tmp, fd = create_part(dest.with_name("." + dest.name))
            with os.fdopen(fd, "wb") as fh:
                pq.write_table(table, fh)
            publish(tmp, dest)
        except OSError as exc:
            if tmp is not None:
                tmp.unlink(missing_ok=True)
            raise output_failure(dest, what, exc) from None

    def keys(self) -> set[str]:
        """Keys of the runs already in the dataset."""
        keys: set[str] = set()
        for f in self.files():
            rows = read_rows(f, ["key"])
            check_metric_columns(f, pq.read_schema(f).names)
            keys.update(rows.column("key").to_pylist())
        return keys

    def write(self, row: dict[str, Any]) -> None:
        """Write one run's row now (atomic: temporary file, then rename)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        table = pa.Table.from_pylist([row], schema=self.schema)
        dest = self.dir / f"run-{row['key']}.parquet"
        # a full disk: the rows so far stay, the sweep stops (exit 1)
        self._write_table(table, dest, "a sweep row")

    def compact(self) -> None:
        """Merge the per-run files into one part file (then remove them)."""
        runs = [f for f in self.files() if f.name.startswith("run-")]
        if len(runs) < 2:
            return
        table = _concat([read_rows(f) for f in runs], self.dir)
        dest = self.dir / f"part-{uuid.uuid4().hex[:12]}.parquet"
        # on failure the run files stay: nothing is lost, the next run compacts
        self._write_table(table, dest, "the compacted sweep rows")
        for f in runs:
            f.unlink(missing_ok=True)

    def read(self) -> pa.Table:
        """Every row, one per key (first file wins), sorted by index."""
        return read_results(self.dir.parent)


def read_results(out_dir: str | Path) -> pa.Table:
    """The results of a sweep directory as one table (one row per key, by index)."""
    d = Path(out_dir) / "results"
    files = sorted(p for p in d.iterdir() if p.suffix == ".parquet"
                   and not p.name.startswith(".")) if d.is_dir() else []
    if not files:
        return pa.table({"key": pa.array([], pa.string())})
    table = _concat([read_rows(f) for f in files], d)
    keys = table.column("key").to_pylist()
    first: dict[str, int] = {}
    for i, k in enumerate(keys):
        first.setdefault(k, i)
    table = table.take(sorted(first.values()))
    order = sorted(range(table.num_rows), key=table.column("index").to_pylist().__getitem__)
    return table.take(order)


__all__ = ["HEAD", "TAIL", "ResultStore", "read_results", "schema"]
