"""The global planner (``algorithm = "optimal"``): a joint path optimised over the whole task
duration against the zero-momentum kinematics, then followed by the central controller.

* :mod:`.basis` - the polynomial joint path (rest and zero acceleration at both ends);
* :mod:`.zero_momentum` - attitude integration and its exact sensitivities;
* :mod:`.solve` - the optimisation problem (SLSQP);
* :mod:`.reference` - the solved path as time functions (the run's references);
* :mod:`.planner` - following it in the loop, with a drift feedback.

See docs/optimal.md.
"""

from __future__ import annotations

import numpy as np

from spacearm.maths.attitude import quat_from_euler_zyx

from .planner import OptimalPlanner
from .reference import OptimalTrajectory
from .solve import OptimalOptions, OptimalProblem, OptimalSolution, PathStart, solve_optimal

__all__ = ["OptimalOptions", "OptimalPlanner", "OptimalProblem", "OptimalSolution",
           "OptimalTrajectory", "PathStart", "solve_optimal", "solve_task"]


def solve_task(robot, *, ee_displacement_m, base_attitude_rad, reactionless: bool,
               duration_s: float, rate_limit, options: OptimalOptions, step_s: float,
               q0=None, start: PathStart | None = None
               ) -> tuple[OptimalProblem, OptimalSolution, OptimalTrajectory]:
    """Solve for the task from ``q0`` (default the robot's; the joints at rest, the base frame
    at the origin with the identity attitude, as every run starts; ``start``: its momentum,
    :class:`PathStart`) and build the run's references on a grid of ``step_s`` (s).
    ``base_attitude_rad``: target ZYX (roll, pitch, yaw; absolute: from the world frame),
    ignored when ``reactionless`` (the attitude is held)."""
    q0 = np.array(robot.q0 if q0 is None else q0, dtype=float)
    att = (0.0, 0.0, 0.0) if reactionless or base_attitude_rad is None else base_attitude_rad
    target = quat_from_euler_zyx(*att)
    pr = OptimalProblem(robot, q0, ee_displacement_m, target, duration_s, rate_limit, options,
                        reactionless=reactionless, start=start)
    sol = solve_optimal(pr)
    if not np.all(np.isfinite(sol.C)):
        sol.C = np.zeros_like(sol.C)
        sol.success = False
        sol.reason = "the optimisation diverged (non-finite path); the rest path is logged"
    traj = OptimalTrajectory(pr, sol.C, step_s)
    return pr, sol, traj
