"""The size of a run, estimated before it starts: rows, bytes on disk, memory.

A run whose log cannot fit the free disk space, or whose processes cannot fit the available
memory, is refused up front (:class:`~spacearm.errors.InputError`, exit 2) with how much it
would need and how much is free (``docs/cli.md``, "Size of a run"). Nothing a run keeps in
memory grows with its duration (the logs stream to disk; the real-time tasks keep fixed-size
histograms), so the memory estimate is a per-process constant.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from spacearm.errors import InputError
from spacearm.telemetry import schema
from spacearm.telemetry.outputs import check_space, fmt_bytes

__all__ = ["BYTES_PER_VALUE", "RT_PROCESS_BYTES", "check_log_size", "check_memory",
           "log_rows", "log_bytes"]

#: Upper bound of one CSV value: ``%.17g`` is at most 24 characters (``-1.2345678901234567e-308``)
#: plus the separator.
BYTES_PER_VALUE = 25
#: Parquet (float64, uncompressed bound) and MCAP (JSON, before zstd) bytes per value.
PARQUET_BYTES_PER_VALUE = 8
MCAP_BYTES_PER_VALUE = 25
#: Resident memory of one real-time process (interpreter, numpy, Pinocchio, locked by
#: mlockall), measured at about 150-370 MiB here; the estimate takes the upper figure.
RT_PROCESS_BYTES = 370 * 2**20


def log_rows(scenario, kind: str, *, duration_s: float | None = None,
             log_every_step: bool = False) -> int:
    """Rows of the run log: one per control cycle (``kinematic``: per ``planner.dt_s``;
    ``dynamic``/``rt``: per control cycle, or per dynamics step with ``log_every_step``),
    plus the row at t = 0."""
    total = scenario.task.total_s if duration_s is None else float(duration_s)
    step = scenario.planner.dt_s
    if log_every_step:
        step = scenario.simulation.dynamics_dt_s
    rows = total / step
    return int(min(rows, 1e30)) + 1 if math.isfinite(rows) else 10**30


def log_columns_count(n: int, kind: str) -> int:
    return len(schema.columns(n, dynamic=kind != "kinematic"))


def log_bytes(scenario, kind: str, **kw) -> float:
    """Estimated CSV bytes of the run log (an upper bound)."""
    return float(log_rows(scenario, kind, **kw)) * log_columns_count(
        scenario.robot.n, kind) * BYTES_PER_VALUE


def check_log_size(scenario, out: str | os.PathLike[str] | None, kind: str, *,
                   parquet: bool = False, record: str | os.PathLike[str] | None = None,
                   **kw) -> None:
    """Refuse a run whose outputs will not fit the free space where they go."""
    rows = log_rows(scenario, kind, **kw)
    ncol = log_columns_count(scenario.robot.n, kind)
    if out is not None:
        need = float(rows) * ncol * (BYTES_PER_VALUE + (PARQUET_BYTES_PER_VALUE if parquet
                                                         else 0))
        check_space(Path(out), need, f"the run log ({rows:.3g} rows x {ncol} columns)")
    if record is not None:
        need = float(rows) * ncol * MCAP_BYTES_PER_VALUE
        check_space(Path(record), need, f"the recording ({rows:.3g} rows x {ncol} columns)")


def available_memory() -> int | None:
    """MemAvailable from /proc/meminfo (bytes), None where unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_memory(processes: int, extra_bytes: float = 0.0) -> None:
    """Refuse a run of ``processes`` real-time processes that cannot fit the free memory."""
    need = processes * RT_PROCESS_BYTES + extra_bytes
    free = available_memory()
    if free is not None and need > free:
        raise InputError(f"the run would need about {fmt_bytes(need)} of memory "
                         f"({processes} processes), {fmt_bytes(free)} is available")
