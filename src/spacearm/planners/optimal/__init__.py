"""The global planner (``algorithm = "optimal"``): a joint path optimised over the whole task
duration against the zero-momentum kinematics, then followed by the central controller.

* :mod:`.basis` - the polynomial joint path (rest and zero acceleration at both ends);
* :mod:`.zero_momentum` - attitude integration and its exact sensitivities;
* :mod:`.solve` - the optimisation problem (SLSQP): constraints, objectives, the rounds;
* :mod:`.clearance` - the clearance constraints (coal distances along the path);
* :mod:`.torque` - the free-floating inverse dynamics (the torque constraints);
* :mod:`.continuation` - warm start and continuation in the slew angle and the duration;
* :mod:`.reference` - the solved path as time functions (the run's references);
* :mod:`.planner` - following it in the loop, with a drift feedback.

See docs/optimal.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from spacearm.maths.attitude import quat_from_euler_zyx

from .continuation import adapt_coefficients, scaled_target, solve_continued
from .planner import OptimalPlanner
from .reference import OptimalTrajectory
from .solve import (
    EE_PATHS,
    OBJECTIVES,
    OptimalOptions,
    OptimalProblem,
    OptimalSolution,
    PathStart,
    solve_optimal,
)

__all__ = ["EE_PATHS", "OBJECTIVES", "OptimalOptions", "OptimalPlanner", "OptimalProblem",
           "OptimalSolution", "OptimalTrajectory", "PathStart", "adapt_coefficients",
           "run_duration", "solve_optimal", "solve_task", "trajectory_of"]


def run_duration(T: float, step_s: float) -> float:
    """The duration a run uses for a solved duration ``T`` (s): ``T`` rounded up to a whole
    number of ``step_s`` (the control cycle; the same path is then slower by less than one
    cycle: its rates and torques only lower)."""
    k = math.ceil(T / step_s - 1e-9)
    return max(k, 1) * step_s


def solve_task(robot, *, ee_displacement_m, base_attitude_rad, reactionless: bool,
               duration_s: float, rate_limit, options: OptimalOptions, step_s: float,
               q0=None, start: PathStart | None = None, torque_limit=None, collision=None,
               warm_start=None, warm_duration_s: float | None = None,
               progress: Callable[[str], None] | None = None,
               cycle_s: float | None = None,
               ) -> tuple[OptimalProblem, OptimalSolution, OptimalTrajectory]:
    """Solve for the task from ``q0`` (default the robot's; the joints at rest, the base frame
    at the origin with the identity attitude, as every run starts; ``start``: its momentum,
    :class:`PathStart`) and build the run's references on a grid of ``step_s`` (s).
    ``base_attitude_rad``: target ZYX (roll, pitch, yaw; absolute: from the world frame),
    ignored when ``reactionless`` (the attitude is held). ``warm_start``: initial coefficients
    (a previous solve's, any number of shape terms; ``warm_duration_s`` its duration, the
    ``time`` objective's start); ``progress``: called with a line per solver round;
    ``cycle_s``: the control cycle the ``time`` objective's duration is rounded up to (default
    ``step_s``)."""
    q0 = np.array(robot.q0 if q0 is None else q0, dtype=float)
    att = (0.0, 0.0, 0.0) if reactionless or base_attitude_rad is None else base_attitude_rad
    target = quat_from_euler_zyx(*att)
    from spacearm.maths.attitude import quat_to_matrix

    R_target = quat_to_matrix(target)
    D = np.asarray(ee_displacement_m, dtype=float)

    def make(alpha: float, T: float) -> OptimalProblem:
        tgt = target if alpha == 1.0 else scaled_target(R_target, alpha)
        return OptimalProblem(robot, q0, alpha * D, tgt, T, rate_limit, options,
                              reactionless=reactionless, start=start,
                              torque_limit=torque_limit, collision=collision)

    C0 = None
    if warm_start is not None:
        C0 = adapt_coefficients(warm_start, 1 + options.shape_terms, robot.n)
    pr, sol = solve_continued(make, duration_s, C0, warm_duration_s, progress=progress)
    if not np.all(np.isfinite(sol.C)):
        sol.C = np.zeros_like(sol.C)
        sol.success = False
        sol.reason = "the optimisation diverged (non-finite path); the rest path is logged"
    T = sol.duration_s
    if pr.free_T:  # the run uses the solved duration, in whole control cycles
        sol.extra["minimum_duration_s"] = T
        T = run_duration(T, cycle_s or step_s)
        sol.duration_s = T
    traj = OptimalTrajectory(pr, sol.C, step_s, duration_s=T)
    return pr, sol, traj


def trajectory_of(robot, *, C, ee_displacement_m, base_attitude_rad, reactionless: bool,
                  duration_s: float, rate_limit, options: OptimalOptions, step_s: float,
                  q0=None, start: PathStart | None = None
                  ) -> tuple[OptimalProblem, OptimalTrajectory]:
    """The problem and references of a path solved elsewhere (coefficients ``C``, traversed in
    ``duration_s``): what a process that follows another's solve needs, without solving."""
    q0 = np.array(robot.q0 if q0 is None else q0, dtype=float)
    att = (0.0, 0.0, 0.0) if reactionless or base_attitude_rad is None else base_attitude_rad
    pr = OptimalProblem(robot, q0, ee_displacement_m, quat_from_euler_zyx(*att), duration_s,
                        rate_limit, options, reactionless=reactionless, start=start)
    return pr, OptimalTrajectory(pr, np.asarray(C, dtype=float), step_s, duration_s=duration_s)
