"""The global planner in the control loop: follow the optimised path, correct the drift.

Per control cycle, with the path's joint rates ``dq*(t)`` and task rates ``w*(t)`` (base,
world, rad/s) and ``v*(t)`` (end-effector, world, m/s), and the central controller's command
``(w_b, x_dot)`` (the path's task rates plus the feedback on the attitude and end-effector
errors from the path, sec. "Execution" of docs/optimal.md):

``dq = dq*(t) + G^# [w_b - w*(t); x_dot - v*(t)]``,

``G = [-I_S^-1 I_M; J_G]`` (world; eqs. 6-7 at zero momentum) with a damped least-squares
inverse ``G^#`` (attitude rows scaled by the arm's length so both rows are in m/s). On the
path and without feedback the bracket is zero and ``dq = dq*(t)`` exactly.

With a nonzero momentum (``L0``, ``x0_dot``; docs/paper-notes.md, "Nonzero momentum") the base
turns at ``I_S^-1 L0 + G_w dq`` and the end-effector moves at ``xhat0_dot + J_G dq``
(``xhat0_dot = x0_dot + J_S I_S^-1 L0``, notes E5), so ``G`` maps the joints' part alone: the
bracket is ``[w_b - I_S^-1 L0 - w_j*(t); x_dot - xhat0_dot - v_j*(t)]`` with the path's joint
parts ``w_j*``, ``v_j*`` (:meth:`~.reference.OptimalTrajectory.joint_rates`). After the path
(``dq* = 0``) that holds the attitude against a remaining tumble.

Near a singularity of ``G`` the feedback stays bounded: below the plan's conditioning bound
``sigma_thr`` (``planner``'s ``conditioning_margin`` times the smallest singular value of
``G`` at ``q0``, docs/optimal.md) the damping grows to ``lambda^2 = sigma_thr^2 (1 -
(sigma_min / sigma_thr)^2) / 2``, so the feedback's joint rate is at most ``|d| / sigma_thr``
(with ``x = sigma_min / sigma_thr`` the weakest direction's gain is ``sigma / (sigma^2 +
lambda^2) = 2 x / (1 + x^2) / sigma_thr <= 1 / sigma_thr``, the others' less); above it the
damping is the small relative one. Each row's ``singularity`` column
reads ``3`` (task: ``G`` below ``sigma_thr``) there, unless the configuration is at a
dynamic singularity (``1``).
"""

from __future__ import annotations

import numpy as np

from spacearm.planners.base import (
    SINGULARITY_DYNAMIC,
    SINGULARITY_TASK,
    Planner,
    PlannerParams,
)

__all__ = ["OptimalPlanner"]


class OptimalPlanner(Planner):
    name = "optimal"
    equation = "whole-horizon optimisation (docs/optimal.md), followed with a drift feedback"
    #: the controller keeps this planner (and its path) when the tunable parameters change
    keeps_on_params = True

    def __init__(self, n: int, params: PlannerParams | None = None, *,
                 reactionless: bool = False) -> None:
        # reactionless or not, the base command is the path's (whose attitude is held to the
        # tolerance): the base class's w_b = 0 would read the path's residual rate as drift
        super().__init__(n, params, reactionless=False)
        self.task_reactionless = reactionless
        self.trajectory = None
        self.solution = None
        self.problem = None
        self.t = 0.0
        self.length_m = 1.0
        self.rel_damping = 1e-3
        self._G = np.zeros((6, n))
        self._d = np.zeros(6)
        #: the plan's conditioning bound on G's smallest singular value (m/rad; 0: none)
        self.sigma_thr = 0.0
        #: G's smallest singular value at the last step (m/rad)
        self.sigma_min = np.inf
        self.several = False

    def attach(self, problem, solution, trajectory) -> None:
        """The path to follow (from :func:`spacearm.planners.optimal.solve_task`)."""
        self.problem, self.solution, self.trajectory = problem, solution, trajectory
        self.length_m = problem.L
        self.sigma_thr = float(getattr(problem, "sigma_thr", 0.0))
        #: several end-effectors: the path is followed as planned (the feedback below and
        #: the task-singularity flag hold one end-effector's G; the plan's own check keeps
        #: the stacked G above its bound, docs/optimal.md)
        self.several = getattr(problem, "k", 1) > 1
        if self.several:
            self.sigma_thr = 0.0

    def _task_matrix(self, ws) -> np.ndarray:
        G = self._G
        np.matmul(ws.I_S_inv, ws.I_M, out=G[0:3])
        G[0:3] *= -self.length_m
        G[3:6] = ws.J_G
        return G

    def set_time(self, t: float) -> None:
        self.t = float(t)

    def reference_paths(self):
        """(end-effector path, attitude path) of the run: the optimised trajectory's."""
        return self.trajectory, self.trajectory

    def solve(self, ws, w_b, x_dot, L0, x0_dot):
        tr, t = self.trajectory, self.t
        if tr is None:
            raise RuntimeError("the optimal planner has no path (attach one first)")
        dq = tr.dq(t)
        if self.several:
            return dq, False
        d = self._d
        L = self.length_m
        if L0 is self._zero3 and x0_dot is self._zero3 and not tr.momentum:  # at rest (eq. 6)
            d[0:3] = (w_b - tr.omega(t)) * L
            d[3:6] = x_dot - tr.velocity(t)
        else:
            wj, vj = tr.joint_rates(t)
            wL = ws.I_S_inv @ L0  # the momentum's own base rate (world)
            d[0:3] = (w_b - wL - wj) * L
            d[3:6] = x_dot - (x0_dot + ws.J_S @ wL) - vj
        if not d.any():
            return dq, False
        G = self._task_matrix(ws)
        GG = G @ G.T
        lam2 = (self.rel_damping**2) * float(np.trace(GG)) / 6.0
        engaged = False
        thr = self.sigma_thr
        if thr > 0.0:
            smin = float(np.sqrt(max(np.linalg.eigvalsh(GG)[0], 0.0)))
            if smin < thr:  # bounded near G's singularities (module doc)
                lam2 = max(lam2, 0.5 * thr * thr * (1.0 - (smin / thr) ** 2))
                engaged = True
        GG[np.diag_indices(6)] += lam2
        return dq + G.T @ np.linalg.solve(GG, d), engaged

    def diagnose(self, ws, w_b, x_dot, L0, x0_dot, res) -> None:
        """The base's diagnostics, and G's conditioning (module doc)."""
        super().diagnose(ws, w_b, x_dot, L0, x0_dot, res)
        G = self._task_matrix(ws)
        self.sigma_min = float(np.sqrt(max(np.linalg.eigvalsh(G @ G.T)[0], 0.0)))
        if (self.sigma_thr > 0.0 and self.sigma_min < self.sigma_thr
                and res.singularity != SINGULARITY_DYNAMIC):
            res.singularity = SINGULARITY_TASK
