"""The planners: one module per law, mapping the paper's equation to code; the one list of
them is :mod:`.registry`."""

from __future__ import annotations

from spacearm.planners.base import SINGULARITY_NAMES, Planner, PlannerParams, PlanResult
from spacearm.planners.registry import ALGORITHMS, COMPARED, PLANNERS, make_planner

__all__ = ["ALGORITHMS", "PLANNERS", "COMPARED", "SINGULARITY_NAMES", "Planner", "PlannerParams",
           "PlanResult", "make_planner"]
