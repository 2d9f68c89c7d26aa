"""The run log every simulator writes: a CSV of one row per logged cycle plus a JSON sidecar.

This is a public contract (``docs/log-format.md``, ``format_version`` below). ``run.csv`` holds
a header of column names and one numeric row per control cycle (or dynamics step); ``run.json``
beside it describes the run (robot, algorithm, scenario, column units, status) and ``run.urdf``
is a copy of the robot's URDF. Floats are written with ``%.17g``, so a log read back equals
the in-memory values bit for bit (NaN and +-inf included).

The three files are written as ``run.csv.TAG.part``, ``run.json.TAG.part``, ``run.urdf.TAG.part``
(``TAG``: random hex digits, one per writer; created ``O_EXCL | O_NOFOLLOW``, never through a
link, :func:`~spacearm.telemetry.outputs.create_part`) and renamed into place on
:meth:`RunLogWriter.close` only when all three are complete: a failed or
interrupted run keeps its rows so far and says so in the sidecar's ``status`` and ``reason``;
a write error (disk full) keeps the ``.part`` files, publishes nothing and raises
:class:`~spacearm.telemetry.outputs.OutputError` naming them; a run that ended before its first row
publishes nothing either (an existing log of that name is never replaced by an empty one).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import re
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spacearm.errors import InputError
from spacearm.telemetry import schema
from spacearm.telemetry.outputs import OutputError, create_part, output_failure, publish

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MAX_COLUMNS",
    "STATUSES",
    "STANDARD_EXTRAS",
    "MemoryRunLog",
    "OptionalDependencyError",
    "RunLog",
    "RunLogWriter",
    "base_columns",
    "column_units",
    "sidecar_file",
    "dynamic_columns",
    "export_parquet",
    "read_parquet",
    "sidecar_head",
    "write_parquet",
    "read_run_log",
]

FORMAT = "spacearm-runlog"
FORMAT_VERSION = 1
#: a run's outcome (docs/cli.md, "Outcomes": ``met``, ``missed``, ``failed``,
#: ``interrupted``); ``completed`` is for logs written without a verdict (library use)
STATUSES = ("met", "missed", "failed", "interrupted", "completed")
#: the statuses of a run that ran to its end (its log is published even without rows)
_RAN = ("met", "missed", "completed")

FloatArray = NDArray[np.float64]

STANDARD_EXTRAS: list[str] = schema.columns(1, dynamic=False)[
    schema.layout(1, dynamic=False).mandatory:]
"""Extra columns every simulator writes after :func:`base_columns`, in this order (from the
telemetry schema, :mod:`spacearm.telemetry.schema`)."""

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")

#: The widest log the readers accept (an arm of ~800 joints; the shipped robot's dynamic log
#: has 91 columns): a header beyond it is refused before anything of that size is read.
MAX_COLUMNS = 4096
#: Characters of a header line the readers accept (MAX_COLUMNS names of 63 characters).
_MAX_HEADER = MAX_COLUMNS * 64

# Sidecar keys the writer owns; ``meta`` may not override them.
_RESERVED = frozenset({
    "format", "format_version", "spacearm_version", "csv", "robot_urdf", "base_link", "ee_link",
    "ee_offset", "joints", "n_joints", "algorithm", "scenario", "columns", "n_columns", "rows",
    "status", "reason", "started_at", "finished_at", "summary",
})


def base_columns(n: int) -> list[str]:
    """The mandatory columns, in order, for an arm of ``n`` joints (``31 + 2 n`` names)."""
    return schema.columns(n, dynamic=False)[: schema.layout(n, dynamic=False).mandatory]


def dynamic_columns(n: int) -> list[str]:
    """The columns the dynamic simulation adds after :data:`STANDARD_EXTRAS`:
    ``q_ref1..n, dq_ref1..n, tau1..n``."""
    cols = schema.columns(n)
    return cols[len(schema.columns(n, dynamic=False)):]


def column_units(names: Iterable[str]) -> dict[str, str]:
    """``{name: unit}`` for ``names`` in order; ``"1"`` is dimensionless, ``""`` unknown."""
    return {name: schema.unit_of(name) for name in names}


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def _jsonable(obj: Any) -> Any:
    """A strict-JSON copy of ``obj``: numpy to Python, non-finite floats to ``None``, paths and
    unknown objects to ``str``."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return str(obj)


def sidecar_head(columns: Sequence[str], *, csv: str | None, robot_urdf: str | None,
                 base_link: str, ee_link: str, ee_offset: ArrayLike, joints: Sequence[str],
                 algorithm: str, scenario: Mapping[str, Any],
                 extra_units: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The sidecar's keys that describe the log before it has rows (docs/log-format.md):
    format, version, file names, robot links and joints, algorithm, scenario and the
    ``columns`` with their units (``extra_units`` for columns the schema does not know)."""
    from spacearm._version import __version__

    units = column_units(columns)
    for name, unit in (extra_units or {}).items():
        if name in units:
            units[name] = str(unit)
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "spacearm_version": __version__,
        "csv": csv,
        "robot_urdf": robot_urdf,
        "base_link": str(base_link),
        "ee_link": str(ee_link),
        "ee_offset": [float(v) for v in np.asarray(ee_offset, dtype=float).reshape(-1)],
        "joints": [str(j) for j in joints],
        "n_joints": len(joints),
        "algorithm": str(algorithm),
        "scenario": _jsonable(scenario),
        "columns": units,
        "n_columns": len(columns),
    }


def sidecar_doc(head: Mapping[str, Any], meta: Mapping[str, Any], *, rows: int, status: str,
                reason: str, started_at: str, finished_at: str,
                summary: Mapping[str, Any] | None) -> dict[str, Any]:
    """The whole sidecar: :func:`sidecar_head`, how the run ended, and the runner's ``meta``."""
    doc = dict(head)
    doc.update(rows=int(rows), status=status, reason=str(reason), started_at=started_at,
               finished_at=finished_at, summary=_jsonable(dict(summary or {})))
    doc.update(meta)
    return doc


@contextlib.contextmanager
def _signals_held():
    """SIGINT and SIGTERM held back for the block, then handled right after it (their Python
    handlers raise: between a write and its bookkeeping that exception made the close write
    the same rows again, a log with more rows than its sidecar counts).

    Their handlers are swapped for one that notes the signal; the originals get the noted
    ones after the block. (A signal mask would not do: the kernel gives a process's signal
    to any thread not masking it - OpenBLAS's - and Python then runs the handler in the main
    thread at once.)"""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield  # Python runs signal handlers in the main thread only
        return
    noted: list[int] = []

    def note(signum, frame):  # noqa: ARG001
        noted.append(signum)

    old: dict[int, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, note)
        yield
    finally:
        try:
            _restore_handlers(list(old.items()))
        finally:
            for sig in noted:
                handler = old[sig]
                if callable(handler):
                    handler(sig, None)
                elif handler == signal.SIG_DFL:
                    signal.raise_signal(sig)


def _restore_handlers(items: list) -> None:
    """Each (signal, handler) put back, even if one of them raises (a noted signal's)."""
    import signal

    if items:
        try:
            signal.signal(*items[0])
        finally:
            _restore_handlers(items[1:])


class RunLogWriter:
    """Writes a run log: ``csv_path`` plus ``<stem>.json`` and ``<stem>.urdf`` beside it.

    Columns are ``base_columns(n) + extra_columns``. Rows are buffered ``flush_every`` at a
    time and appended to ``<csv_path>.TAG.part`` (:attr:`tmp_path`); :meth:`close` renames it
    into place and writes the URDF copy and the sidecar, whatever the status. As a context
    manager, an exception in the block closes the log as ``"failed"`` (``"interrupted"`` for
    KeyboardInterrupt or SystemExit) with the exception's message as reason, then propagates.
    """

    def __init__(
        self,
        csv_path: str | os.PathLike[str],
        n: int,
        extra_columns: Sequence[str] = (),
        *,
        robot_urdf_text: str,
        base_link: str,
        ee_link: str,
        ee_offset: ArrayLike,
        joints: Sequence[str],
        algorithm: str,
        scenario: Mapping[str, Any],
        meta: Mapping[str, Any] | None = None,
        flush_every: int = 100,
        extra_units: Mapping[str, str] | None = None,
    ) -> None:
        self.columns: list[str] = base_columns(n) + [str(c) for c in extra_columns]
        self._check_columns(self.columns)
        self.n = int(n)
        joints = [str(j) for j in joints]
        if len(joints) != self.n:
            raise ValueError(f"{len(joints)} joint names given for n = {self.n} joints")
        offset = np.asarray(ee_offset, dtype=float).reshape(-1)
        if offset.shape != (3,):
            raise ValueError(f"ee_offset must have 3 components, got {offset.size}")
        if int(flush_every) < 1:
            raise ValueError(f"flush_every must be >= 1, got {flush_every!r}")
        meta = dict(meta or {})
        clash = sorted(_RESERVED.intersection(meta))
        if clash:
            raise ValueError(f"meta may not set the sidecar's own keys: {', '.join(clash)}")

        self.csv_path = Path(csv_path)
        self.json_path = self.csv_path.with_suffix(".json")
        self.urdf_path = self.csv_path.with_suffix(".urdf")
        if self.csv_path in (self.json_path, self.urdf_path):
            raise ValueError(f"{self.csv_path}: the log needs a .csv name (e.g. run.csv)")
        #: the rows' temporary file (``run.csv.TAG.part``, made when the log opens) and the
        #: sidecar's and URDF copy's (made by :meth:`close`)
        self.tmp_path: Path | None = None
        self._tag = ""
        self._json_tmp: Path | None = None
        self._urdf_tmp: Path | None = None

        self._head = sidecar_head(self.columns, csv=self.csv_path.name,
                                  robot_urdf=self.urdf_path.name, base_link=base_link,
                                  ee_link=ee_link, ee_offset=offset, joints=joints,
                                  algorithm=algorithm, scenario=scenario,
                                  extra_units=extra_units)
        self._meta = _jsonable(meta)
        self._urdf_text = str(robot_urdf_text)
        self.started_at = _now()
        #: the sidecar's ``finished_at`` (None: the time of :meth:`close`)
        self.finished_at: str | None = None
        self.status: str | None = None
        self.rows = 0
        #: the first write error (the log is then never published)
        self.error: OSError | None = None
        #: True when close() published nothing because the run ended before its first row
        self.discarded = False

        ncol = len(self.columns)
        self._buf = np.empty((int(flush_every), ncol), dtype=np.float64)
        self._nbuf = 0
        self._fmt = ",".join(["%.17g"] * ncol)
        try:
            self.tmp_path, fd = create_part(self.csv_path)
            self._tag = self.tmp_path.name[len(self.csv_path.name) + 1:-len(".part")]
            self._fh = os.fdopen(fd, "w", encoding="ascii", newline="\n")
            self._fh.write(",".join(self.columns) + "\n")
            self._fh.flush()
        except OSError as e:
            self.error = e
            raise output_failure(self.csv_path, "the run log", e,
                                 [self.tmp_path] if self.tmp_path else []) from None

    @staticmethod
    def _check_columns(columns: list[str]) -> None:
        seen: set[str] = set()
        for c in columns:
            if not _NAME_RE.match(c):
                raise ValueError(f"bad column name {c!r} (letters, digits, '_', '.', '-')")
            if c in seen:
                raise ValueError(f"duplicate column name {c!r}")
            seen.add(c)

    @property
    def closed(self) -> bool:
        return self.status is not None

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError(f"{self.csv_path}: run log already closed ({self.status})")

    def write_row(self, values: ArrayLike) -> None:
        """Append one row (length = number of columns; NaN and inf are written as-is)."""
        self._check_open()
        row = np.asarray(values, dtype=np.float64)
        if row.ndim != 1 or row.shape[0] != self._buf.shape[1]:
            raise ValueError(
                f"row has shape {row.shape}, the log has {self._buf.shape[1]} columns")
        self._buf[self._nbuf] = row
        self._nbuf += 1
        if self._nbuf == self._buf.shape[0]:
            self.flush()

    def write_rows(self, rows: ArrayLike) -> None:
        """Append the rows of a 2-D array (rows x number of columns)."""
        self._check_open()
        block = np.asarray(rows, dtype=np.float64)
        if block.ndim != 2 or block.shape[1] != self._buf.shape[1]:
            raise ValueError(
                f"rows have shape {block.shape}, the log has {self._buf.shape[1]} columns")
        cap = self._buf.shape[0]
        i = 0
        while i < block.shape[0]:
            k = min(cap - self._nbuf, block.shape[0] - i)
            self._buf[self._nbuf:self._nbuf + k] = block[i:i + k]
            self._nbuf += k
            i += k
            if self._nbuf == cap:
                self.flush()

    def flush(self) -> None:
        """Format the buffered rows and hand them to the OS (the ``.part`` file)."""
        if self._nbuf == 0 or self._fh.closed:
            return
        if self.error is not None:
            raise self._failure()
        fmt = self._fmt
        text = "\n".join(map(fmt.__mod__, map(tuple, self._buf[:self._nbuf].tolist())))
        with _signals_held():  # written and counted as one, or neither (Ctrl-C, SIGTERM)
            try:
                self._fh.write(text + "\n")
                self._fh.flush()
            except OSError as e:
                self.error = e
                raise self._failure() from None
            self.rows += self._nbuf
            self._nbuf = 0

    def _failure(self) -> OutputError:
        assert self.error is not None
        kept = [k for k in (self.tmp_path, self._json_tmp, self._urdf_tmp) if k is not None]
        return output_failure(self.csv_path, "the run log", self.error, kept)

    def close(self, status: str = "completed", reason: str = "",
              summary: Mapping[str, Any] | None = None) -> None:
        """Finalise the log: flush, write the URDF copy and the sidecar, then rename the three
        ``.part`` files into place. A second call does nothing (or raises the same error).

        Raises :class:`~spacearm.telemetry.outputs.OutputError` after a write error (the
        ``.part`` files stay). With no row written and a status of a run that did not run to
        its end (``failed``, ``interrupted``) nothing is published and the ``.part`` files are
        removed (``discarded``)."""
        if status not in STATUSES:
            raise ValueError(f"status must be one of {', '.join(STATUSES)}, got {status!r}")
        if self.closed:
            if self.error is not None:
                raise self._failure()
            return
        self.status = status
        try:
            self.flush()
        except OutputError:
            pass
        try:
            if not self._fh.closed:
                self._fh.close()
        except OSError as e:
            self.error = self.error or e
        if self.rows == 0 and status not in _RAN and self.error is None:
            self.discarded = True
            with contextlib.suppress(OSError):
                if self.tmp_path is not None:
                    self.tmp_path.unlink()
            return
        if self.error is not None:  # say what happened in the kept sidecar, if it fits
            reason = f"{reason}; " if reason else ""
            reason += f"the run log could not be written: {self.error.strerror or self.error}"
            with contextlib.suppress(OSError):
                self._write_part("json", self._sidecar_text("failed", reason, summary))
            raise self._failure()
        try:
            self._write_part("urdf", self._urdf_text)
            self._write_part("json", self._sidecar_text(status, reason, summary))
            assert self._urdf_tmp is not None and self._json_tmp is not None
            for tmp in (self._urdf_tmp, self.tmp_path, self._json_tmp):
                fd = os.open(tmp, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            os.replace(self._urdf_tmp, self.urdf_path)
            publish(self.tmp_path, self.csv_path)
            os.replace(self._json_tmp, self.json_path)
        except OSError as e:
            self.error = e
            raise self._failure() from None

    def _write_part(self, kind: str, text: str) -> None:
        """Write the sidecar (``kind`` "json") or the URDF copy ("urdf") to a fresh ``.part``
        of its own, with the rows' tag when that name is free."""
        final = self.json_path if kind == "json" else self.urdf_path
        try:
            tmp, fd = create_part(final, self._tag or None)
        except FileExistsError:
            tmp, fd = create_part(final)
        setattr(self, f"_{kind}_tmp", tmp)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)

    def _sidecar_text(self, status: str, reason: str,
                      summary: Mapping[str, Any] | None) -> str:
        doc = sidecar_doc(self._head, self._meta, rows=self.rows, status=status,
                          reason=reason, started_at=self.started_at,
                          finished_at=self.finished_at or _now(), summary=summary)
        return json.dumps(doc, indent=2, allow_nan=False) + "\n"

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is None:
            self.close("completed")
            return
        status = "failed" if isinstance(exc, Exception) else "interrupted"
        reason = str(exc) or type(exc).__name__
        try:
            self.close(status, reason)
        except Exception as e:  # do not hide the run's own exception
            exc.add_note(f"closing run log {self.csv_path} also failed: {e}")


class MemoryRunLog:
    """A run log kept in memory (``spacearm.run``): the writer's interface
    (:meth:`write_row`, :meth:`write_rows`, :meth:`close`) and arguments without a path;
    nothing touches the disk until :meth:`write`, which writes the very files a
    :class:`RunLogWriter` would have written for the run (same rows, same sidecar)."""

    def __init__(self, n: int, extra_columns: Sequence[str] = (), *, robot_urdf_text: str,
                 base_link: str, ee_link: str, ee_offset: ArrayLike, joints: Sequence[str],
                 algorithm: str, scenario: Mapping[str, Any],
                 meta: Mapping[str, Any] | None = None,
                 extra_units: Mapping[str, str] | None = None) -> None:
        self.columns: list[str] = base_columns(n) + [str(c) for c in extra_columns]
        RunLogWriter._check_columns(self.columns)
        self.n = int(n)
        if len(joints) != self.n:
            raise ValueError(f"{len(joints)} joint names given for n = {self.n} joints")
        meta = dict(meta or {})
        clash = sorted(_RESERVED.intersection(meta))
        if clash:
            raise ValueError(f"meta may not set the sidecar's own keys: {', '.join(clash)}")
        self._args = dict(n=n, extra_columns=list(extra_columns),
                          robot_urdf_text=str(robot_urdf_text), base_link=base_link,
                          ee_link=ee_link, ee_offset=ee_offset, joints=list(joints),
                          algorithm=algorithm, scenario=scenario, meta=meta,
                          extra_units=extra_units)
        self._head = sidecar_head(self.columns, csv=None, robot_urdf=None, base_link=base_link,
                                  ee_link=ee_link, ee_offset=ee_offset, joints=joints,
                                  algorithm=algorithm, scenario=scenario,
                                  extra_units=extra_units)
        self._meta = _jsonable(meta)
        self.urdf_text = str(robot_urdf_text)
        self.started_at = _now()
        self.finished_at: str | None = None
        self.status: str | None = None
        self.reason = ""
        self.summary: dict[str, Any] = {}
        self.rows = 0
        self.error: OSError | None = None   # never set: the interface of RunLogWriter
        self.discarded = False
        self._blocks: list[FloatArray] = []

    @property
    def closed(self) -> bool:
        return self.status is not None

    def write_row(self, values: ArrayLike) -> None:
        self.write_rows(np.asarray(values, dtype=np.float64).reshape(1, -1))

    def write_rows(self, rows: ArrayLike) -> None:
        if self.closed:
            raise RuntimeError(f"in-memory run log already closed ({self.status})")
        block = np.array(rows, dtype=np.float64, copy=True)
        if block.ndim != 2 or block.shape[1] != len(self.columns):
            raise ValueError(f"rows have shape {block.shape}, the log has "
                             f"{len(self.columns)} columns")
        self._blocks.append(block)
        self.rows += block.shape[0]

    def flush(self) -> None:
        pass

    def close(self, status: str = "completed", reason: str = "",
              summary: Mapping[str, Any] | None = None) -> None:
        if status not in STATUSES:
            raise ValueError(f"status must be one of {', '.join(STATUSES)}, got {status!r}")
        if self.closed:
            return
        self.status, self.reason = status, str(reason)
        self.summary = dict(summary or {})
        self.finished_at = _now()

    @property
    def data(self) -> FloatArray:
        """The rows so far (rows x columns)."""
        if len(self._blocks) > 1:
            self._blocks = [np.concatenate(self._blocks)]
        return self._blocks[0] if self._blocks else np.empty((0, len(self.columns)))

    def sidecar(self) -> dict[str, Any]:
        """The sidecar the run's log has (``csv`` and ``robot_urdf`` are ``None``: no files)."""
        return sidecar_doc(self._head, self._meta, rows=self.rows,
                           status=self.status or "interrupted", reason=self.reason,
                           started_at=self.started_at, finished_at=self.finished_at or _now(),
                           summary=self.summary)

    def log(self) -> RunLog:
        """The log as a :class:`RunLog` (the rows are shared, not copied)."""
        return RunLog(list(self.columns), self.data, self.sidecar(), None, self.urdf_text)

    def write(self, csv_path: str | os.PathLike[str]) -> Path:
        """Write ``csv_path`` with its ``.json`` and ``.urdf``: the files the CLI writes for
        this run (atomic, as :class:`RunLogWriter`). Returns the CSV's path."""
        if not self.closed:
            raise RuntimeError("the run has not ended: nothing to write yet")
        w = RunLogWriter(csv_path, **self._args)
        w.started_at, w.finished_at = self.started_at, self.finished_at
        try:
            w.write_rows(self.data)
        except BaseException:
            with contextlib.suppress(Exception):
                w.close("failed", "the copy of an in-memory log failed")
            raise
        w.close(self.status or "interrupted", self.reason, self.summary)
        if w.discarded:
            raise OutputError(f"{csv_path}: the run has no rows: nothing written")
        return w.csv_path


class RunLog:
    """A run log read back: ``columns``, ``data`` (rows x columns, float64) and ``meta`` (the
    sidecar); ``urdf_text``: the robot's URDF when the log carries it (a Parquet log), else
    ``None`` (a CSV log has it beside, ``meta["robot_urdf"]``)."""

    def __init__(self, columns: list[str], data: FloatArray, meta: dict[str, Any],
                 path: Path | None = None, urdf_text: str | None = None) -> None:
        self.columns = columns
        self.data = data
        self.meta = meta
        self.path = path
        self.urdf_text = urdf_text
        self._index = {c: i for i, c in enumerate(columns)}

    def __len__(self) -> int:
        return int(self.data.shape[0])

    def __repr__(self) -> str:
        return f"RunLog({self.path}, {len(self)} rows x {len(self.columns)} columns)"

    @property
    def n(self) -> int:
        """Number of joints (from the sidecar, else counted from the ``q<i>`` columns)."""
        if "n_joints" in self.meta:
            return int(self.meta["n_joints"])
        k = 0
        while f"q{k + 1}" in self._index:
            k += 1
        return k

    def col(self, name: str) -> FloatArray:
        """One column (a view into ``data``)."""
        try:
            return self.data[:, self._index[name]]
        except KeyError:
            raise KeyError(f"no column {name!r} in run log {self.path}") from None

    def cols(self, names: Sequence[str]) -> FloatArray:
        """Several columns as a rows x len(names) array (a copy)."""
        idx = []
        for name in names:
            if name not in self._index:
                raise KeyError(f"no column {name!r} in run log {self.path}")
            idx.append(self._index[name])
        return self.data[:, idx]

    def block(self, prefix: str, n: int | None = None) -> FloatArray:
        """Columns ``prefix1..prefixn`` (default n: number of joints), e.g. ``block("tau")``."""
        n = self.n if n is None else n
        return self.cols([f"{prefix}{i}" for i in range(1, n + 1)])

    @property
    def t(self) -> FloatArray:
        return self.col("t")

    @property
    def q(self) -> FloatArray:
        return self.block("q")

    @property
    def dq(self) -> FloatArray:
        return self.block("dq")

    @property
    def base_pos(self) -> FloatArray:
        return self.cols(schema.names_of("base"))

    @property
    def base_quat(self) -> FloatArray:
        """Base attitude quaternions ``(w, x, y, z)``, rows x 4."""
        return self.cols(schema.names_of("base_q"))

    @property
    def base_vel(self) -> FloatArray:
        return self.cols(schema.names_of("base_v"))

    @property
    def base_omega(self) -> FloatArray:
        return self.cols(schema.names_of("base_w"))

    @property
    def ee(self) -> FloatArray:
        return self.cols(schema.names_of("ee"))

    @property
    def ee_ref(self) -> FloatArray:
        return self.cols(schema.names_of("ee_ref"))

    @property
    def base_ref_quat(self) -> FloatArray:
        return self.cols(schema.names_of("base_ref_q"))

    @property
    def cmd(self) -> FloatArray:
        """Task command ``(vx, vy, vz, wx, wy, wz)``, rows x 6."""
        return self.cols(schema.names_of("cmd_v") + schema.names_of("cmd_w"))

    def units(self) -> dict[str, str]:
        """``{column: unit}`` from the sidecar, else from :func:`column_units`."""
        cols = self.meta.get("columns")
        if isinstance(cols, dict):
            return {c: str(cols.get(c, "")) for c in self.columns}
        return column_units(self.columns)

    def to_pandas(self) -> Any:
        """A ``pandas.DataFrame`` of the rows, one column per log column (float64); its
        ``attrs``: ``units`` (``{column: unit}``, as the sidecar's ``columns``) and ``meta``
        (the sidecar)."""
        try:
            import pandas as pd
        except ImportError as e:
            raise OptionalDependencyError(
                "RunLog.to_pandas needs the package 'pandas' (pip install pandas)") from e
        df = pd.DataFrame(self.data, columns=self.columns, copy=True)
        df.attrs["units"] = self.units()
        df.attrs["meta"] = self.meta
        return df


class OptionalDependencyError(RuntimeError):
    """An optional package (pyarrow, pandas) is needed and not installed."""


def _bad(path: Path, what: str) -> InputError:
    return InputError(f"{path}: {' '.join(str(what).split())}")


def sidecar_file(log_path: str | os.PathLike[str], meta: Mapping[str, Any], key: str
                 ) -> Path | None:
    """The file a sidecar's ``key`` (``robot_urdf``, ``csv``) names beside the log, or None
    when it names none. It must be a bare file name: a path that leaves the log's directory
    (``../../../etc/passwd``, ``/etc/passwd``) is InputError, never followed."""
    name = meta.get(key)
    if name is None or name == "":
        return None
    path = Path(log_path)
    if (not isinstance(name, str) or name in (".", "..") or "/" in name or "\\" in name
            or "\0" in name):
        raise _bad(path.with_suffix(".json") if path.suffix == ".csv" else path,
                   f"{key} must name a file beside the log, got {json.dumps(name)[:200]}")
    return path.with_name(name)


def _check_size(path: Path, fh, ncol: int) -> None:
    """The rows' memory (float64, and the parser's copy), estimated from the file's size and
    its first row's length, must fit the available memory (InputError before reading)."""
    from spacearm.telemetry.budget import check_bytes

    start = fh.tell()
    first = fh.readline(_MAX_HEADER * 8)
    fh.seek(start)
    size = os.fstat(fh.fileno()).st_size
    per_value = max(len(first) / max(ncol, 1), 2.0)
    check_bytes(2 * 8.0 * size / per_value,
                f"{path}: reading the run log ({size / 2**20:.0f} MiB)")


def read_run_log(csv_path: str | os.PathLike[str]) -> RunLog:
    """Read ``csv_path`` and its sidecar (``meta`` is ``{}`` if there is no sidecar).

    Raises :class:`~spacearm.errors.InputError` (one line naming the file) for a missing,
    unreadable or malformed log, or a sidecar that does not match the CSV.
    """
    path = Path(csv_path)
    try:
        with open(path, encoding="ascii", newline="") as fh:
            header = fh.readline(_MAX_HEADER + 1)
            if len(header) > _MAX_HEADER or header.count(",") >= MAX_COLUMNS:
                raise _bad(path, f"not a run log spacearm reads: more than {MAX_COLUMNS} "
                                 "columns in the header")
            columns = header.rstrip("\r\n").split(",")
            if not header.strip() or any(not _NAME_RE.match(c) for c in columns):
                raise _bad(path, "not a run log: the first line must be the comma-separated "
                                 "column names")
            if len(set(columns)) != len(columns):
                raise _bad(path, "malformed run log: duplicate column names in the header")
            _check_size(path, fh, len(columns))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
                data = np.loadtxt(fh, delimiter=",", dtype=np.float64, ndmin=2, comments=None)
    except FileNotFoundError:
        raise _bad(path, "run log not found") from None
    except UnicodeDecodeError:
        raise _bad(path, "not a run log: the file is not ASCII text") from None
    except OSError as e:
        raise _bad(path, f"cannot read run log: {e.strerror or e}") from None
    except ValueError as e:
        if isinstance(e, InputError):
            raise
        raise _bad(path, f"malformed run log (data after the header): {e}") from None
    if data.shape[0] == 0:
        data = np.empty((0, len(columns)), dtype=np.float64)
    elif data.shape[1] != len(columns):
        raise _bad(path, f"malformed run log: rows have {data.shape[1]} values, "
                         f"the header has {len(columns)} columns")

    meta: dict[str, Any] = {}
    json_path = path.with_suffix(".json")
    if json_path.exists() and json_path != path:
        try:
            meta = json.loads(json_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise _bad(json_path, f"malformed run log sidecar: {e}") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise _bad(json_path, f"not a run log sidecar (no \"format\": \"{FORMAT}\")")
        version = meta.get("format_version")
        if not isinstance(version, int) or version > FORMAT_VERSION:
            raise _bad(json_path, f"run log format_version {version!r} is not supported "
                                  f"(this spacearm reads up to {FORMAT_VERSION})")
        cols = meta.get("columns")
        if isinstance(cols, dict) and list(cols) != columns:
            raise _bad(path, f"the header does not match the columns listed in {json_path.name}")
        sidecar_file(path, meta, "robot_urdf")
        sidecar_file(path, meta, "csv")
        rows = meta.get("rows")
        if isinstance(rows, int) and rows != data.shape[0]:
            raise _bad(path, f"truncated or altered run log: {data.shape[0]} rows, "
                             f"{json_path.name} says {rows}")
    return RunLog(columns, data, meta, path)


def _pyarrow() -> tuple[Any, Any]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as e:
        raise OptionalDependencyError(
            "Parquet export needs the optional package 'pyarrow' (pip install pyarrow)") from e
    return pa, pq


_PARQUET_META_KEY = b"spacearm-runlog"
_PARQUET_URDF_KEY = b"spacearm-urdf"


def write_parquet(path: str | os.PathLike[str], columns: Sequence[str], data: ArrayLike,
                  meta: Mapping[str, Any], urdf_text: str | None = None,
                  what: str = "the Parquet log", compression: str = "snappy",
                  extra_metadata: Mapping[str, str] | None = None) -> Path:
    """The one Parquet run-log layout: float64 columns, each with its unit as field metadata
    (``unit``, from ``meta["columns"]`` or the schema), the sidecar ``meta`` as JSON under the
    schema key ``spacearm-runlog`` and the robot's URDF under ``spacearm-urdf``, so the file
    replays on its own (``spacearm view``); ``extra_metadata``: more schema keys. Written
    atomically. Needs pyarrow."""
    pa, pq = _pyarrow()
    data = np.asarray(data, dtype=np.float64).reshape(-1, len(columns))
    cols = meta.get("columns")
    units = ({c: str(cols.get(c, "")) for c in columns} if isinstance(cols, Mapping)
             else column_units(columns))
    fields = [pa.field(c, pa.float64(), metadata={b"unit": units[c].encode()}) for c in columns]
    smeta = {_PARQUET_META_KEY: json.dumps(_jsonable(meta), allow_nan=False).encode()}
    if urdf_text is not None:
        smeta[_PARQUET_URDF_KEY] = urdf_text.encode("utf-8")
    for k, v in (extra_metadata or {}).items():
        smeta[k.encode()] = str(v).encode()
    schema = pa.schema(fields, metadata=smeta)
    arrays = [pa.array(np.ascontiguousarray(data[:, i]), type=pa.float64())
              for i in range(len(columns))]
    out = Path(path)
    from spacearm.telemetry.outputs import atomic_file

    with atomic_file(out, what) as fh:
        pq.write_table(pa.Table.from_arrays(arrays, schema=schema), fh,
                       compression=compression)
    return out


def export_parquet(csv_path: str | os.PathLike[str],
                   parquet_path: str | os.PathLike[str]) -> Path:
    """Write the log at ``csv_path`` as Parquet (:func:`write_parquet`: units as field
    metadata, the sidecar and the URDF copy beside the CSV in the schema metadata)."""
    log = read_run_log(csv_path)
    urdf = sidecar_file(Path(csv_path), log.meta, "robot_urdf") or Path(csv_path).with_suffix(
        ".urdf")
    text = urdf.read_text(encoding="utf-8") if urdf.is_file() else None
    return write_parquet(parquet_path, log.columns, log.data, log.meta, text)


def read_parquet(parquet_path: str | os.PathLike[str]) -> RunLog:
    """Read a log written by :func:`export_parquet` back into a :class:`RunLog`."""
    _, pq = _pyarrow()
    path = Path(parquet_path)
    try:
        width = len(pq.read_schema(path).names)  # the footer only: count before reading
    except FileNotFoundError:
        raise _bad(path, "run log not found") from None
    except Exception as e:  # pyarrow raises ArrowInvalid & co. for a bad file
        raise _bad(path, f"malformed Parquet run log: {e}") from None
    if width > MAX_COLUMNS:
        raise _bad(path, f"not a run log spacearm reads: {width} columns, more than "
                         f"{MAX_COLUMNS}")
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise _bad(path, "run log not found") from None
    except Exception as e:  # pyarrow raises ArrowInvalid & co. for a bad file
        raise _bad(path, f"malformed Parquet run log: {e}") from None
    smeta = table.schema.metadata or {}
    raw = smeta.get(_PARQUET_META_KEY)
    try:
        meta = json.loads(raw) if raw else {}
    except ValueError as e:
        raise _bad(path, f"malformed Parquet run log metadata: {e}") from None
    if not isinstance(meta, dict):
        meta = {}
    urdf = smeta.get(_PARQUET_URDF_KEY)
    columns = list(table.column_names)
    data = np.empty((table.num_rows, len(columns)), dtype=np.float64)
    for i, c in enumerate(columns):
        data[:, i] = table.column(c).to_numpy()
    return RunLog(columns, data, meta, path,
                  urdf.decode("utf-8", "replace") if urdf is not None else None)
