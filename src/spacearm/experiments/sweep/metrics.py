"""The metric columns of a sweep row, declared once, in the run summary's own names.

A row's metric columns are public (docs/sweep.md, "The rows"). Each is a key of the run's
summary (docs/log-format.md, "The summary": :mod:`spacearm.telemetry.summary` and the targets'
errors of :func:`spacearm.runners.outcome.target_errors`) under the same name, so the worker
fills a row (:func:`~.worker.summary_fields`), the store types its columns
(:data:`~.store.TAIL`) and a post-processing step reads a row (the paper study's claims) from
this one table, with no renaming.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["METRICS", "Metric"]


@dataclass(frozen=True)
class Metric:
    """One metric column of a sweep row: a key of the run summary and its type."""

    name: str  #: the run summary's key, and the column's name
    kind: str  #: "float", "int" or "str"

    def of(self, summary: dict[str, Any]) -> Any:
        """Its value in a run summary (kinematic or dynamic); None when absent (the torque of
        a kinematic run, the targets' errors of a run that logged no state)."""
        v = summary.get(self.name)
        return int(v) if self.kind == "int" and v is not None else v


METRICS: tuple[Metric, ...] = (
    # the final state's errors from the targets: what the verdict judges
    Metric("target_attitude_error_deg", "float"),
    Metric("target_ee_error_mm", "float"),
    # the largest tracking errors from the references (the global planner's path) over the run
    Metric("max_attitude_error_deg", "float"),
    Metric("max_ee_error_mm", "float"),
    Metric("peak_joint_rate_rad_s", "float"),
    Metric("peak_joint_torque_Nm", "float"),
    Metric("singularity", "str"),
    Metric("rate_limit_engaged_rows", "int"),
    Metric("min_sv_J_M_P", "float"),
)
