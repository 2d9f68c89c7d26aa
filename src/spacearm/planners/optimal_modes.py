"""The global planner's modes, the one list of each (light: importable without the planner,
which loads scipy on first use; :mod:`spacearm.planners.optimal.solve` uses them).

* :data:`OBJECTIVES` - the costs (``planner.objective``; docs/optimal.md);
* :data:`EE_PATHS` - what the end-effector tube is around (``planner.ee_path``).
"""

from __future__ import annotations

__all__ = ["EE_PATHS", "OBJECTIVES"]

OBJECTIVES: tuple[str, ...] = ("smooth", "time", "joint_travel", "base_rate")
EE_PATHS: tuple[str, ...] = ("segment", "trajectory")
