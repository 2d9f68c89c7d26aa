"""The planner registry: the one list of algorithms. Scenario validation, the CLI, the
reproduction, the study, the figures and the golden tests all read it.

Each entry names the planner, its class, the equation it implements (the paper's numbering;
notes E items: docs/paper-notes.md), the label and line style of the figures, and whether the
reproduction compares it.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

from spacearm.planners.base import Planner, PlannerParams
from spacearm.planners.ctp import CTP
from spacearm.planners.ej import EJ
from spacearm.planners.rns import RNS
from spacearm.planners.tprns import TPRNS
from spacearm.planners.tprns_swapped import TPRNSSwapped


@dataclass(frozen=True)
class PlannerEntry:
    name: str
    #: the class, or ``"module:Class"`` imported on first use (:attr:`cls`): the global
    #: planner's package needs scipy.optimize, a second of import at start-up that a run of
    #: any other planner (and every real-time process) would pay for nothing
    impl: type[Planner] | str
    equation: str
    label: str
    color: str
    linestyle: str
    #: run by ``spacearm reproduce`` (and the study)
    compared: bool
    #: one of the paper's own planners
    paper: bool
    #: plans the whole task before the run (the global planner), not a per-step law
    whole_horizon: bool = False

    @property
    def cls(self) -> type[Planner]:
        impl = self.impl
        if isinstance(impl, str):
            mod, _, attr = impl.partition(":")
            impl = getattr(importlib.import_module(mod), attr)
        return impl


class _Classes(Mapping):
    """name -> planner class, importing a deferred one on first look-up."""

    def __init__(self, entries: tuple[PlannerEntry, ...]) -> None:
        self._entries = {e.name: e for e in entries}

    def __getitem__(self, name: str) -> type[Planner]:
        return self._entries[name].cls

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)


#: In the order the CLI and the docs list them.
REGISTRY: tuple[PlannerEntry, ...] = (
    PlannerEntry("rns", RNS, "eq. 39 (robust form of eq. 12)", "RNS (39)",
                 "tab:red", "--", compared=True, paper=True),
    PlannerEntry("ej", EJ, "eq. 40 (robust form of eq. 18); eq. 20 when reactionless",
                 "EJ (40)", "tab:green", "-.", compared=True, paper=True),
    PlannerEntry("tprns", TPRNS, "eq. 41 (robust form of eq. 28); eq. 30 when reactionless",
                 "TP-RNS (41)", "tab:blue", "-", compared=True, paper=True),
    PlannerEntry("tprns_swapped", TPRNSSwapped, "notes E11 (consistent form of eq. 29)",
                 "TP-RNS swapped", "tab:orange", "-", compared=False, paper=False),
    PlannerEntry("ctp", CTP,
                 "TP-RNS + damped correction in the exact null space (notes E12, E17)",
                 "CTP (ours)", "tab:purple", ":", compared=True, paper=False),
    # the global planner: a path over the whole task (docs/optimal.md); compared beside the
    # others in REPRODUCTION.md's "Beyond the paper" (spacearm.experiments.beyond)
    PlannerEntry("optimal", "spacearm.planners.optimal:OptimalPlanner",
                 "whole-horizon trajectory optimisation, followed with a drift feedback",
                 "optimal (global)", "tab:brown", "-", compared=False, paper=False,
                 whole_horizon=True),
)

ENTRIES: dict[str, PlannerEntry] = {e.name: e for e in REGISTRY}
PLANNERS: Mapping[str, type[Planner]] = _Classes(REGISTRY)
#: Every algorithm name, in registry order.
ALGORITHMS: tuple[str, ...] = tuple(PLANNERS)
#: The algorithms compared in every reproduction (the paper's three and ours).
COMPARED: tuple[str, ...] = tuple(e.name for e in REGISTRY if e.compared)
#: The paper's own planners.
PAPER: tuple[str, ...] = tuple(e.name for e in REGISTRY if e.paper)
#: The per-step laws (every planner but the whole-horizon ones).
PER_STEP: tuple[str, ...] = tuple(e.name for e in REGISTRY if not e.whole_horizon)
#: What the docs must name (docs/scenario.md, tests/unit/test_inputs.py): the paper's planners,
#: the compared ones and the whole-horizon ones. A new per-step planner outside them is the
#: registry's (``spacearm --help`` lists every entry with its equation): adding one touches
#: its module, its registry entry and its test (tests/unit/test_planner_registry.py).
DOCUMENTED: tuple[str, ...] = tuple(e.name for e in REGISTRY
                                    if e.paper or e.compared or e.whole_horizon)


def make_planner(name: str, n: int, params: PlannerParams | None = None, *,
                 reactionless: bool = False) -> Planner:
    """A planner by name (one of :data:`ALGORITHMS`)."""
    try:
        cls = PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r} (expected one of {list(PLANNERS)})") from None
    return cls(n, params, reactionless=reactionless)


__all__ = ["ALGORITHMS", "COMPARED", "DOCUMENTED", "ENTRIES", "PAPER", "PER_STEP", "PLANNERS",
           "REGISTRY", "PlannerEntry", "make_planner"]
