"""The optimised path as the reference of a run: joint path and the task trajectories it
implies (base attitude and end-effector point, world frame), as functions of time.

The joint path is the polynomial itself; the attitude is integrated once (Magnus, on a grid of
half control cycles, the stage times of the kinematic RK4, or :data:`MAX_INTERVALS` equal
intervals when the task is longer: the zero-momentum path's geometry in ``s = t / T`` does not
depend on ``T``, so a grid fixed in ``s`` is as accurate at every duration, and the memory and
time of the reference stay bounded) and the end-effector point and velocities follow at the
grid points (``p = r_g0 + R d(q)``, ``v = R J_G^b dq``, ``w = R w_b``;
:mod:`.zero_momentum`). Between grid points: cubic Hermite for the point, SLERP for the
attitude, linear for the rates. Before ``0`` and after ``T`` the references hold.

A path that starts at ``t0`` (a re-plan, :mod:`.replan`) is a reference from ``t0`` on, on
the run's clock. With a nonzero momentum (:class:`.solve.PathStart`) the base and end-effector
rates are the totals (``w = R I_S^-1 (R^T L - I_M dq)``, ``v = v_g + w x (R d) + R J_d dq``)
and :meth:`OptimalTrajectory.joint_rates` gives the joints' part alone (what the execution's
feedback inverts).
"""

from __future__ import annotations

import math

import numpy as np

from spacearm.maths.attitude import matrix_to_quat, quat_conj, quat_exp, quat_log, quat_mul

from .basis import start_values
from .zero_momentum import skew

__all__ = ["MAX_INTERVALS", "OptimalTrajectory", "reference_bytes", "reference_intervals"]

#: The most intervals of the reference grid (a T = 20.48 s task at 10 ms control cycles;
#: ~1.5 s and ~6 MiB to build here for the 7-joint arm).
MAX_INTERVALS = 4096


def reference_intervals(duration_s: float, step_s: float) -> int:
    """Intervals of the reference grid: one per ``step_s``, at most :data:`MAX_INTERVALS`."""
    n = duration_s / step_s - 1e-9
    return int(min(max(math.ceil(n), 1), MAX_INTERVALS)) if math.isfinite(n) else MAX_INTERVALS


def reference_bytes(n_joints: int, m_coefficients: int, intervals: int) -> float:
    """Memory of building the reference on ``intervals`` intervals (float64 arrays: the Gauss
    points' basis values, momentum blocks and rates; the nodes' attitudes, joint path, point
    and velocities), an upper bound."""
    n, m, N = n_joints, m_coefficients, intervals
    per_gauss = 2 * m + 9 + 3 * n + 3 * n + 2 * n + 3
    per_node = 9 + 2 * n + 4 + 9 + 9
    return 8.0 * (2 * N * per_gauss + (N + 1) * per_node)


class OptimalTrajectory:
    """References along the path ``C`` of ``problem`` (an :class:`.solve.OptimalProblem`)
    traversed in ``duration_s`` (default the problem's)."""

    def __init__(self, problem, C: np.ndarray, step_s: float,
                 duration_s: float | None = None, intervals: int | None = None) -> None:
        """``intervals``: the grid's intervals (default :func:`reference_intervals` of the
        duration and ``step_s``)."""
        pr = problem
        T = pr.T if duration_s is None else float(duration_s)
        self.T = T
        self.t0 = pr.t0
        self.t_end = pr.t0 + T
        self.C = np.asarray(C, dtype=float)
        self.q0 = pr.q0
        self.basis = pr.basis
        self.F = pr.start_motion
        N = reference_intervals(T, step_s) if intervals is None else int(intervals)
        from spacearm.telemetry.budget import check_bytes

        check_bytes(reference_bytes(pr.robot.n, pr.basis.m, N),
                    f"the global planner's reference ({N} intervals)")
        zm = pr.path(N, T)
        ev = zm.evaluate(self.C, derivs=False)
        s = zm.s_nodes
        self.t = s * T if pr.t0 == 0.0 else pr.t0 + s * T
        self.h = T / N
        q = zm.joint_path(self.C, s, 0)
        dq = zm.joint_path(self.C, s, 1)
        self.quat = np.array([matrix_to_quat(R) for R in ev.R])
        for k in range(1, len(self.quat)):  # one hemisphere
            if self.quat[k] @ self.quat[k - 1] < 0:
                self.quat[k] = -self.quat[k]
        self.p = np.empty((N + 1, 3))
        self.v = np.empty((N + 1, 3))
        self.w = np.empty((N + 1, 3))
        moving = pr.L_world is not None or bool(np.any(pr.v_g))
        #: the system moves by its momentum (the rates at the first instant are not zero)
        self.momentum = moving
        #: the joints' part of the rates (world): the totals without momentum
        self.wj, self.vj = (np.empty((N + 1, 3)), np.empty((N + 1, 3))) if moving else (
            self.w, self.v)
        rg = pr.r_g(s, T)
        for k in range(N + 1):
            R = ev.R[k]
            G = zm.generalized(q[k])
            d = zm.ee_offset(q[k], jac=False)[:3]  # the first end-effector's: the log's
            self.p[k] = rg[k] + R @ d if moving else pr.r_g0 + R @ d
            self.w[k] = R @ (G[0:3] @ dq[k])
            self.v[k] = R @ (G[3:6] @ dq[k])
            if moving:  # the joints' parts, then the totals with the momentum
                self.wj[k], self.vj[k] = self.w[k], self.v[k].copy()
                w = R @ zm.body_rate(q[k], dq[k], R)
                self.w[k] = w
                self.v[k] = pr.v_g + np.cross(w - self.wj[k], R @ d) + self.vj[k]
        self.p_start = pr.p0[:3]  # the first end-effector's (the log's)
        self._skew = skew

    # -- joint path ------------------------------------------------------------------------
    def _s(self, t: float) -> float:
        return min(max((t - self.t0) / self.T, 0.0), 1.0)

    def _moving(self, t: float) -> bool:
        """The path moves at ``t`` (on ``[t0, t_end]`` for a start in motion or with momentum,
        whose rates at the ends are not zero; strictly inside for a path from rest, the
        paper's). Outside, the references hold."""
        if self.t0 < t < self.t_end:
            return True
        # at its two instants (the rates there are the path's: not zero with momentum), to the
        # rounding of a run's clock (k dt)
        eps = 1e-9 * self.T
        return (abs(t - self.t0) <= eps or abs(t - self.t_end) <= eps) and (
            self.F is not None or self.momentum)

    def _path(self, s: float, order: int) -> np.ndarray:
        """The joint path's ``order``-th time derivative at ``s`` (without ``q0``)."""
        out = self.basis.values([s], order)[0] @ self.C
        if order:
            out = out / self.T**order
        if self.F is not None:
            out = out + start_values([s], order)[0] @ self.F / self.T**order
        return out

    def q(self, t: float) -> np.ndarray:
        return self.q0 + self._path(self._s(t), 0)

    def dq(self, t: float) -> np.ndarray:
        if not self._moving(t):
            return np.zeros(self.C.shape[1])
        return self._path((t - self.t0) / self.T, 1)

    def ddq(self, t: float) -> np.ndarray:
        if not self._moving(t):
            return np.zeros(self.C.shape[1])
        return self._path((t - self.t0) / self.T, 2)

    # -- task references -------------------------------------------------------------------
    def _where(self, t: float) -> tuple[int, float]:
        if t <= self.t0:
            return 0, 0.0
        if t >= self.t_end:
            return len(self.t) - 2, 1.0
        k = min(int((t - self.t0) / self.h), len(self.t) - 2)
        return k, (t - self.t[k]) / self.h

    def position(self, t: float) -> np.ndarray:
        """End-effector point (world, m): cubic Hermite between grid points."""
        k, u = self._where(t)
        h = self.h
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        return (h00 * self.p[k] + h10 * h * self.v[k] + h01 * self.p[k + 1]
                + h11 * h * self.v[k + 1])

    def velocity(self, t: float) -> np.ndarray:
        """End-effector velocity (world, m/s)."""
        if not self._moving(t):
            return np.zeros(3)
        k, u = self._where(t)
        return (1 - u) * self.v[k] + u * self.v[k + 1]

    def joint_rates(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The joints' part of the base's angular velocity and of the end-effector velocity
        (world, rad/s and m/s): :meth:`omega` and :meth:`velocity` without the momentum's
        (the same arrays' values when the momentum is zero)."""
        if not self._moving(t):
            return np.zeros(3), np.zeros(3)
        k, u = self._where(t)
        return ((1 - u) * self.wj[k] + u * self.wj[k + 1],
                (1 - u) * self.vj[k] + u * self.vj[k + 1])

    def attitude(self, t: float) -> np.ndarray:
        """Base attitude (scalar-first quaternion, world from base)."""
        k, u = self._where(t)
        if u == 0.0:
            return self.quat[k].copy()
        q0, q1 = self.quat[k], self.quat[k + 1]
        return quat_mul(quat_exp(u * quat_log(quat_mul(q1, quat_conj(q0)))), q0)

    def omega(self, t: float) -> np.ndarray:
        """Base angular velocity (world, rad/s)."""
        if not self._moving(t):
            return np.zeros(3)
        k, u = self._where(t)
        return (1 - u) * self.w[k] + u * self.w[k + 1]

    def alpha(self, t: float) -> np.ndarray:
        k, _ = self._where(t)
        return (self.w[k + 1] - self.w[k]) / self.h

    def acceleration(self, t: float) -> np.ndarray:
        k, _ = self._where(t)
        return (self.v[k + 1] - self.v[k]) / self.h
