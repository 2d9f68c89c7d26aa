"""The planners: one module each, mapping the paper's equation to code."""

from __future__ import annotations

from .base import (
    SINGULARITY_NAMES,
    Planner,
    PlannerParams,
    PlanResult,
)
from .ctp import CTP
from .ej import EJ
from .optimal import OptimalPlanner
from .rns import RNS
from .tprns import TPRNS
from .tprns_swapped import TPRNSSwapped

PLANNERS: dict[str, type[Planner]] = {
    "rns": RNS,
    "ej": EJ,
    "tprns": TPRNS,
    "tprns_swapped": TPRNSSwapped,
    "ctp": CTP,
    "optimal": OptimalPlanner,
}
#: The algorithms compared in every reproduction (the paper's three and ours).
COMPARED = ("rns", "ej", "tprns", "ctp")


def make_planner(name: str, n: int, params: PlannerParams | None = None, *,
                 reactionless: bool = False) -> Planner:
    """A planner by name (``rns``, ``ej``, ``tprns``, ``tprns_swapped``, ``ctp``, ``optimal``:
    the global planner, which then needs its path attached)."""
    try:
        cls = PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r} (expected one of {list(PLANNERS)})") from None
    return cls(n, params, reactionless=reactionless)


__all__ = ["PLANNERS", "COMPARED", "SINGULARITY_NAMES", "Planner", "PlannerParams", "PlanResult",
           "make_planner"]
