"""The global planner's optimisation problem and its solution (docs/optimal.md).

Decision variables: the path coefficients ``C`` of :mod:`.basis` (rad). Solved by SQP (scipy's
SLSQP) with exact Jacobians from :mod:`.zero_momentum`:

* hard equalities at ``T``: the base attitude error ``log(R(T) R_target^T)`` (world rotation
  vector, rad) and the end-effector position error (world, m) are zero;
* inequalities, all along the path: the joint rates within the rate limits and the joint
  angles within the URDF limits (linear in ``C``, on a dense grid); optionally the
  end-effector within ``path_tolerance_m`` of the straight segment from its start to its target
  and, for reactionless tasks, the base attitude within ``attitude_tolerance_rad`` of its
  initial value (at every interval end of the integration);
* cost: ``int_0^1 |d^2 q / ds^2|^2 ds`` (the joint accelerations' energy over the normalised
  time, rad^2: smooth paths and small computed torques) plus ``singularity_weight`` times the
  mean of ``-log det(G G^T)`` over the path, ``G = [S_dq; J_G^b]`` the zero-momentum task
  matrix (base angular velocity and end-effector velocity per joint rate): it grows without
  bound at the singular surfaces where the two tasks can no longer be moved independently,
  where the execution's drift feedback (which inverts ``G``) would lose authority.

A solution is accepted only when the final errors are within the tolerances and every
inequality holds on the check grid; otherwise it is returned with ``success = False`` and the
reason (the best path found is still a path: callers log it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from spacearm.maths.attitude import quat_to_matrix
from spacearm.model.robot import SpaceRobot

from ._blas import single_thread_blas
from .basis import PathBasis, start_values
from .zero_momentum import (
    ZeroMomentumPath,
    skew,
    so3_left_jacobian_inv,
    so3_log,
)

__all__ = ["OptimalOptions", "OptimalProblem", "OptimalSolution", "PathStart", "solve_optimal"]

_UNLIMITED = 1e9


@dataclass(frozen=True)
class OptimalOptions:
    """Tolerances (SI) and resolution of the global planner.

    ``path_tolerance_m``: the tube around the straight line (None: point to point);
    ``shape_terms``: K of :mod:`.basis`; ``intervals``: Magnus intervals over T;
    ``check_points``: the initial grid of the rate and joint limits (refined where violated);
    ``rate_margin``: fraction of the rate limits the grid imposes; ``singularity_weight``:
    weight of the mean ``-log det(G G^T)``; the budget, in iterations (deterministic: the same
    answer on a loaded and on a quiet machine): ``max_iterations`` SLSQP iterations per round,
    ``max_rounds`` rounds (each adds grid points where the fine check finds a violation);
    ``time_limit_s``: a wall-clock guard (0 = none), a failure of its own;
    ``joint_limit_margin_rad``: how far inside the URDF position limits the path is kept (less
    where ``q0`` itself is closer).
    """

    attitude_tolerance_rad: float = math.radians(0.01)
    ee_tolerance_m: float = 1e-4
    path_tolerance_m: float | None = None
    shape_terms: int = 4
    intervals: int = 40
    check_points: int = 9
    rate_margin: float = 0.995
    singularity_weight: float = 1e-3
    max_iterations: int = 500
    max_rounds: int = 4
    time_limit_s: float = 0.0
    joint_limit_margin_rad: float = math.radians(0.5)


@dataclass
class OptimalSolution:
    """The path found and how: ``C`` (m, n) coefficients; residuals at ``T`` (rad, m)."""

    C: np.ndarray
    success: bool
    reason: str
    iterations: int
    solve_time_s: float
    integrations: int
    final_attitude_error_rad: float
    final_ee_error_m: float
    max_path_deviation_m: float
    max_attitude_deviation_rad: float
    peak_rate_ratio: float
    joint_limit_margin_rad: float
    message: str = ""
    extra: dict = field(default_factory=dict)
    #: why the solver stopped: "converged", "iteration budget", "time limit", "infeasible"
    stopped_by: str = "converged"
    rounds: int = 0

    def record(self, options: OptimalOptions) -> dict:
        """JSON-ready summary for the run log's sidecar."""
        return {
            "solver": "scipy.optimize SLSQP, exact Jacobians of the zero-momentum kinematics",
            "success": self.success,
            "reason": self.reason,
            "message": self.message,
            "iterations": self.iterations,
            "rounds": self.rounds,
            "stopped_by": self.stopped_by,
            "max_iterations": options.max_iterations,
            "max_rounds": options.max_rounds,
            "time_limit_s": options.time_limit_s,
            "solve_time_s": self.solve_time_s,
            "zero_momentum_integrations": self.integrations,
            "final_attitude_error_deg": math.degrees(self.final_attitude_error_rad),
            "final_ee_error_mm": self.final_ee_error_m * 1e3,
            "max_path_deviation_mm": self.max_path_deviation_m * 1e3,
            "max_attitude_deviation_deg": math.degrees(self.max_attitude_deviation_rad),
            "peak_rate_over_limit": self.peak_rate_ratio,
            "joint_limit_margin_rad": self.joint_limit_margin_rad,
            "kept_joint_limit_margin_deg": math.degrees(options.joint_limit_margin_rad),
            "attitude_tolerance_deg": math.degrees(options.attitude_tolerance_rad),
            "ee_tolerance_mm": options.ee_tolerance_m * 1e3,
            "ee_path_tolerance_mm": (None if options.path_tolerance_m is None
                                     else options.path_tolerance_m * 1e3),
            "shape_terms": options.shape_terms,
            "intervals": options.intervals,
            "singularity_weight": options.singularity_weight,
            "coefficients_rad": self.C.tolist(),
        }


@dataclass(frozen=True)
class PathStart:
    """How a path starts, in the world frame (the base frame at t = 0, notes E1): the base
    attitude ``R`` (world from base), the system CoM ``r_g`` (m; None: that of ``q0`` with the
    base frame at the origin), its velocity ``v_g = P / M`` (m/s), the angular momentum ``L``
    about it (kg m^2/s; both conserved), the joint rates ``dq`` (rad/s) and accelerations
    ``ddq`` (rad/s^2) at the start (None: at rest) and the start's time ``t0`` on the run's
    clock (s). The default is every run's start: at rest, at the origin, zero momentum."""

    R: np.ndarray | None = None
    r_g: np.ndarray | None = None
    v_g: np.ndarray | None = None
    L: np.ndarray | None = None
    dq: np.ndarray | None = None
    ddq: np.ndarray | None = None
    t0: float = 0.0

    def start_motion(self, T: float, n: int) -> np.ndarray | None:
        """``[T dq; T^2 ddq]`` (2 x n) for :class:`.zero_momentum.ZeroMomentumPath`."""
        if self.dq is None and self.ddq is None:
            return None
        z = np.zeros(n)
        return np.vstack([T * (z if self.dq is None else np.asarray(self.dq, dtype=float)),
                          T * T * (z if self.ddq is None else np.asarray(self.ddq,
                                                                         dtype=float))])


class OptimalProblem:
    """The NLP for one robot, start and task (world = base frame at t = 0).

    ``start`` (:class:`PathStart`): the path's start (default: at rest at the origin, zero
    momentum); ``p_target`` (m, world): the end-effector target (default: the start point
    plus ``ee_displacement_m``); ``segment_start`` (m, world): the start of the straight
    segment of the tube (default: the start point)."""

    def __init__(self, robot: SpaceRobot, q0, ee_displacement_m, attitude_target_wxyz,
                 duration_s: float, rate_limit, options: OptimalOptions,
                 reactionless: bool = False, *, start: PathStart | None = None,
                 p_target=None, segment_start=None) -> None:
        self.robot = robot
        self.opt = options
        self.n = n = robot.n
        self.q0 = np.asarray(q0, dtype=float)
        self.T = float(duration_s)
        self.reactionless = bool(reactionless)
        self.basis = PathBasis(options.shape_terms)
        self.m = self.basis.m
        st = start or PathStart()
        self.start = st
        self.t0 = float(st.t0)
        self.R0 = np.eye(3) if st.R is None else np.asarray(st.R, dtype=float)
        self.v_g = np.zeros(3) if st.v_g is None else np.asarray(st.v_g, dtype=float)
        self.L_world = None if st.L is None or not np.any(st.L) else np.asarray(st.L,
                                                                                dtype=float)
        self.start_motion = st.start_motion(self.T, n)
        self.zm = self.path(options.intervals)
        d0 = self.zm.ee_offset(self.q0, jac=False).copy()
        self.zm._set_q(self.q0)
        import pinocchio as pin

        if st.r_g is None:
            self.r_g0 = pin.centerOfMass(robot.model, self.zm.data, self.zm._qpin, False).copy()
        else:
            self.r_g0 = np.asarray(st.r_g, dtype=float).copy()
        self.p0 = self.r_g0 + self.R0 @ d0
        self.D = np.asarray(ee_displacement_m, dtype=float)
        self.p_target = self.p0 + self.D if p_target is None else np.asarray(p_target,
                                                                             dtype=float)
        self.seg0 = self.p0 if segment_start is None else np.asarray(segment_start, dtype=float)
        self.seg_d = self.p_target - self.seg0
        self.R_target = quat_to_matrix(np.asarray(attitude_target_wxyz, dtype=float))
        self.L = max(float(np.linalg.norm(d0)), 0.1)  # a length scale of the arm (m)
        H = self.basis.smoothness_hessian()
        self.Hx = np.kron(H, np.eye(n))
        self.vlim = None
        if rate_limit is not None:
            lim = np.asarray(rate_limit, dtype=float)
            if np.any(lim < _UNLIMITED):
                self.vlim = np.where(lim < _UNLIMITED, lim, np.inf)
        lo = np.asarray(robot.lower_limits, dtype=float)
        up = np.asarray(robot.upper_limits, dtype=float)
        self.lo = np.where(np.abs(lo) < _UNLIMITED, lo, -np.inf)
        self.up = np.where(np.abs(up) < _UNLIMITED, up, np.inf)
        # the limits the path is kept inside: the margin in from the URDF's, or q0 if closer
        m = options.joint_limit_margin_rad
        self.lo_kept = np.minimum(self.lo + m, np.maximum(self.q0, self.lo))
        self.up_kept = np.maximum(self.up - m, np.minimum(self.q0, self.up))
        #: the tube's tolerance at the nodes, as a fraction of the tolerance (lowered when
        #: the fine check finds the path outside between nodes)
        self.tube_factor = 0.97
        self.hold_factor = 0.97
        #: the smoothness cost of the departure from these coefficients (flattened ``C``)
        #: instead of the path's own (a re-plan: the smallest smooth change of the path it
        #: replaces, :mod:`.replan`); None: the path's own
        self.cost_reference: np.ndarray | None = None
        self._cache_key: bytes | None = None
        self._cache: dict = {}

    def path(self, intervals: int) -> ZeroMomentumPath:
        """The path's integration on ``intervals`` intervals (this problem's start)."""
        return ZeroMomentumPath(self.robot, self.basis, self.q0, self.T, intervals,
                                start_motion=self.start_motion, R0=self.R0,
                                L_world=self.L_world)

    def r_g(self, s) -> np.ndarray:
        """The system CoM (m, world) at ``s`` (moving at ``v_g``): (3,) or (len(s), 3)."""
        s = np.asarray(s, dtype=float)
        return self.r_g0 + (s[..., None] * self.T) * self.v_g

    # -- evaluation --------------------------------------------------------------------------
    def _eval(self, x: np.ndarray) -> dict:
        key = x.tobytes()
        if key == self._cache_key:
            return self._cache
        C = x.reshape(self.m, self.n)
        ev = self.zm.evaluate(C)
        out: dict = {"ev": ev}
        RT = ev.R[-1]
        e_att = so3_log(RT @ self.R_target.T)
        J_att = so3_left_jacobian_inv(e_att) @ ev.dphi[-1]
        p_T = self.r_g0 + self.T * self.v_g + RT @ ev.d_T
        e_ee = p_T - self.p_target
        BT = self.basis.values([1.0])[0]
        J_ee = -skew(RT @ ev.d_T) @ ev.dphi[-1] + np.kron(BT, RT @ ev.J_d_T)
        out["e_att"], out["e_ee"] = e_att, e_ee
        out["eq"] = np.concatenate([e_att, e_ee / self.L])
        out["eq_jac"] = np.vstack([J_att, J_ee / self.L])
        ineq, ineq_jac = [], []
        if self.opt.path_tolerance_m is not None:
            g, G = self._tube(C, ev)
            ineq.append(g)
            ineq_jac.append(G)
        if self.reactionless:
            g, G = self._hold(ev)
            ineq.append(g)
            ineq_jac.append(G)
        out["ineq"] = np.concatenate(ineq) if ineq else np.zeros(0)
        out["ineq_jac"] = np.vstack(ineq_jac) if ineq_jac else np.zeros((0, x.size))
        self._cache_key, self._cache = key, out
        return out

    def ee_positions(self, C: np.ndarray, R: np.ndarray, s: np.ndarray, jac: bool):
        """End-effector points (world, m) at ``s`` given the attitudes ``R`` there."""
        qs = self.zm.joint_path(C, s)
        P, Jd = [], []
        for k in range(len(s)):
            if jac:
                d, J = self.zm.ee_offset(qs[k])
                Jd.append(J)
            else:
                d = self.zm.ee_offset(qs[k], jac=False)
            P.append(self.r_g(s[k]) + R[k] @ d)
        return np.array(P), Jd

    def _segment(self, P: np.ndarray) -> np.ndarray:
        """Vectors from the straight segment (its start -> p_target) to the points ``P`` (m)."""
        D = self.seg_d
        dd = float(D @ D)
        rel = P - self.seg0
        u = np.clip(rel @ D / dd, 0.0, 1.0) if dd > 0 else np.zeros(len(P))
        return rel - u[:, None] * D

    def _tube(self, C, ev):
        """``(tol'^2 - |e|^2) / (2 tol' L) >= 0`` at the interior interval ends (``e``: from
        the straight segment, m; ``tol' = tube_factor tol``: the fine check is stricter)."""
        s = self.zm.s_nodes[1:-1]
        R = ev.R[1:-1]
        P, Jd = self.ee_positions(C, R, s, jac=True)
        E = self._segment(P)
        tol = self.tube_factor * self.opt.path_tolerance_m
        sc = 1.0 / (2.0 * tol * self.L)
        g = (tol * tol - np.einsum("ka,ka->k", E, E)) * sc
        B = self.basis.values(s)
        G = np.empty((len(s), self.m * self.n))
        rg = self.r_g(s)
        for k in range(len(s)):
            Rd = P[k] - rg[k]
            Jp = -skew(Rd) @ ev.dphi[k + 1] + np.kron(B[k], R[k] @ Jd[k])
            G[k] = -2.0 * sc * (E[k] @ Jp)
        return g, G

    def _hold(self, ev):
        """``(tol'^2 - |phi|^2) / (2 tol') >= 0``: the base attitude (rotation vector from the
        initial one, rad) held at the interval ends (``tol' = hold_factor tol``)."""
        tol = self.hold_factor * self.opt.attitude_tolerance_rad
        phis = np.array([so3_log(Rk @ self.R_target.T) for Rk in ev.R[1:-1]])
        sc = 1.0 / (2.0 * tol)
        g = (tol * tol - np.einsum("ka,ka->k", phis, phis)) * sc
        G = np.empty((len(phis), self.m * self.n))
        for k, ph in enumerate(phis):
            G[k] = -2.0 * sc * (ph @ so3_left_jacobian_inv(ph) @ ev.dphi[k + 1])
        return g, G

    # -- cost --------------------------------------------------------------------------------
    def _sing_nodes(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, 11)

    def singularity_cost(self, x: np.ndarray, grad: bool = True):
        """Mean over 11 points of ``-log det(G G^T)`` (see the module doc); gradient by
        central differences in the joint angles."""
        C = x.reshape(self.m, self.n)
        s = self._sing_nodes()
        qs = self.zm.joint_path(C, s)
        B = self.basis.values(s)
        val = 0.0
        g = np.zeros(x.size)
        eps = 1e-6

        def ld(q):
            G = self.zm.generalized(q)
            sign, v = np.linalg.slogdet(G @ G.T)
            return -v if sign > 0 else 1e3

        for k, q in enumerate(qs):
            val += ld(q)
            if grad:
                dq = np.empty(self.n)
                for j in range(self.n):
                    qp = q.copy()
                    qp[j] += eps
                    qm = q.copy()
                    qm[j] -= eps
                    dq[j] = (ld(qp) - ld(qm)) / (2 * eps)
                g += np.kron(B[k], dq)
        k = len(qs)
        return val / k, g / k

    def cost(self, x):
        r = self.cost_reference
        f = float(x @ self.Hx @ x) if r is None else float((x - r) @ self.Hx @ (x - r))
        w = self.opt.singularity_weight
        if w > 0:
            f += w * self.singularity_cost(x, grad=False)[0]
        return f

    def cost_grad(self, x):
        r = self.cost_reference
        g = 2.0 * (self.Hx @ x) if r is None else 2.0 * (self.Hx @ (x - r))
        w = self.opt.singularity_weight
        if w > 0:
            g = g + w * self.singularity_cost(x, grad=True)[1]
        return g

    # -- linear constraints ---------------------------------------------------------------
    def linear_constraints(self, s_grid: np.ndarray):
        """``A x + b >= 0``: rate limits (times the margin) and joint limits (less their kept
        margin) at ``s_grid``."""
        n = self.n
        rows, rhs = [], []
        I = np.eye(n)
        F = self.start_motion  # a start in motion: the fixed terms' rates and angles
        if self.vlim is not None:
            inner = s_grid[(s_grid > 0.0) & (s_grid < 1.0)]
            A1 = np.kron(self.basis.values(inner, 1) / self.T, I)
            lim = np.tile(self.vlim * self.opt.rate_margin, len(inner))
            keep = np.isfinite(lim)
            if F is None:
                rows += [-A1[keep], A1[keep]]
                rhs += [lim[keep], lim[keep]]
            else:  # -lim <= A1 x + off <= lim
                off = (start_values(inner, 1) @ F / self.T).ravel()
                rows += [-A1[keep], A1[keep]]
                rhs += [lim[keep] - off[keep], lim[keep] + off[keep]]
        B0 = self.basis.values(s_grid, 0)
        A0 = np.kron(B0, I)
        q0t = np.tile(self.q0, len(B0))
        if F is not None:
            q0t = q0t + (start_values(s_grid, 0) @ F).ravel()
        lo = np.tile(self.lo_kept, len(B0))
        up = np.tile(self.up_kept, len(B0))
        kl, ku = np.isfinite(lo), np.isfinite(up)
        if kl.any():
            rows.append(A0[kl])
            rhs.append(q0t[kl] - lo[kl])
        if ku.any():
            rows.append(-A0[ku])
            rhs.append(up[ku] - q0t[ku])
        if not rows:
            return None
        return np.vstack(rows), np.concatenate(rhs)

    def linear_violations(self, C: np.ndarray, s_fine: np.ndarray) -> np.ndarray:
        """The points of ``s_fine`` where a rate (beyond its margin) or joint limit (less its
        kept margin) is violated: the local maxima of the violation, per joint."""
        dq = self.zm.joint_path(C, s_fine, 1)
        q = self.zm.joint_path(C, s_fine, 0)
        viol = np.full(dq.shape, -np.inf)
        if self.vlim is not None:
            viol = np.abs(dq) / (self.vlim * self.opt.rate_margin) - 1.0
        viol = np.maximum(viol, np.maximum(self.lo_kept - q, q - self.up_kept))
        out = set()
        for j in range(self.n):
            v = viol[:, j]
            for i in range(len(v)):
                if v[i] > 0 and (i == 0 or v[i] >= v[i - 1]) and (
                        i == len(v) - 1 or v[i] >= v[i + 1]):
                    out.add(float(s_fine[i]))
        return np.array(sorted(out))

    # -- the check ---------------------------------------------------------------------------
    def check(self, C: np.ndarray) -> dict:
        """Final errors and the constraints on a fine grid (control-cycle resolution)."""
        fine = self.path(max(4 * self.opt.intervals, 200))
        ev = fine.evaluate(C, derivs=False)
        RT = ev.R[-1]
        e_att = so3_log(RT @ self.R_target.T)
        e_ee = self.r_g0 + self.T * self.v_g + RT @ ev.d_T - self.p_target
        s = fine.s_nodes
        out = {"e_att": float(np.linalg.norm(e_att)), "e_ee": float(np.linalg.norm(e_ee)),
               "integrations": 1}
        dq = fine.joint_path(C, s, 1)
        q = fine.joint_path(C, s, 0)
        out["rate_ratio"] = (float(np.max(np.abs(dq) / self.vlim))
                             if self.vlim is not None else 0.0)
        margin = np.minimum(q - self.lo, self.up - q)
        out["limit_margin"] = float(np.min(margin))
        P, _ = self.ee_positions(C, ev.R, s, jac=False)
        E = self._segment(P)
        out["path_dev"] = float(np.max(np.linalg.norm(E, axis=1)))
        out["reach"] = float(np.max(np.linalg.norm(P - self.r_g(s), axis=1)))
        out["att_dev"] = float(max(np.linalg.norm(so3_log(Rk @ self.R_target.T))
                                   for Rk in ev.R))
        return out


def solve_optimal(problem: OptimalProblem, C0: np.ndarray | None = None) -> OptimalSolution:
    """:func:`_solve` on one BLAS thread (see :mod:`._blas`)."""
    with single_thread_blas():
        return _solve(problem, C0)


def _violation(pr: OptimalProblem, chk: dict) -> float:
    """The acceptance measure of a checked path: the largest of its errors and constraint
    values over their tolerances (<= 1: the path meets the task within every limit)."""
    opt = pr.opt
    v = [chk["e_att"] / opt.attitude_tolerance_rad, chk["e_ee"] / opt.ee_tolerance_m,
         chk["rate_ratio"], 0.0 if chk["limit_margin"] >= 0.0 else 1.0 - chk["limit_margin"]]
    if opt.path_tolerance_m is not None:
        v.append(chk["path_dev"] / (opt.path_tolerance_m * 1.001))
    if pr.reactionless:
        v.append(chk["att_dev"] / (opt.attitude_tolerance_rad * 1.001))
    return float(max(v)) if all(math.isfinite(x) for x in v) else math.inf


def _solve(problem: OptimalProblem, C0: np.ndarray | None = None) -> OptimalSolution:
    """Solve the problem from ``C0`` (default: rest at ``q0``); the answer is the best path of
    the rounds by :func:`_violation` (an acceptable one with the least cost, else the least
    violation).

    SLSQP runs in the coordinates ``y = U x`` with ``U^T U`` the smoothness Hessian (its
    Cholesky factor): there the cost's curvature is the identity that SLSQP's quasi-Newton
    model starts from."""
    pr, opt = problem, problem.opt
    t0 = time.perf_counter()
    pr.zm.integrations = 0
    U = np.linalg.cholesky(pr.Hx).T  # Hx = U^T U
    Ui = np.linalg.inv(U)  # x = Ui y
    x0 = np.zeros(pr.m * pr.n) if C0 is None else np.asarray(C0, dtype=float).ravel()
    y0 = y_start = U @ x0

    def X(y):
        return Ui @ y

    cons = [
        {"type": "eq", "fun": lambda y: pr._eval(X(y))["eq"],
         "jac": lambda y: pr._eval(X(y))["eq_jac"] @ Ui},
    ]
    if opt.path_tolerance_m is not None or pr.reactionless:
        cons.append({"type": "ineq", "fun": lambda y: pr._eval(X(y))["ineq"],
                     "jac": lambda y: pr._eval(X(y))["ineq_jac"] @ Ui})
    guard_hit = [False]

    def guard(intermediate_result=None) -> None:  # the optional wall-clock guard
        if opt.time_limit_s > 0 and time.perf_counter() - t0 > opt.time_limit_s:
            guard_hit[0] = True
            raise StopIteration

    s_grid = np.linspace(0.0, 1.0, opt.check_points)
    s_fine = np.linspace(0.0, 1.0, 1001)
    nit = 0
    best: tuple | None = None  # (not acceptable, violation or cost, C, chk, res)
    rounds = 0
    for _round in range(opt.max_rounds):  # add grid points where the fine check finds a violation
        rounds += 1
        cons_r = list(cons)
        lin = pr.linear_constraints(s_grid)
        if lin is not None:
            A, b = lin
            Ay = A @ Ui
            cons_r.append({"type": "ineq", "fun": lambda y, Ay=Ay, b=b: Ay @ y + b,
                           "jac": lambda y, Ay=Ay: Ay})
        res = minimize(lambda y: pr.cost(X(y)), y0, jac=lambda y: pr.cost_grad(X(y)) @ Ui,
                       method="SLSQP", constraints=cons_r, callback=guard,
                       options={"maxiter": opt.max_iterations, "ftol": 1e-9})
        nit += int(res.nit)
        Cr = X(res.x).reshape(pr.m, pr.n)
        chk = pr.check(Cr)
        viol = _violation(pr, chk)
        key = (viol > 1.0, viol if viol > 1.0 else pr.cost(X(res.x)))
        if np.all(np.isfinite(Cr)) and (best is None or key < best[:2]):
            best = (*key, Cr.copy(), chk, res)
        if guard_hit[0]:
            break
        if not res.success and (chk["e_att"] > opt.attitude_tolerance_rad
                                or chk["e_ee"] > opt.ee_tolerance_m):
            break  # no refinement helps a solve that misses the targets
        extra = pr.linear_violations(Cr, s_fine)
        again = len(extra) > 0
        if again:
            s_grid = np.union1d(s_grid, extra)
        y0 = res.x
        if opt.path_tolerance_m is not None or pr.reactionless:
            dev = chk["path_dev"]
            if opt.path_tolerance_m is not None and dev > opt.path_tolerance_m:
                pr.tube_factor *= 0.995 * opt.path_tolerance_m / dev  # narrower at the nodes
                again = True
            hold = chk["att_dev"]
            if pr.reactionless and hold > opt.attitude_tolerance_rad:
                pr.hold_factor *= 0.995 * opt.attitude_tolerance_rad / hold
                again = True
            if again:  # from the start again
                pr._cache_key = None
                y0 = y_start
        if not again:
            break
    if best is None:  # every round diverged: the last one, as it is
        best = (True, math.inf, X(res.x).reshape(pr.m, pr.n), chk, res)
    _, _, C, chk, res = best
    integrations = pr.zm.integrations + rounds  # and each round's fine check
    elapsed = time.perf_counter() - t0
    problems = []
    if chk["e_att"] > opt.attitude_tolerance_rad:
        problems.append(f"final attitude error {math.degrees(chk['e_att']):.4g} deg > "
                        f"{math.degrees(opt.attitude_tolerance_rad):.4g} deg")
    if chk["e_ee"] > opt.ee_tolerance_m:
        problems.append(f"final end-effector error {chk['e_ee'] * 1e3:.4g} mm > "
                        f"{opt.ee_tolerance_m * 1e3:.4g} mm")
    if chk["rate_ratio"] > 1.0:
        problems.append(f"joint rate {chk['rate_ratio']:.3f} x its limit")
    if chk["limit_margin"] < 0.0:
        problems.append(f"joint limit exceeded by {-chk['limit_margin']:.3g} rad")
    if opt.path_tolerance_m is not None and chk["path_dev"] > opt.path_tolerance_m * 1.001:
        problems.append(f"end-effector {chk['path_dev'] * 1e3:.3f} mm from the straight line "
                        f"> {opt.path_tolerance_m * 1e3:g} mm")
    if pr.reactionless and chk["att_dev"] > opt.attitude_tolerance_rad * 1.001:
        problems.append(f"base attitude left its hold by {math.degrees(chk['att_dev']):.4g} "
                        "deg")
    ok = not problems
    if not ok and chk["rate_ratio"] >= 0.999 * opt.rate_margin:
        problems.append("the joint-rate limits bind: the motion may be too large for the "
                        "duration and the limits")
    if not ok and chk["e_ee"] > opt.ee_tolerance_m:
        reach = float(np.linalg.norm(pr.p_target - pr.r_g(1.0)))
        farthest = chk["reach"]
        if reach > farthest + opt.ee_tolerance_m:
            problems.append(f"the end-effector target is {reach:.3f} m from the system CoM, the "
                            f"best path reaches {farthest:.3f} m: it may be beyond the arm's "
                            "reach")
    at_budget = res.status == 9  # SLSQP: "Iteration limit reached"
    if ok:
        stopped, reason = ("iteration budget" if at_budget else "converged"), ""
    elif guard_hit[0]:
        stopped = "time limit"
        reason = (f"wall-clock guard: the solve was stopped after {elapsed:.1f} s "
                  f"(planner.time_limit_s = {opt.time_limit_s:g} s), best path: "
                  + "; ".join(problems))
    elif at_budget:
        stopped = "iteration budget"
        reason = (f"solver stopped at its budget ({opt.max_iterations} iterations per round, "
                  f"{nit} in {rounds} round(s); planner.max_iterations), best path: "
                  + "; ".join(problems))
    else:
        stopped = "infeasible"
        reason = "no feasible path found: " + "; ".join(problems) + f" (SLSQP: {res.message})"
    return OptimalSolution(
        C=C, success=ok, reason=reason, iterations=nit, solve_time_s=elapsed,
        integrations=integrations,
        final_attitude_error_rad=chk["e_att"], final_ee_error_m=chk["e_ee"],
        max_path_deviation_m=chk["path_dev"], max_attitude_deviation_rad=chk["att_dev"],
        peak_rate_ratio=chk["rate_ratio"], joint_limit_margin_rad=chk["limit_margin"],
        message=str(res.message), stopped_by=stopped, rounds=rounds,
    )
