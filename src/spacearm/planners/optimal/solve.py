"""The global planner's optimisation problem and its solution (docs/optimal.md).

Decision variables: the path coefficients ``C`` of :mod:`.basis` (rad), and for the
``"time"`` objective the duration ``T`` (s). Solved by SQP (scipy's SLSQP) with exact
Jacobians from :mod:`.zero_momentum`:

* hard equalities at ``T``: the base attitude error ``log(R(T) R_target^T)`` (world rotation
  vector, rad) and the end-effector position error (world, m) are zero;
* inequalities, all along the path: the joint rates within the rate limits and the joint
  angles within the URDF limits (linear in ``C``, on a dense grid); optionally the
  end-effector within ``path_tolerance_m`` of the straight segment (``ee_path = "segment"``) or
  of the timed reference ``p0 + s(t) D`` (``"trajectory"``, ``s`` the trapezoidal profile) and,
  for reactionless tasks, the base attitude held (at every interval end of the integration);
  the clearance of every checked pair of :class:`~spacearm.model.collision.CollisionModel`
  (signed distances from coal, their gradients from the witness points and Pinocchio's
  Jacobians composed with the zero-momentum base motion, :mod:`.clearance`); the smallest
  singular value of the task matrix ``G`` (:mod:`spacearm.model.conditioning`) above
  ``conditioning_margin`` times its value at ``q0``; the joint torques of the free-floating
  inverse dynamics (:mod:`.torque`) within ``torque_fraction`` of the torque limits;
* cost (``objective``): ``"smooth"`` ``int_0^1 |d^2 q / ds^2|^2 ds`` (the joint accelerations'
  energy over the normalised time, rad^2), ``"joint_travel"`` ``int_0^1 |dq / ds|^2 ds``,
  ``"base_rate"`` ``T int_0^T |w_b|^2 dt`` (rad^2), ``"time"`` ``T`` itself; each plus
  ``singularity_weight`` times the mean of ``-log det(G G^T)`` over the path.

A path may start in motion and with a nonzero momentum (:class:`PathStart`: a residual tumble,
``task.base_rate_deg_s``; a re-plan from a running state, :mod:`.replan`): the integration is
then the momentum-conserving one of :mod:`.zero_momentum`, the joint path carries the fixed
start terms of :mod:`.basis`, the system CoM moves at ``P / M`` and the attitude target is
absolute (docs/paper-notes.md, "Nonzero momentum").

Constraints that a path usually keeps by far (self-collision, conditioning, torques on a slow
path) are imposed where the fine check finds the path near them (pairs, points), so they cost
nothing on paths far from them; obstacles, the time objective's torques and the tube are
imposed from the start. A solution is accepted only when the final errors are within the
tolerances and every constraint holds on the check grid (:func:`_violation`); otherwise it is
returned with ``success = False`` and the reason (the best path found is still a path).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from spacearm.inputs import PLAN_ATTITUDE_TOLERANCE_RAD, PLAN_EE_TOLERANCE_M, default
from spacearm.maths.attitude import quat_to_matrix
from spacearm.maths.trajectory import Trapezoid
from spacearm.model.conditioning import task_matrix
from spacearm.model.robot import SpaceRobot
from spacearm.planners.optimal_modes import EE_PATHS, OBJECTIVES

from ._blas import single_thread_blas
from .basis import PathBasis, start_values
from .clearance import PathClearance
from .pointwise import CAP
from .torque import FreeFloatingID
from .zero_momentum import (
    ZeroMomentumPath,
    native_twin,
    skew,
    so3_left_jacobian_inv,
    so3_log,
)

__all__ = ["EE_PATHS", "OBJECTIVES", "OptimalOptions", "OptimalProblem", "OptimalSolution",
           "PathStart", "solve_optimal"]

_UNLIMITED = 1e9
#: the central differences' step in the joint angles (rad) of the task matrices' derivatives
FD_EPS = 1e-6


def neg_logdet_gram(G: np.ndarray) -> np.ndarray:
    """``-log det(G G^T)`` of each stacked ``G`` (..., 6, n), 1e3 where the determinant is not
    positive: the singularity cost's term (module doc)."""
    sign, v = np.linalg.slogdet(G @ np.swapaxes(G, -1, -2))
    return np.where(sign > 0, -v, 1e3)
#: weight of the smoothness term that makes the ``time`` and ``base_rate`` objectives
#: well posed (many paths have the same duration or base rate): rad^-2
REGULARISATION = 1e-4
#: torque points are imposed where the check finds a torque above this share of its bound
TORQUE_ACTIVATE = 0.6
#: the conditioning constraint's cap (in units of sigma at q0)
COND_CAP = 0.3
#: the smooth minimum's temperature (times sigma at q0)
COND_SMOOTH = 0.05
#: conditioning points per constraint (a smooth minimum over them)
COND_WINDOW = 8
#: conditioning points are imposed where the check finds the smallest singular value of G
#: below (1 + this) times its bound
COND_ACTIVATE = 0.5


@dataclass(frozen=True)
class OptimalOptions:
    """Tolerances (SI) and resolution of the global planner.

    ``path_tolerance_m``: the tube around the straight line (None: point to point);
    ``ee_path``: what the tube is around: ``"segment"`` (the straight segment, geometric) or
    ``"trajectory"`` (the timed reference ``p0 + s(t) D``, ``s`` the trapezoidal profile with
    ramps of ``ramp_fraction`` of the duration); ``objective``: one of :data:`OBJECTIVES`;
    ``shape_terms``: K of :mod:`.basis`; ``intervals``: Magnus intervals over T;
    ``check_points``: the initial grid of the rate and joint limits (refined where violated);
    ``rate_margin``: fraction of the rate limits the grid imposes; ``singularity_weight``:
    weight of the mean ``-log det(G G^T)``; the budget, in iterations (deterministic: the same
    answer on a loaded and on a quiet machine): ``max_iterations`` SLSQP iterations per round,
    ``max_rounds`` rounds (each adds grid points where the fine check finds a violation);
    ``time_limit_s``: a wall-clock guard (0 = none), a failure of its own;
    ``joint_limit_margin_rad``: how far inside the URDF position limits the path is kept (less
    where ``q0`` itself is closer); ``conditioning_margin``: the smallest singular value of
    ``G`` kept above this fraction of its value at ``q0`` (0 = off); ``torque_fraction``: the
    share of the torque limits the path may ask for (the rest is the execution's feedback;
    0 = no torque constraint); ``clearance_buffer``: the relative extra clearance kept at the
    integration nodes (the fine check between them holds the margin itself);
    ``continuation``: on a failed direct solve, continue in the slew angle and in ``T``.
    """

    attitude_tolerance_rad: float = PLAN_ATTITUDE_TOLERANCE_RAD
    ee_tolerance_m: float = PLAN_EE_TOLERANCE_M
    path_tolerance_m: float | None = None
    ee_path: str = "segment"
    ramp_fraction: float = 0.2
    objective: str = "smooth"
    shape_terms: int = 4
    intervals: int = 40
    check_points: int = 9
    rate_margin: float = 0.995
    singularity_weight: float = 1e-3
    max_iterations: int = int(default("planner.max_iterations"))
    max_rounds: int = int(default("planner.max_rounds"))
    time_limit_s: float = default("planner.time_limit_s")
    joint_limit_margin_rad: float = math.radians(default("planner.joint_limit_margin_deg"))
    conditioning_margin: float = 0.2
    torque_fraction: float = 0.8
    clearance_buffer: float = 0.05
    continuation: bool = True


@dataclass
class OptimalSolution:
    """The path found and how: ``C`` (m, n) coefficients; residuals at ``T`` (rad, m);
    ``duration_s`` the path's duration (the solved one for the ``time`` objective)."""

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
    duration_s: float = 0.0
    #: the fine check of the answer (:meth:`OptimalProblem.check`)
    check: dict = field(default_factory=dict)

    def record(self, options: OptimalOptions) -> dict:
        """JSON-ready summary for the run log's sidecar."""
        chk = self.check
        out = {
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
            "objective": options.objective,
            "duration_s": self.duration_s,
            "final_attitude_error_deg": math.degrees(self.final_attitude_error_rad),
            "final_ee_error_mm": self.final_ee_error_m * 1e3,
            "max_path_deviation_mm": self.max_path_deviation_m * 1e3,
            "ee_path": options.ee_path,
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
            "conditioning_margin": options.conditioning_margin,
            "min_singular_value_G": chk.get("sigma_min"),
            "singular_value_G_threshold": chk.get("sigma_thr"),
            "torque_fraction": options.torque_fraction,
            "peak_torque_over_limit": chk.get("torque_ratio"),
            "min_clearance_mm": (None if chk.get("clear_d") is None
                                 else chk["clear_d"] * 1e3),
            "min_clearance_pair": chk.get("clear_pair"),
            "min_clearance_t_s": chk.get("clear_t"),
            "coefficients_rad": self.C.tolist(),
        }
        out.update(self.extra)
        return out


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
    segment of the tube and of the timed reference (default: the start point);
    ``torque_limit``: per joint (N m; None or >= 1e9: none); ``collision``: a
    :class:`~spacearm.model.collision.CollisionModel` (None or without pairs: no clearance);
    ``conditioning_reference``: the smallest singular value of ``G`` the conditioning bound
    is a fraction of (m/rad; default: at ``q0``; a re-plan keeps its task's).

    The ``time`` objective plans from rest with zero momentum only (its duration is free: the
    start's rates and the momentum's drift would depend on it)."""

    def __init__(self, robot: SpaceRobot, q0, ee_displacement_m, attitude_target_wxyz,
                 duration_s: float, rate_limit, options: OptimalOptions,
                 reactionless: bool = False, *, start: PathStart | None = None,
                 p_target=None, segment_start=None, torque_limit=None, collision=None,
                 conditioning_reference: float | None = None) -> None:
        self.robot = robot
        self.opt = options
        self.n = n = robot.n
        self.q0 = np.asarray(q0, dtype=float)
        self.T = float(duration_s)
        self.T_ref = self.T
        self.reactionless = bool(reactionless)
        self.basis = PathBasis(options.shape_terms)
        self.m = self.basis.m
        self.nx = self.m * n
        self.free_T = options.objective == "time"
        self.nvar = self.nx + (1 if self.free_T else 0)
        st = start or PathStart()
        self.start = st
        self.t0 = float(st.t0)
        self.R0 = np.eye(3) if st.R is None else np.asarray(st.R, dtype=float)
        self.v_g = np.zeros(3) if st.v_g is None else np.asarray(st.v_g, dtype=float)
        self.L_world = None if st.L is None or not np.any(st.L) else np.asarray(st.L,
                                                                                dtype=float)
        self.start_motion = st.start_motion(self.T, n)
        if self.free_T and (self.start_motion is not None or self.L_world is not None
                            or np.any(self.v_g) or self.t0 != 0.0):
            raise ValueError("the time objective plans from rest with zero momentum (a start "
                             "in motion or a nonzero momentum depends on the free duration)")
        self.zm = self.path(options.intervals)
        #: end-effectors (``robot.ee_links``): the end-effector quantities stack one 3-block
        #: per end-effector (``ee_displacement_m``: (3,) for one, (k, 3) for k)
        self.k = len(robot.ee_frame_ids)
        d0 = self.zm.ee_offset(self.q0, jac=False).copy()
        self.zm._set_q(self.q0)
        if st.r_g is None:
            self.r_g0 = pin.centerOfMass(robot.model, self.zm.data, self.zm._qpin, False).copy()
        else:
            self.r_g0 = np.asarray(st.r_g, dtype=float).copy()
        self.p0 = self.points(self.r_g0, self.R0, d0)
        self.D = np.asarray(ee_displacement_m, dtype=float).reshape(-1)
        if self.D.shape != (3 * self.k,):
            raise ValueError(f"ee_displacement_m: expected {self.k} 3-vectors (one per "
                             f"end-effector), got {self.D.size} numbers")
        self.p_target = self.p0 + self.D if p_target is None else np.asarray(
            p_target, dtype=float).reshape(-1)
        self.seg0 = self.p0 if segment_start is None else np.asarray(segment_start, dtype=float)
        self.seg_d = self.p_target - self.seg0
        self.target_wxyz = np.asarray(attitude_target_wxyz, dtype=float)
        self.R_target = quat_to_matrix(self.target_wxyz)
        # a length scale of the arm (m): the farthest end-effector's distance from the CoM
        self.L = max(max(float(np.linalg.norm(d0[i:i + 3])) for i in range(0, d0.size, 3)),
                     0.1)
        H = self.basis.smoothness_hessian()
        self.Hx = np.kron(H, np.eye(n))
        self.Hv = np.kron(self.basis.velocity_hessian(), np.eye(n))
        #: the metric of SLSQP's coordinates (the quadratic part of the cost)
        self.H_metric = self.Hv if options.objective == "joint_travel" else self.Hx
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
        self.profile = (Trapezoid(1.0, min(max(options.ramp_fraction, 1e-6), 0.5))
                        if options.ee_path == "trajectory" else None)
        # -- torques (the free-floating inverse dynamics, :mod:`.torque`)
        self.tau_lim = None
        if torque_limit is not None and options.torque_fraction > 0:
            tl = np.asarray(torque_limit, dtype=float)
            if np.any(tl < _UNLIMITED):
                self.tau_lim = np.where(tl < _UNLIMITED, tl, np.inf)
        self.tau_lim_full = self.tau_lim
        #: the torque bound at the constraint points, as a fraction of the kept share (lowered
        #: when the fine check finds a torque above it between the points, as the tube's)
        self.torque_factor = 1.0
        if self.tau_lim is not None:
            self.tau_lim = self.tau_lim * options.torque_fraction
            self.fid = FreeFloatingID(robot)
        #: normalised times of the torque constraint points (refined by the fine check)
        self.tau_s = (np.linspace(0.0, 1.0, 2 * options.check_points + 1)
                      if self.free_T and self.tau_lim is not None else np.zeros(0))
        # -- clearance (:mod:`.clearance`)
        self.clear = (PathClearance(self, collision)
                      if collision is not None and len(collision) else None)
        # -- conditioning (:mod:`spacearm.model.conditioning`)
        self._gws = robot.workspace()
        self._gstate = robot.state()
        #: the C++ twin of :meth:`task_matrices` (None: the Python reference)
        self._gpinfast = native_twin(robot, self._gws) if self.k == 1 else None
        #: several end-effectors: the stacked G from the Pinocchio quantities of a path of its
        #: own (the C++ twin and the Workspace hold one end-effector)
        self._gzm = self.path(1) if self.k > 1 else None
        self.sigma0 = (self.sigma_min(self.q0)[0] if conditioning_reference is None
                       else float(conditioning_reference))
        self.sigma_thr = options.conditioning_margin * self.sigma0
        self.cond_factor = 1.0 + options.clearance_buffer
        #: normalised times of the extra conditioning points (beyond the cost's nodes)
        self.cond_s = np.zeros(0)
        #: the objective's quadratic term measures the departure from these coefficients
        #: (flattened ``C``) instead of the path itself (a re-plan: the smallest smooth change
        #: of the path it replaces, :mod:`.replan`); None: the path itself
        self.cost_reference: np.ndarray | None = None
        self._cache_key: bytes | None = None
        self._cache: dict = {}
        self._gkey: bytes | None = None
        self._gcache: dict = {}

    # -- end-effector blocks ------------------------------------------------------------------
    def points(self, r_g: np.ndarray, R: np.ndarray, d: np.ndarray) -> np.ndarray:
        """The end-effector points ``r_g + R d_i`` (world, m; 3 k) of the stacked ``d``."""
        if self.k == 1:
            return r_g + R @ d
        return (np.asarray(r_g) + d.reshape(self.k, 3) @ R.T).reshape(-1)

    def rotated(self, R: np.ndarray, J: np.ndarray) -> np.ndarray:
        """``R`` applied to every 3-row block of ``J`` (3 k x c)."""
        if self.k == 1:
            return R @ J
        return np.einsum("ab,kbc->kac", R, J.reshape(self.k, 3, -1)).reshape(J.shape)

    def cross_rows(self, Rd: np.ndarray, dphi: np.ndarray) -> np.ndarray:
        """``-[Rd_i]x dphi`` per end-effector (3 k x c): the points' motion with the rotation
        ``dphi`` of the whole system about its CoM (``Rd``: the points from the CoM)."""
        if self.k == 1:
            return -skew(Rd) @ dphi
        return np.vstack([-skew(Rd[i:i + 3]) @ dphi for i in range(0, 3 * self.k, 3)])

    def hand_norms(self, E: np.ndarray) -> np.ndarray:
        """The norm of each end-effector's 3-block of ``E`` (3 k,) or (P, 3 k): (k,) or
        (P, k)."""
        E = np.asarray(E)
        return np.linalg.norm(E.reshape(*E.shape[:-1], self.k, 3), axis=-1)

    # -- variables -------------------------------------------------------------------------
    def split(self, xf: np.ndarray) -> tuple[np.ndarray, float]:
        """``(C, T)`` of a variable vector (``T`` the fixed duration unless it is free)."""
        C = xf[: self.nx].reshape(self.m, self.n)
        T = float(xf[self.nx]) * self.T_ref if self.free_T else self.T
        return C, T

    def pack(self, C: np.ndarray, T: float | None = None) -> np.ndarray:
        x = np.asarray(C, dtype=float).ravel()
        if not self.free_T:
            return x.copy()
        return np.concatenate([x, [(self.T if T is None else T) / self.T_ref]])

    def _full(self, Jx: np.ndarray, JT: np.ndarray | None = None) -> np.ndarray:
        """A Jacobian in ``C`` with the column of ``T`` (zero unless given) when ``T`` is free."""
        if not self.free_T:
            return Jx
        col = np.zeros((Jx.shape[0], 1)) if JT is None else (JT * self.T_ref)[:, None]
        return np.hstack([Jx, col])

    def invalidate(self) -> None:
        self._cache_key = None

    def path(self, intervals: int, T: float | None = None) -> ZeroMomentumPath:
        """The path's integration on ``intervals`` intervals over ``T`` (default the
        problem's duration; this problem's start)."""
        return ZeroMomentumPath(self.robot, self.basis, self.q0, self.T if T is None else T,
                                intervals, start_motion=self.start_motion, R0=self.R0,
                                L_world=self.L_world)

    def r_g(self, s, T: float | None = None) -> np.ndarray:
        """The system CoM (m, world) at ``s`` (moving at ``v_g``; over ``T``, default the
        problem's duration): (3,) or (len(s), 3)."""
        s = np.asarray(s, dtype=float)
        return self.r_g0 + (s[..., None] * (self.T if T is None else T)) * self.v_g

    def start_rates(self, s, order: int) -> np.ndarray | None:
        """The start motion's part of the joint path's ``order``-th derivative in ``s`` at
        ``s`` ((len(s), n); None for a path from rest): what the path adds to ``phi(s) C``."""
        F = self.start_motion
        if F is None:
            return None
        return start_values(s, order) @ F

    # -- evaluation --------------------------------------------------------------------------
    def _eval(self, xf: np.ndarray) -> dict:
        key = xf.tobytes()
        if key == self._cache_key:
            return self._cache
        C, T = self.split(xf)
        rates = self.opt.objective == "base_rate"
        ev = self.zm.evaluate(C, rates=rates)
        out: dict = {"ev": ev}
        RT = ev.R[-1]
        e_att = so3_log(RT @ self.R_target.T)
        J_att = so3_left_jacobian_inv(e_att) @ ev.dphi[-1]
        p_T = self.points(self.r_g(1.0, T), RT, ev.d_T)
        e_ee = p_T - self.p_target
        BT = self.basis.values([1.0])[0]
        J_ee = (self.cross_rows(self.rotated(RT, ev.d_T), ev.dphi[-1])
                + np.kron(BT, self.rotated(RT, ev.J_d_T)))
        out["e_att"], out["e_ee"] = e_att, e_ee
        out["eq"] = np.concatenate([e_att, e_ee / self.L])
        out["eq_jac"] = self._full(np.vstack([J_att, J_ee / self.L]))
        ineq, ineq_jac = [], []
        if self.opt.path_tolerance_m is not None:
            g, G = self._tube(C, ev)
            ineq.append(g)
            ineq_jac.append(self._full(G))
        if self.reactionless:
            g, G = self._hold(ev)
            ineq.append(g)
            ineq_jac.append(self._full(G))
        if self.clear is not None and self.clear.active.any():
            g, G = self.clear.constraints(C, ev)
            ineq.append(g)
            ineq_jac.append(self._full(G))
        if self.sigma_thr > 0 and len(self.cond_s):
            g, G = self._conditioning(xf)
            ineq.append(g)
            ineq_jac.append(self._full(G))
        if self.tau_lim is not None and len(self.tau_s):
            g, G, GT = self._torque(C, T, self.tau_s)
            ineq.append(g)
            ineq_jac.append(self._full(G, GT))
        out["ineq"] = np.concatenate(ineq) if ineq else np.zeros(0)
        out["ineq_jac"] = np.vstack(ineq_jac) if ineq_jac else np.zeros((0, self.nvar))
        if rates:  # T int |w|^2 dt over the Gauss points (weights h/2)
            w = 0.5 * T / self.zm.N
            out["rate_cost"] = T * w * float(np.einsum("ga,ga->", ev.W, ev.W))
            out["rate_grad"] = T * w * 2.0 * np.einsum("ga,gaj->j", ev.W, ev.dW)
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
            P.append(self.points(self.r_g(s[k]), R[k], d))
        return np.array(P), Jd

    def _segment(self, P: np.ndarray) -> np.ndarray:
        """Vectors from the straight segment (its start -> p_target) to the points ``P`` (m;
        several end-effectors: each from its own segment)."""
        if self.k > 1:
            out = np.empty_like(P)
            for i in range(0, 3 * self.k, 3):
                D, rel = self.seg_d[i:i + 3], P[:, i:i + 3] - self.seg0[i:i + 3]
                dd = float(D @ D)
                u = np.clip(rel @ D / dd, 0.0, 1.0) if dd > 0 else np.zeros(len(P))
                out[:, i:i + 3] = rel - u[:, None] * D
            return out
        D = self.seg_d
        dd = float(D @ D)
        rel = P - self.seg0
        u = np.clip(rel @ D / dd, 0.0, 1.0) if dd > 0 else np.zeros(len(P))
        return rel - u[:, None] * D

    def reference_point(self, s: np.ndarray) -> np.ndarray:
        """The timed reference ``p0 + s_trap(t / T_task) D`` at normalised times ``s`` (world,
        m): from the segment's start to the target over the task (a re-plan from ``t0`` follows
        its task's reference from there: ``t = t0 + s T``, ``T_task = t0 + T``)."""
        prof = self.profile
        assert prof is not None
        u = (self.t0 + np.asarray(s, dtype=float) * self.T) / (self.t0 + self.T)
        return self.seg0 + np.array([prof.s(float(v)) for v in u])[:, None] * self.seg_d

    def path_error(self, P: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The end-effector points' vectors from what the tube is around (``ee_path``)."""
        if self.profile is None:
            return self._segment(P)
        return P - self.reference_point(s)

    def _tube(self, C, ev):
        """``(tol'^2 - |e|^2) / (2 tol' L) >= 0`` at the interior interval ends (``e``: from
        the straight segment or the timed reference, m; ``tol' = tube_factor tol``: the fine
        check is stricter)."""
        s = self.zm.s_nodes[1:-1]
        R = ev.R[1:-1]
        P, Jd = self.ee_positions(C, R, s, jac=True)
        E = self.path_error(P, s)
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
        held one, the target, rad) held at the interval ends (``tol' = hold_factor tol``)."""
        tol = self.hold_factor * self.opt.attitude_tolerance_rad
        phis = np.array([so3_log(Rk @ self.R_target.T) for Rk in ev.R[1:-1]])
        sc = 1.0 / (2.0 * tol)
        g = (tol * tol - np.einsum("ka,ka->k", phis, phis)) * sc
        G = np.empty((len(phis), self.m * self.n))
        for k, ph in enumerate(phis):
            G[k] = -2.0 * sc * (ph @ so3_left_jacobian_inv(ph) @ ev.dphi[k + 1])
        return g, G

    # -- the task matrix: conditioning and the singularity cost ------------------------------
    def scaled_G(self, q: np.ndarray) -> np.ndarray:
        """``G`` with the attitude rows times ``L`` (m/rad; the base at the identity, so base
        and world axes coincide; :mod:`spacearm.model.conditioning`, through the momentum
        quantities of :class:`~spacearm.model.momentum.Workspace`)."""
        if self.k > 1:  # the stacked task (base rate; every end-effector), base axes
            G = self._gzm.generalized(q)
            G[0:3] *= self.L
            return G
        st = self._gstate
        st.q[:] = q
        self._gws.compute(st)
        return task_matrix(self._gws, self.L)

    def sigma_min(self, q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """The smallest singular value of the scaled ``G`` at ``q``, its singular vectors and
        ``G``."""
        G = self.scaled_G(q)
        U, S, Vt = np.linalg.svd(G, full_matrices=False)
        return float(S[-1]), U[:, -1], Vt[-1], G

    def _sing_nodes(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, 11)

    def task_matrices(self, qs: np.ndarray, eps: float | None = None,
                      use_native: bool | None = None):
        """:meth:`scaled_G` at each joint vector of ``qs`` (P x n, rad) as one array (P x 6 x
        n) and, with ``eps``, at ``q +- eps e_j`` (two arrays P x n x 6 x n, else None); through
        the C++ twin when it is in use (``use_native=False``: the Python reference)."""
        qs = np.ascontiguousarray(qs, dtype=float)
        P, n = len(qs), self.n
        r = 3 + 3 * self.k
        G = np.empty((P, r, n))
        plus = minus = None
        if eps is not None:
            plus, minus = np.empty((P, n, r, n)), np.empty((P, n, r, n))
        nat = None if use_native is False else self._gpinfast
        if nat is not None:
            nat.task_matrices(P, qs, self.L, 0.0 if eps is None else eps, G, plus, minus)
            return G, plus, minus
        for k, q in enumerate(qs):
            G[k] = self.scaled_G(q)
            if eps is None:
                continue
            for j in range(n):
                qp = q.copy()
                qp[j] += eps
                plus[k, j] = self.scaled_G(qp)
                qm = q.copy()
                qm[j] -= eps
                minus[k, j] = self.scaled_G(qm)
        return G, plus, minus

    def _node_G(self, x: np.ndarray, s: np.ndarray, grad: bool, tag: str) -> dict:
        """Scaled ``G`` at the path's points ``s`` and, with ``grad``, at ``q +- eps e_j``
        (:meth:`task_matrices`; cached per path and point set)."""
        key = x[: self.nx].tobytes()
        if key != self._gkey:
            self._gkey, self._gcache = key, {}
        tag = tag + s.tobytes().hex()
        ent = self._gcache.get(tag)
        if ent is None or (grad and "plus" not in ent):
            C = x[: self.nx].reshape(self.m, self.n)
            qs = self.zm.joint_path(C, s)
            if grad:
                eps = FD_EPS
                G, plus, minus = self.task_matrices(qs, eps)
                ent = ent or {"q": qs, "G": G}
                ent["plus"], ent["minus"], ent["eps"] = plus, minus, eps
            else:
                ent = {"q": qs, "G": self.task_matrices(qs)[0]}
            self._gcache[tag] = ent
        return ent

    def singularity_cost(self, x: np.ndarray, grad: bool = True):
        """Mean over 11 points of ``-log det(G G^T)`` (see the module doc); gradient by
        central differences in the joint angles."""
        s = self._sing_nodes()
        B = self.basis.values(s)
        vals, dq = self._singularity_terms(x, s, grad)
        # the scaling of G's attitude rows by L shifts log det by a constant: compared with
        # the unscaled matrix of the cost's definition the value moves by 6 log L, not the
        # gradient
        shift = 6.0 * math.log(self.L)
        val = float(vals.sum()) + len(s) * shift
        g = np.zeros(self.nx)
        if grad:  # d/dC of sum_k ld(G(q(s_k))): sum_k B[k] (x) dld/dq
            g = (B.T @ dq).ravel()
        k = len(s)
        return val / k, g / k

    def _singularity_terms(self, x: np.ndarray, s: np.ndarray, grad: bool):
        """``-log det(G G^T)`` at the path's points ``s`` (P) and, with ``grad``, its central
        differences in the joint angles (P x n; else None): from the task matrices
        (:func:`neg_logdet_gram`), or the C++ twin's ``task_logdets`` (the same formula
        without the matrices; cached per path)."""
        if self._gpinfast is None:
            ent = self._node_G(x, s, grad, "sing")
            vals = neg_logdet_gram(ent["G"])
            if not grad:
                return vals, None
            return vals, (neg_logdet_gram(ent["plus"]) - neg_logdet_gram(ent["minus"])) / (
                2 * ent["eps"])
        key = x[: self.nx].tobytes()
        if key != self._gkey:
            self._gkey, self._gcache = key, {}
        tag = "singld" + s.tobytes().hex()
        ent = self._gcache.get(tag)
        if ent is None or (grad and "dq" not in ent):
            C = x[: self.nx].reshape(self.m, self.n)
            qs = np.ascontiguousarray(self.zm.joint_path(C, s))
            P, n = len(qs), self.n
            ld = np.empty(P)
            plus = minus = None
            if grad:
                plus, minus = np.empty((P, n)), np.empty((P, n))
            self._gpinfast.task_logdets(P, qs, self.L, FD_EPS, ld, plus, minus)
            ent = {"ld": ld}
            if grad:
                ent["dq"] = (plus - minus) / (2 * FD_EPS)
            self._gcache[tag] = ent
        return ent["ld"], ent["dq"] if grad else None

    def _conditioning(self, xf: np.ndarray):
        """``min((smin_w - thr') / sigma0, COND_CAP) >= 0`` per window of
        :data:`COND_WINDOW` consecutive conditioning points ``cond_s``; ``smin_w`` the smooth
        minimum over the window's points of their smooth minimum of the scaled ``G``'s
        singular values (``smin = -tau log sum exp(-sigma / tau)``: a lower bound of the
        smallest, by at most ``tau log(6 k)``; smooth where two singular values or two points
        trade places, and one constraint per window: many nearly active constraints along a
        singular surface would leave SLSQP's subproblem degenerate), ``thr' = cond_factor
        thr``; the gradient ``sum w u^T (dG/dq_j) v`` by central differences of ``G``."""
        thr = self.cond_factor * self.sigma_thr
        s = self.cond_s
        tau = COND_SMOOTH * self.sigma0
        ent = self._node_G(xf, s, False, "cond")
        Us, svals, Vts = np.linalg.svd(ent["G"], full_matrices=False)  # svals: points x 6
        windows = [np.arange(a, min(a + COND_WINDOW, len(s)))
                   for a in range(0, len(s), COND_WINDOW)]
        g = np.empty(len(windows))
        J = np.zeros((len(windows), self.nx))
        B = None
        for w, idx in enumerate(windows):
            Sw = svals[idx]
            lo = float(Sw.min())
            z = np.exp(-(Sw - lo) / tau)
            val = lo - tau * math.log(float(z.sum()))
            g[w] = min((val - thr) / self.sigma0, COND_CAP)
            if g[w] >= COND_CAP:
                continue
            ent = self._node_G(xf, s, True, "cond")
            if B is None:
                B = self.basis.values(s)
            W = z / z.sum()  # points x singular values
            eps = ent["eps"]
            for a, k in enumerate(idx):
                if W[a].max() < 1e-12:
                    continue
                dG = (ent["plus"][k] - ent["minus"][k]) / (2 * eps)  # n x 6 x n
                row = np.einsum("ai,jab,ib,i->j", Us[k], dG, Vts[k], W[a])
                J[w] += np.kron(B[k], row) / self.sigma0
        return g, J

    # -- torques ---------------------------------------------------------------------------
    def _normalised_rates(self, C: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint path's first and second derivatives in ``s`` at ``s`` (with the start
        motion's part)."""
        dqs = self.basis.values(s, 1) @ C
        ddqs = self.basis.values(s, 2) @ C
        if self.start_motion is not None:
            dqs = dqs + self.start_rates(s, 1)
            ddqs = ddqs + self.start_rates(s, 2)
        return dqs, ddqs

    def torques(self, C: np.ndarray, T: float, s: np.ndarray) -> np.ndarray:
        """The joint torques (N m) of the path at normalised times ``s`` (:mod:`.torque`)."""
        q = self.zm.joint_path(C, s, 0)
        dqs, ddqs = self._normalised_rates(C, s)
        return np.array([self.fid.torque(q[k], dqs[k], ddqs[k]) for k in range(len(s))]) / T**2

    def _torque(self, C: np.ndarray, T: float, s: np.ndarray):
        """``min(1 -+ tau_j / lim_j, CAP) >= 0`` at ``s`` (``lim`` the kept share of the torque
        limits), with the Jacobians in ``C`` and ``T`` (``tau = tau_s / T^2``)."""
        n = self.n
        q = self.zm.joint_path(C, s, 0)
        B0, B1, B2 = (self.basis.values(s, k) for k in (0, 1, 2))
        dqs, ddqs = self._normalised_rates(C, s)
        lim = self.tau_lim * self.torque_factor
        g = np.full(2 * n * len(s), CAP)
        G = np.zeros((len(g), self.nx))
        GT = np.zeros(len(g))
        for k in range(len(s)):
            tau_s = self.fid.torque(q[k], dqs[k], ddqs[k])
            r = tau_s / (T * T * lim)
            lo, hi = 2 * n * k, 2 * n * k + n
            g[lo:hi] = np.minimum(1.0 - r, CAP)
            g[hi:hi + n] = np.minimum(1.0 + r, CAP)
            if np.all(np.abs(r) < 1.0 - CAP + 1.0 - 1e-12) and np.all(np.abs(r) <= 0.0):
                continue
            if np.min(np.concatenate([1.0 - r, 1.0 + r])) >= CAP:
                continue
            _, Jq, Jv, Ja = self.fid.torque_jacobians(q[k], dqs[k], ddqs[k])
            dtau = (np.kron(B0[k], Jq) + np.kron(B1[k], Jv) + np.kron(B2[k], Ja))
            # dtau (n, m*n) over the coefficients in C's row-major order
            dr = dtau / (T * T * lim)[:, None]
            drT = -2.0 * r / T
            act_hi = (1.0 - r) < CAP
            act_lo = (1.0 + r) < CAP
            G[lo:hi][act_hi] = -dr[act_hi]
            GT[lo:hi][act_hi] = -drT[act_hi]
            G[hi:hi + n][act_lo] = dr[act_lo]
            GT[hi:hi + n][act_lo] = drT[act_lo]
        return g, G, GT

    # -- cost --------------------------------------------------------------------------------
    def _departure(self, xf: np.ndarray) -> np.ndarray:
        """The coefficients the objective's quadratic term measures (:attr:`cost_reference`)."""
        x = xf[: self.nx]
        return x if self.cost_reference is None else x - self.cost_reference

    def cost(self, xf):
        x = self._departure(xf)
        obj = self.opt.objective
        if obj == "smooth":
            f = float(x @ self.Hx @ x)
        elif obj == "joint_travel":
            f = float(x @ self.Hv @ x)
        elif obj == "base_rate":
            f = self._eval(xf)["rate_cost"] + REGULARISATION * float(x @ self.Hx @ x)
        else:  # time
            f = float(xf[self.nx]) + REGULARISATION * float(x @ self.Hx @ x)
        w = self.opt.singularity_weight
        if w > 0:
            f += w * self.singularity_cost(xf, grad=False)[0]
        return f

    def cost_grad(self, xf):
        x = self._departure(xf)
        obj = self.opt.objective
        if obj == "smooth":
            g = 2.0 * (self.Hx @ x)
        elif obj == "joint_travel":
            g = 2.0 * (self.Hv @ x)
        elif obj == "base_rate":
            g = self._eval(xf)["rate_grad"] + 2.0 * REGULARISATION * (self.Hx @ x)
        else:
            g = 2.0 * REGULARISATION * (self.Hx @ x)
        w = self.opt.singularity_weight
        if w > 0:
            g = g + w * self.singularity_cost(xf, grad=True)[1]
        if self.free_T:
            g = np.concatenate([g, [1.0]])
        return g

    # -- linear constraints ---------------------------------------------------------------
    def linear_constraints(self, s_grid: np.ndarray):
        """``A xf + b >= 0``: rate limits (times the margin; with a free ``T`` the bound is
        ``T`` times the limit) and joint limits (less their kept margin) at ``s_grid``."""
        n = self.n
        rows, rhs = [], []
        I = np.eye(n)
        F = self.start_motion  # a start in motion: the fixed terms' rates and angles
        if self.vlim is not None:
            inner = s_grid[(s_grid > 0.0) & (s_grid < 1.0)]
            A1 = np.kron(self.basis.values(inner, 1), I)
            lim = np.tile(self.vlim * self.opt.rate_margin, len(inner))
            keep = np.isfinite(lim)
            if self.free_T:  # T lim -+ B1 C >= 0 in (C, T / T_ref) (from rest only)
                col = (lim[keep] * self.T_ref)[:, None]
                rows += [np.hstack([-A1[keep], col]), np.hstack([A1[keep], col])]
                rhs += [np.zeros(int(keep.sum()))] * 2
            elif F is None:
                A1 = A1 / self.T
                rows += [-A1[keep], A1[keep]]
                rhs += [lim[keep], lim[keep]]
            else:  # -lim <= A1 x + off <= lim
                A1 = A1 / self.T
                off = (start_values(inner, 1) @ F / self.T).ravel()
                rows += [-A1[keep], A1[keep]]
                rhs += [lim[keep] - off[keep], lim[keep] + off[keep]]
        B0 = self.basis.values(s_grid, 0)
        A0 = self._full(np.kron(B0, I))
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

    def linear_violations(self, C: np.ndarray, T: float, s_fine: np.ndarray) -> np.ndarray:
        """The points of ``s_fine`` where a rate (beyond its margin) or joint limit (less its
        kept margin) is violated: the local maxima of the violation, per joint."""
        dq = self._normalised_rates(C, s_fine)[0] / T
        q = self.zm.joint_path(C, s_fine, 0)
        viol = np.full(dq.shape, -np.inf)
        if self.vlim is not None:
            viol = np.abs(dq) / (self.vlim * self.opt.rate_margin) - 1.0
        viol = np.maximum(viol, np.maximum(self.lo_kept - q, q - self.up_kept))
        return _local_maxima(viol, s_fine, 0.0)

    # -- the check ---------------------------------------------------------------------------
    def check(self, C: np.ndarray, T: float | None = None) -> dict:
        """Final errors and the constraints on a fine grid (control-cycle resolution)."""
        T = self.T if T is None else float(T)
        fine = self.path(max(4 * self.opt.intervals, 200), T)
        ev = fine.evaluate(C, derivs=False)
        RT = ev.R[-1]
        e_att = so3_log(RT @ self.R_target.T)
        e_ee = self.points(self.r_g(1.0, T), RT, ev.d_T) - self.p_target
        s = fine.s_nodes
        out = {"e_att": float(np.linalg.norm(e_att)), "e_ee": float(np.linalg.norm(e_ee)),
               "integrations": 1, "T": T}
        if self.k > 1:  # each end-effector's error (m); "e_ee" the largest
            each = self.hand_norms(e_ee)
            out["e_ee_each"] = [float(v) for v in each]
            out["e_ee"] = float(each.max())
        dq = fine.joint_path(C, s, 1)
        q = fine.joint_path(C, s, 0)
        out["rate_ratio"] = (float(np.max(np.abs(dq) / self.vlim))
                             if self.vlim is not None else 0.0)
        margin = np.minimum(q - self.lo, self.up - q)
        out["limit_margin"] = float(np.min(margin))
        P, _ = self.ee_positions(C, ev.R, s, jac=False)
        E = self.path_error(P, s)
        if self.k == 1:
            dev = np.linalg.norm(E, axis=1)
            out["reach"] = float(np.max(np.linalg.norm(P - self.r_g(s, T), axis=1)))
        else:  # the largest of the end-effectors' (each from its own segment)
            dev = self.hand_norms(E).max(axis=1)
            out["reach"] = float(np.max(self.hand_norms(P - np.tile(self.r_g(s, T),
                                                                     self.k))))
        out["path_dev"] = float(np.max(dev))
        out["path_dev_t"] = self.t0 + float(s[int(np.argmax(dev))] * T)
        # the attitude's largest excursion: from the hold (the target) of a reactionless task,
        # else from the path's start
        ref = self.R_target if self.reactionless else self.R0
        out["att_dev"] = float(max(np.linalg.norm(so3_log(Rk @ ref.T)) for Rk in ev.R))
        if self.clear is not None:
            out.update(self.clear.check(C, s, ev.R, T))
        if self.sigma_thr > 0:
            sig = np.linalg.svd(self.task_matrices(q)[0], compute_uv=False)[:, -1]
            k = int(np.argmin(sig))
            out["sigma_min"], out["sigma_t"] = float(sig[k]), self.t0 + float(s[k] * T)
            out["sigma_thr"] = self.sigma_thr
            low = _local_maxima((self.sigma_thr * (1.0 + COND_ACTIVATE) - sig)[:, None], s, 0.0)
            # the end configuration is imposed just before it (at s = 1 the row in the end
            # point's coefficients alone troubles SLSQP's line search)
            out["sigma_low"] = np.unique(np.clip(low, 0.0, 1.0 - 0.5 / len(s)))
        if self.tau_lim is not None:
            tau = self.torques(C, T, s)
            ratio = np.abs(tau) / self.tau_lim
            k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
            out["torque_ratio"] = float(ratio[k, j])
            out["torque_t"], out["torque_joint"] = self.t0 + float(s[k] * T), int(j)
            out["torque_peak_Nm"] = float(abs(tau[k, j]))
            full = np.abs(tau) / self.tau_lim_full
            out["torque_full_ratio"] = float(np.max(full))
            out["torque_high"] = _local_maxima(ratio - TORQUE_ACTIVATE, s, 0.0)
        return out


def _local_maxima(viol: np.ndarray, s: np.ndarray, above: float) -> np.ndarray:
    """The points of ``s`` where a column of ``viol`` (len(s), k) is above ``above`` at a
    local maximum."""
    out = set()
    for j in range(viol.shape[1]):
        v = viol[:, j]
        for i in range(len(v)):
            if v[i] > above and (i == 0 or v[i] >= v[i - 1]) and (
                    i == len(v) - 1 or v[i] >= v[i + 1]):
                out.add(float(s[i]))
    return np.array(sorted(out))


def solve_optimal(problem: OptimalProblem, C0: np.ndarray | None = None, *,
                  T0: float | None = None, progress: Callable[[str], None] | None = None,
                  stage: str = "", deadline: float | None = None) -> OptimalSolution:
    """:func:`_solve` on one BLAS thread (see :mod:`._blas`)."""
    with single_thread_blas():
        return _solve(problem, C0, T0=T0, progress=progress, stage=stage, deadline=deadline)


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
    if "clear_viol" in chk:
        v.append(chk["clear_viol"])
    if "sigma_min" in chk:
        v.append(pr.sigma_thr / max(chk["sigma_min"], 1e-300))
    if "torque_ratio" in chk:
        v.append(chk["torque_ratio"])
    return float(max(v)) if all(math.isfinite(x) for x in v) else math.inf


def problems_of(pr: OptimalProblem, chk: dict) -> list[str]:
    """What a checked path misses, each with its size (the reasons' words)."""
    opt = pr.opt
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
        what = ("the timed reference" if opt.ee_path == "trajectory"
                else "the straight line")
        problems.append(f"end-effector {chk['path_dev'] * 1e3:.3f} mm from {what} at "
                        f"t={chk['path_dev_t']:.3f} s > {opt.path_tolerance_m * 1e3:g} mm")
    if pr.reactionless and chk["att_dev"] > opt.attitude_tolerance_rad * 1.001:
        problems.append(f"base attitude left its hold by {math.degrees(chk['att_dev']):.4g} "
                        "deg")
    if chk.get("clear_viol", 0.0) > 1.0:
        d = chk["clear_pair_d"]
        what = "in contact" if d <= 0 else f"{d * 1e3:.3g} mm apart"
        problems.append(f"{chk['clear_pair_label']} {what} at t={chk['clear_pair_t']:.3f} s "
                        f"(margin {chk['clear_pair_margin'] * 1e3:.3g} mm)")
    if "sigma_min" in chk and chk["sigma_min"] < pr.sigma_thr:
        problems.append(f"smallest singular value of G {chk['sigma_min']:.3g} m/rad at "
                        f"t={chk['sigma_t']:.3f} s < {pr.sigma_thr:.3g} m/rad "
                        f"(planner.conditioning_margin = {opt.conditioning_margin:g} of "
                        f"{pr.sigma0:.3g} at q0)")
    if chk.get("torque_ratio", 0.0) > 1.0:
        j = chk["torque_joint"]
        problems.append(f"joint {j + 1} torque {chk['torque_peak_Nm']:.4g} N m at "
                        f"t={chk['torque_t']:.3f} s > {pr.tau_lim[j]:.4g} N m "
                        f"({opt.torque_fraction:g} of its limit)")
    return problems


def _solve(problem: OptimalProblem, C0: np.ndarray | None = None, *, T0: float | None = None,
           progress: Callable[[str], None] | None = None, stage: str = "",
           deadline: float | None = None) -> OptimalSolution:
    """Solve the problem from ``C0`` (default: rest at ``q0``; ``T0`` the initial duration of
    the ``time`` objective); the answer is the best path of the rounds by :func:`_violation`
    (an acceptable one with the least cost, else the least violation).

    SLSQP runs in the coordinates ``y = U x`` with ``U^T U`` the cost's quadratic metric (its
    Cholesky factor): there the cost's curvature is the identity that SLSQP's quasi-Newton
    model starts from. ``deadline``: the wall-clock guard's end (``time.perf_counter()``;
    default ``planner.time_limit_s`` from now)."""
    pr, opt = problem, problem.opt
    t0 = time.perf_counter()
    if deadline is None and opt.time_limit_s > 0:
        deadline = t0 + opt.time_limit_s
    pr.zm.integrations = 0
    nx = pr.nx
    U = np.linalg.cholesky(pr.H_metric).T  # H = U^T U
    Ui = np.linalg.inv(U)  # x = Ui y
    x0 = np.zeros(nx) if C0 is None else np.asarray(C0, dtype=float).ravel()
    xf0 = pr.pack(x0.reshape(pr.m, pr.n), T0)
    Tf = np.eye(pr.nvar)  # xf = Tf yf
    Tf[:nx, :nx] = Ui
    y0 = y_start = np.linalg.solve(Tf, xf0)

    def X(y):
        return Tf @ y

    cons = [
        {"type": "eq", "fun": lambda y: pr._eval(X(y))["eq"],
         "jac": lambda y: pr._eval(X(y))["eq_jac"] @ Tf},
    ]
    guard_hit = [False]

    def guard(intermediate_result=None) -> None:  # the optional wall-clock guard
        if deadline is not None and time.perf_counter() > deadline:
            guard_hit[0] = True
            raise StopIteration

    bounds = None
    if pr.free_T:  # T between 1 ms and 100 times the initial duration
        bounds = [(None, None)] * nx + [(1e-3 / pr.T_ref, 100.0)]
    s_grid = np.linspace(0.0, 1.0, opt.check_points)
    s_fine = np.linspace(0.0, 1.0, 1001)
    nit = 0
    best: tuple | None = None  # (not acceptable, violation or cost, C, T, chk, res)
    rounds = 0
    if C0 is not None:  # a warm start: impose from the start what its path comes near
        Cw, Tw = pr.split(xf0)
        chk_w = pr.check(Cw, Tw)
        if _violation(pr, chk_w) <= 1.0 and np.all(np.isfinite(Cw)):
            # an acceptable warm start is the answer unless a round finds a better one
            kept = SimpleNamespace(status=0, success=True, nit=0,
                                   message="the warm start, kept (no round did better)")
            best = (False, pr.cost(xf0), Cw.copy(), Tw, chk_w, kept)
        (grid, _), _ = _refine(pr, chk_w, Cw, Tw, s_fine, s_grid)
        if len(grid):
            s_grid = grid
    for _round in range(opt.max_rounds):  # add what the fine check finds the path near
        rounds += 1
        cons_r = list(cons)
        nonlinear = pr._eval(X(y0))["ineq"]
        if len(nonlinear):
            cons_r.append({"type": "ineq", "fun": lambda y: pr._eval(X(y))["ineq"],
                           "jac": lambda y: pr._eval(X(y))["ineq_jac"] @ Tf})
        lin = pr.linear_constraints(s_grid)
        if lin is not None:
            A, b = lin
            Ay = A @ Tf
            cons_r.append({"type": "ineq", "fun": lambda y, Ay=Ay, b=b: Ay @ y + b,
                           "jac": lambda y, Ay=Ay: Ay})
        res = minimize(lambda y: pr.cost(X(y)), y0, jac=lambda y: pr.cost_grad(X(y)) @ Tf,
                       method="SLSQP", constraints=cons_r, callback=guard, bounds=bounds,
                       options={"maxiter": opt.max_iterations, "ftol": 1e-9})
        nit += int(res.nit)
        xr = X(res.x)
        Cr, Tr = pr.split(xr)
        chk = pr.check(Cr, Tr)
        viol = _violation(pr, chk)
        cost = pr.cost(xr)
        key = (viol > 1.0, viol if viol > 1.0 else cost)
        if np.all(np.isfinite(Cr)) and (best is None or key < best[:2]):
            best = (*key, Cr.copy(), Tr, chk, res)
        if progress is not None:
            progress(f"optimal: {stage}round {rounds}/{opt.max_rounds}: {int(res.nit)} "
                     f"iterations ({nit} in all), acceptance {viol:.3g} (<= 1 meets), cost "
                     f"{cost:.4g}" + (f", T = {Tr:.4g} s" if pr.free_T else "")
                     + f", {time.perf_counter() - t0:.1f} s")
        if guard_hit[0]:
            break
        if viol <= 1.0 and (res.success or not pr.free_T):
            # acceptable on the fine check (every constraint on 1001 points): a further
            # round could only trade cost against constraints the path already keeps
            break
        if not res.success and (chk["e_att"] > opt.attitude_tolerance_rad
                                or chk["e_ee"] > opt.ee_tolerance_m):
            break  # no refinement helps a solve that misses the targets
        again, restart = _refine(pr, chk, Cr, Tr, s_fine, s_grid)
        if again and len(again[0]):
            s_grid = again[0]
        y0 = res.x
        if restart:  # from the start again
            pr.invalidate()
            y0 = y_start
        if not again[1]:
            break
    if best is None:  # every round diverged: the last one, as it is
        Cl, Tl = pr.split(X(res.x))
        best = (True, math.inf, Cl, Tl, chk, res)
    _, _, C, T, chk, res = best
    integrations = pr.zm.integrations + rounds  # and each round's fine check
    elapsed = time.perf_counter() - t0
    problems = problems_of(pr, chk)
    ok = not problems
    if not ok and chk["rate_ratio"] >= 0.999 * opt.rate_margin:
        problems.append("the joint-rate limits bind: the motion may be too large for the "
                        "duration and the limits")
    if not ok and chk["e_ee"] > opt.ee_tolerance_m:
        reach = float(np.max(pr.hand_norms(pr.p_target - np.tile(pr.r_g(1.0), pr.k))))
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
        message=str(res.message), stopped_by=stopped, rounds=rounds, duration_s=T, check=chk,
        extra=({"final_ee_errors_mm": [v * 1e3 for v in chk["e_ee_each"]],
                "ee_links": list(pr.robot.ee_links)} if "e_ee_each" in chk else {}),
    )


def _refine(pr: OptimalProblem, chk: dict, C: np.ndarray, T: float, s_fine: np.ndarray,
            s_grid: np.ndarray) -> tuple[tuple[np.ndarray, bool], bool]:
    """What the next round adds after the fine check ``chk`` of the path ``(C, T)``: the rate
    and joint-limit grid's new points, the tube's and hold's narrowing, the clearance pairs
    and buffer, the conditioning and torque points. Returns ((new grid or empty, again),
    restart from the start)."""
    opt = pr.opt
    again, restart = False, False
    extra = pr.linear_violations(C, T, s_fine)
    grid = np.zeros(0)
    if len(extra):
        grid = np.union1d(s_grid, extra)
        again = True
        # with a tube or a hold the refined problem starts from the start again
        restart = opt.path_tolerance_m is not None or pr.reactionless
    if opt.path_tolerance_m is not None and chk["path_dev"] > opt.path_tolerance_m:
        pr.tube_factor *= 0.995 * opt.path_tolerance_m / chk["path_dev"]  # narrower at nodes
        again = restart = True
    if pr.reactionless and chk["att_dev"] > opt.attitude_tolerance_rad:
        pr.hold_factor *= 0.995 * opt.attitude_tolerance_rad / chk["att_dev"]
        again = restart = True
    if pr.clear is not None:  # new pairs: from the start if one is in contact, else on
        added, contact, narrowed = pr.clear.refine(chk)
        if added or narrowed:
            again = True
        if contact:
            restart = True
    if pr.sigma_thr > 0 and len(chk.get("sigma_low", ())):
        want = chk["sigma_low"]
        if not len(pr.cond_s):  # the first time: all along (the path will move)
            want = np.union1d(want, pr.zm.s_nodes[1:-1])
        new = _new_points(pr.cond_s, want, np.zeros(0))
        if chk["sigma_min"] < pr.sigma_thr:
            pr.cond_factor *= 1.0 + opt.clearance_buffer
            again = True
        if len(new):
            pr.cond_s = np.union1d(pr.cond_s, new)
            again = True
    if pr.tau_lim is not None and len(chk.get("torque_high", ())):
        new = _new_points(pr.tau_s, chk["torque_high"], np.zeros(0))
        if len(new):
            pr.tau_s = np.union1d(pr.tau_s, new)
            again = True
        if chk["torque_ratio"] > 1.0 and len(pr.tau_s):  # above it between the points
            pr.torque_factor *= 0.995 / chk["torque_ratio"]
            again = True
    if again:
        pr.invalidate()
    return (grid, again), restart


def _new_points(have: np.ndarray, want: np.ndarray, also: np.ndarray) -> np.ndarray:
    """The points of ``want`` not within 1e-9 of one in ``have`` or ``also``."""
    known = np.concatenate([have, also])
    return np.array([w for w in want if not len(known) or np.min(np.abs(known - w)) > 1e-9])
