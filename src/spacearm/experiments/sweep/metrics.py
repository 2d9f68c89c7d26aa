"""The metric columns of a sweep row, declared once: each names the run summary's key it holds.

A row's metric columns are public (docs/sweep.md, "The rows") and keep their short names;
each :class:`Metric` says which key of the run summary (docs/log-format.md, "The summary")
fills it, so the worker fills a row (:func:`~.worker.summary_fields`), the store types its
columns (:data:`~.store.TAIL`) and a post-processing step reads a row back in the summary's
names (:func:`summary_row`) from this one table, never from a list of its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["METRICS", "Metric", "summary_row"]


@dataclass(frozen=True)
class Metric:
    """One metric column of a sweep row."""

    column: str  #: its name in the rows
    kind: str  #: "float", "int" or "str"
    summary: str  #: the run summary's key it holds
    #: the summary keys read, the first the summary has wins (default: ``summary`` alone)
    read: tuple[str, ...] = ()

    def of(self, summary: dict[str, Any]) -> Any:
        """Its value in a run summary (kinematic or dynamic); None when absent."""
        for key in self.read or (self.summary,):
            if key in summary:
                v = summary[key]
                return int(v) if self.kind == "int" and v is not None else v
        return None


METRICS: tuple[Metric, ...] = (
    # the final errors from the targets (what the verdict judges), when the runner gives them
    Metric("final_att_err_deg", "float", "final_attitude_error_deg",
           ("target_attitude_error_deg", "final_attitude_error_deg")),
    Metric("final_ee_err_mm", "float", "final_ee_error_mm",
           ("target_ee_error_mm", "final_ee_error_mm")),
    Metric("max_att_err_deg", "float", "max_attitude_error_deg"),
    Metric("max_ee_err_mm", "float", "max_ee_error_mm"),
    Metric("peak_joint_rate_rad_s", "float", "peak_joint_rate_rad_s"),
    Metric("peak_joint_torque_Nm", "float", "peak_joint_torque_Nm"),
    Metric("singularity", "str", "singularity"),
    Metric("rate_limit_cycles", "int", "rate_limit_engaged_rows",
           ("rate_limit_engaged_rows", "rate_limit_engaged_cycles")),
    Metric("min_sv_J_M_P", "float", "min_sv_J_M_P"),
)

_BY_SUMMARY = {m.summary: m for m in METRICS}


def summary_row(row: dict[str, Any], keys: tuple[str, ...]) -> dict[str, Any]:
    """The values of a sweep row under the run summary's ``keys`` (in that order)."""
    return {k: row[_BY_SUMMARY[k].column] for k in keys}
