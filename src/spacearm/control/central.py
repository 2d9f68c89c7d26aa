"""The central controller's planning part (paper Fig. 1 and Fig. 4): references, feedback,
the planner and the joint-rate limit, as one step function over an explicit state.

Each control cycle at time ``t`` and measured state:

1. references: end-effector point on a straight line with a trapezoidal velocity profile;
   base attitude on a constant-axis rotation (SLERP) with a trapezoidal angle profile, or
   held (reactionless, ``w_b = 0``);
2. feedback (gains 0 = open loop, the paper's default): ``x_dot = v_ref + k_ee (p_ref - p)``,
   ``w_b = w_ref + k_att e`` with ``e`` the quaternion attitude error (world);
3. the planner gives ``dq`` (with the run's momentum ``L0``, ``x0_dot = P0 / M``: zero for a
   start at rest, the paper's case; docs/paper-notes.md, "Nonzero momentum"); if it exceeds a
   joint-rate limit the whole vector is scaled by one factor ``rate_scale <= 1`` (direction
   kept);
4. the base twist from momentum conservation for that ``dq`` (eq. 6 with ``L0``, ``P0``).

The same object serves the kinematic, the dynamic and the real-time simulations.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

import numpy as np

from spacearm.inputs import default, text_default
from spacearm.maths.attitude import attitude_error, attitude_error_f, quat_from_euler_zyx
from spacearm.maths.trajectory import HoldAttitude, LinearPath, SlerpAttitudePath, Trapezoid
from spacearm.model.robot import SpaceRobot, State
from spacearm.native import kernels
from spacearm.planners import PlannerParams, make_planner
from spacearm.telemetry import schema

#: the slots of :attr:`CentralController.head` (cmd_v .. base_ref_q of a log row's central
#: block, in the telemetry schema's order)
_HEAD = schema.layout(1, dynamic=False)
_C0 = _HEAD.central.start


def _head(name: str) -> slice:
    s = _HEAD[name]
    return slice(s.start - _C0, s.stop - _C0)


HEAD = _HEAD.head.stop
_FAST_ATT = (SlerpAttitudePath, HoldAttitude)
_ZERO3 = np.zeros(3)  # never written
_refs_fn = kernels.symbol("sa_central_refs")
_post_fn = kernels.symbol("sa_central_post")
if _refs_fn is None or _post_fn is None:
    _refs_fn = _post_fn = None
else:
    _refs_fn.restype = ctypes.c_int
    _post_fn.restype = ctypes.c_double


def _c_ready(a) -> bool:
    """Can a kernel read ``a`` in place (C-contiguous float64)?"""
    return isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous


@dataclass
class TaskConfig:
    """The robot's two tasks (SI): end-effector displacement (world, m), base attitude target
    as ZYX (roll, pitch, yaw) rad from the initial attitude, or reactionless; timing (s).

    Built from the scenario's ``[task]`` table (:class:`~spacearm.config.scenario.TaskSpec`).
    Not the real-time *tasks* (processes) of :mod:`spacearm.runners.tasks`: docs/architecture.md,
    "Names"."""

    ee_displacement_m: tuple[float, float, float]
    base_attitude_rad: tuple[float, float, float] | None = None
    reactionless: bool = False
    duration_s: float = 10.0
    ramp_s: float = 2.0
    hold_s: float = 0.0


@dataclass
class ControlGains:
    """Feedback gains (1/s) on the end-effector position and base attitude errors."""

    k_ee: float = 0.0
    k_att: float = 0.0


#: step 2c pushes a pair apart below this multiple of its margin
COLLISION_ACTIVATE = 2.0
#: what step 2c keeps unchanged (``planner.collision_avoidance_keeps``)
COLLISION_KEEPS: tuple[str, ...] = ("both", "attitude")


class CentralController:
    """References + feedback + planner + joint-rate limit. ``step`` returns the cycle's joint
    rates; the cycle's values are then in :attr:`head` (cmd_v, cmd_w, rate_scale, ee_ref,
    base_ref_q), :attr:`dq`, :attr:`v_b`, :attr:`w_b` (world), :attr:`result` (the planner's
    :class:`~spacearm.planners.PlanResult`), :attr:`ee_err_m`, :attr:`att_err_rad`; all are
    reused by the next cycle."""

    def __init__(
        self,
        robot: SpaceRobot,
        algorithm: str,
        task: TaskConfig,
        params: PlannerParams | None = None,
        gains: ControlGains | None = None,
        rate_limit: np.ndarray | None = None,
        hold_limits: bool = False,
        dt: float = default("planner.dt_s"),
        limit_avoidance: float = 0.0,
        collision_avoidance: float = 0.0,
        collision=None,
        collision_keeps: str = text_default("planner.collision_avoidance_keeps"),
    ) -> None:
        self.robot = robot
        self.algorithm = algorithm
        self.task = task
        self.params = params or PlannerParams()
        self.gains = gains or ControlGains()
        n = robot.n
        if rate_limit is not None:
            rate_limit = np.asarray(rate_limit, dtype=float)
            if rate_limit.shape != (n,):
                raise ValueError(f"rate_limit must have {n} entries")
            if not np.all(rate_limit > 0):
                raise ValueError("rate limits must be positive")
            if np.all(~np.isfinite(rate_limit)) or np.all(rate_limit >= 1e9):
                rate_limit = None
        self.rate_limit = rate_limit
        self._rate_limit_list = None if rate_limit is None else rate_limit.tolist()
        self.ws = robot.workspace()
        self.planner = make_planner(algorithm, n, self.params, reactionless=task.reactionless)
        self.profile = Trapezoid(task.duration_s, task.ramp_s)
        self.ee_path: LinearPath | None = None
        self.att_path = None
        self.dq = np.zeros(n)
        self.v_b = np.zeros(3)
        self.w_b = np.zeros(3)
        #: the cycle's command and references in the order of a log row: cmd_v (3), cmd_w
        #: (3), rate_scale, ee_ref (3), base_ref_q (4, the base attitude reference, a
        #: quaternion); the named arrays below are views of it
        self.head = np.zeros(HEAD)
        self.cmd_v = self.head[_head("cmd_v")]
        self.cmd_w = self.head[_head("cmd_w")]
        self.rate_scale = 1.0
        self.ee_ref = self.head[_head("ee_ref")]
        self.base_ref_q = self.head[_head("base_ref_q")]
        self.base_ref_q[0] = 1.0
        self.head[_head("rate_scale")] = 1.0
        #: how steps 1-4 around the planner are evaluated: "native" (the kernels
        #: ``sa_central_refs`` / ``sa_central_post``, the default when built), "floats"
        #: (Python floats, the default without them) or "arrays" (numpy, the reference); the
        #: same arithmetic (tests/parity/test_fast_central.py)
        self.impl = "native" if _refs_fn is not None else "floats"
        self._c_objs: tuple = ()  # what the arguments were bound to
        self._c_refs: tuple = ()
        self._c_post: tuple = ()
        self._c_par = np.zeros(8)
        self._c_err = np.zeros(2)
        self._c_keep: tuple = ()
        self.att_err_rad = 0.0
        self.ee_err_m = 0.0
        self.result = None
        self.rate_limit_engaged_cycles = 0
        # step 5 (``hold_limits``, robot.on_joint_limit = "hold"): the joints of finite URDF
        # position limits never plan beyond them within the next cycle ``dt``
        lo = np.array(robot.lower_limits, dtype=float)
        hi = np.array(robot.upper_limits, dtype=float)
        finite = (lo > -1e9) | (hi < 1e9)
        self.hold_limits = bool(hold_limits and np.any(finite))
        self._lo, self._hi, self._limit_dt = lo, hi, float(dt)
        self._rlo, self._rhi = np.zeros(n), np.zeros(n)
        # step 2b (``limit_avoidance`` k > 0, 1/s): the planner's rates plus, in the null space
        # of both tasks [I_M; J_M] (one dimension for n = 7), -k D (q - q_mid): a pull towards
        # the middle of each joint's range, weighted by D = diag(h_ref^2 / h_j^2) (h_j: half
        # range, h_ref: the smallest; unlimited joints 0). It changes neither task.
        self.k_avoid = float(limit_avoidance)
        half = np.where(finite, 0.5 * (hi - lo), np.inf)
        self._mid = np.where(finite, 0.5 * (hi + lo), 0.0)
        h_ref = float(np.min(half)) if np.any(finite) else 1.0
        self._wavoid = np.where(finite, (h_ref / half) ** 2, 0.0)
        if not np.any(finite):
            self.k_avoid = 0.0
        # step 2c (``collision_avoidance`` k > 0, 1/s, with a collision model): a push apart of
        # every checked pair closer than COLLISION_ACTIVATE times its margin (:meth:`_repel`),
        # in the null space of both tasks (``collision_keeps = "both"``: it changes neither)
        # or of the attitude task alone (``"attitude"``: the end-effector task yields to it)
        if collision_keeps not in COLLISION_KEEPS:
            raise ValueError(f"collision_keeps must be one of {COLLISION_KEEPS}")
        self.repel_keeps_ee = collision_keeps == "both"
        self.k_repel = float(collision_avoidance) if collision is not None and len(
            collision) else 0.0
        self._cws = collision.workspace() if self.k_repel else None
        #: cycles in which step 2c pushed a pair apart
        self.repel_cycles = 0
        #: cycles in which step 5 held a joint at (towards) its limit; the joints held then
        self.limit_held_cycles = 0
        self.limit_held = np.zeros(n, dtype=bool)
        #: the planner supplies the task references (the global planner; set by reset)
        self.own_paths = False
        #: the code of the global planner's re-plan taking effect this cycle (the log's
        #: ``replan`` column; set by the dynamic runs' central task, 0 otherwise)
        self.replan_event = 0.0
        #: the system's momentum, conserved: ``P0`` (kg m/s) and ``L0`` about the CoM (kg m^2/s),
        #: world, from the state :meth:`reset` anchors at (the model's); ``x0_dot = P0 / M``
        self.P0 = np.zeros(3)
        self.L0 = np.zeros(3)
        self.x0_dot = np.zeros(3)
        #: the momentum is nonzero (the planners get ``L0``, ``x0_dot``; else None, eq. 6 at
        #: rest)
        self.moving = False

    def write_result(self, r: np.ndarray, at) -> None:
        """This cycle's planner diagnostics and task errors into a log row ``r``: the fields
        ``R1`` .. ``ee_err_mm`` of the schema's central group, at the slices ``at`` (name ->
        slice, absolute in a row or relative to its central block)."""
        res = self.result
        r[at["R1"]] = res.R1
        r[at["R2"]] = res.R2
        r[at["sv_IM"]] = res.sv_I_M
        r[at["sv_JM"]] = res.sv_J_M
        r[at["sv_JMP"]] = res.sv_J_M_P
        r[at["singularity"]] = res.singularity
        r[at["inverse_engaged"]] = 1.0 if res.inverse_engaged else 0.0
        r[at["att_err_deg"]] = math.degrees(self.att_err_rad)
        r[at["ee_err_mm"]] = self.ee_err_m * 1e3
        r[at["replan"]] = self.replan_event

    def reset(self, state: State) -> None:
        """Anchor the references at the initial state (end-effector point, base attitude) and
        take the system's momentum from it (conserved from then on)."""
        ws = self.ws
        P, L = ws.momentum(state)  # computes ws at the state
        self.set_momentum(P, L)
        p0 = ws.p_ee_world.copy()
        self.ee_path = LinearPath(p0, np.array(self.task.ee_displacement_m), self.profile)
        q0 = state.base_quat_wxyz.copy()
        if self.task.reactionless or self.task.base_attitude_rad is None:
            self.att_path = HoldAttitude(q0)
        else:
            from spacearm.maths.attitude import quat_mul

            target = quat_mul(quat_from_euler_zyx(*self.task.base_attitude_rad), q0)
            self.att_path = SlerpAttitudePath(q0, target, self.profile)
        self.follow_planner_paths()

    def follow_planner_paths(self) -> None:
        """Take the planner's own task trajectories as the references, if it has them (the
        global planner; again after a re-plan replaced its path)."""
        paths = getattr(self.planner, "reference_paths", None)
        self.own_paths = paths is not None
        if paths is not None:
            self.ee_path, self.att_path = paths()

    def set_momentum(self, P: np.ndarray, L: np.ndarray) -> None:
        """The system's linear momentum ``P`` (kg m/s) and angular momentum ``L`` about its CoM
        (kg m^2/s), world axes, for every cycle from now on."""
        self.P0[:] = P
        self.L0[:] = L
        self.x0_dot[:] = self.P0 / self.robot.total_mass
        self.moving = bool(np.any(self.P0) or np.any(self.L0))
        self._c_objs = ()  # rebind the kernels' arguments

    def _momentum_args(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(L0, x0_dot)`` for the planner: None at rest (eq. 6 with L0 = 0, the paper's)."""
        return (self.L0, self.x0_dot) if self.moving else (None, None)

    def _base_twist(self, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Step 4: the base twist (world) for ``dq`` from momentum conservation."""
        if self.moving:
            return self.ws.base_velocity(dq, self.P0, self.L0)
        return self.ws.base_velocity_zero(dq)

    def set_params(self, params: PlannerParams, gains: ControlGains | None = None) -> None:
        """Change the planner parameters (and gains) at a cycle boundary."""
        self.params = params
        if getattr(self.planner, "keeps_on_params", False):
            self.planner.params = params
        else:
            self.planner = make_planner(self.algorithm, self.robot.n, params,
                                        reactionless=self.task.reactionless)
        if gains is not None:
            self.gains = gains

    def _references(self, t: float, state: State) -> None:
        """Steps 1-2 (references, errors, feedback) on arrays: the reference path. Needs
        ``ws`` computed at ``state``."""
        ws = self.ws
        ee_path, att = self.ee_path, self.att_path
        self.ee_ref[:] = ee_path.position(t)
        self.base_ref_q[:] = att.attitude(t)
        e_pos = self.ee_ref - ws.p_ee_world
        e_att, ang = attitude_error(self.base_ref_q, state.base_quat_wxyz)
        self.ee_err_m = math.sqrt(float(e_pos @ e_pos))
        self.att_err_rad = float(ang)
        g = self.gains
        self.cmd_v[:] = ee_path.velocity(t)
        self.cmd_w[:] = att.omega(t)
        if g.k_ee:
            self.cmd_v += g.k_ee * e_pos
        # reactionless: w_b = 0 (eqs. 20, 30), unless the planner has its own attitude path
        # (the global planner's, reactionless or not, is fed back on)
        if g.k_att and (not self.task.reactionless or self.own_paths):
            self.cmd_w += g.k_att * e_att

    def _references_f(self, t: float, state: State) -> None:
        """:meth:`_references` with the values in Python floats (same arithmetic, per
        component), written into :attr:`head` in one assignment."""
        ee_path, att = self.ee_path, self.att_path
        p_ref, v = ee_path.position_velocity_f(t)
        q_ref, w = att.attitude_omega_f(t)
        px, py, pz = p_ref
        ax, ay, az = self.ws.p_ee_world.tolist()
        ex, ey, ez = px - ax, py - ay, pz - az  # e_pos = p_ref - p
        self.ee_err_m = math.sqrt(ex * ex + ey * ey + ez * ez)
        rx, ry, rz, self.att_err_rad = attitude_error_f(*q_ref, *state.base_quat_wxyz.tolist())
        g = self.gains
        if g.k_ee:  # x_dot = v_ref + k_ee e_pos
            k = g.k_ee
            v = [v[0] + k * ex, v[1] + k * ey, v[2] + k * ez]
        if g.k_att and not self.task.reactionless:  # w_b = w_ref + k_att e_att
            k = g.k_att
            w = [w[0] + k * rx, w[1] + k * ry, w[2] + k * rz]
        self.head[:] = [*v, *w, self.rate_scale, *p_ref, *q_ref]

    def _bind_c(self) -> bool:
        """Bind the kernels' arguments to the current paths, workspace and planner result
        (again when one of them is replaced); False when the kernels do not apply."""
        ee, att, ws, res = self.ee_path, self.att_path, self.ws, self.planner.result
        o = self._c_objs
        if o and (ee is o[0] and att is o[1] and ws is o[2] and res is o[3] and res.dq is o[4]
                  and self.rate_limit is o[5]):
            return bool(self._c_refs)
        self._c_objs = (ee, att, ws, res, res.dq, self.rate_limit)
        self._c_refs = self._c_post = ()
        hold = type(att) is HoldAttitude
        prof = ee.profile if type(ee) is LinearPath else None
        if (prof is None or type(prof) is not Trapezoid or not ws.uses_native
                or not (hold or (type(att) is SlerpAttitudePath and att.profile is prof))
                or not all(_c_ready(a) for a in (res.dq, ws.I_S_inv, ws.I_M, ws.J_Tw,
                                                 ws.A_vw, ws.p_ee_world, ws._x))):
            return False
        rotvec = _ZERO3 if hold else att.rotvec
        arrays = (ee.p0, ee.displacement, rotvec, att.q0)
        if not all(_c_ready(a) for a in arrays) or not (
                self.rate_limit is None or _c_ready(self.rate_limit)):
            return False
        par = self._c_par
        par[0:4] = (prof.duration_s, prof.ramp_s, prof.peak_rate, prof.accel)
        par[6] = 1.0 if self.task.reactionless else 0.0
        par[7] = 1.0 if hold else 0.0
        P = kernels.ptr
        q_meas = ws._x[3:7]  # the quaternion of the state ws.compute copied in
        self._c_refs = (P(par), *(P(a) for a in arrays), P(ws.p_ee_world), P(q_meas),
                        P(self.head), P(self._c_err))
        lim = None if self.rate_limit is None else P(self.rate_limit)
        P0, L0 = (self.P0, self.L0) if self.moving else (_ZERO3, _ZERO3)
        self._c_post = (ctypes.c_int(self.robot.n), P(res.dq), lim, P(self.dq),
                        P(ws.I_S_inv), P(ws.I_M), P(ws.J_Tw), P(ws.A_vw),
                        ctypes.c_double(ws._M), P(P0), P(L0), P(self.v_b), P(self.w_b),
                        P(self.head))
        self._c_keep = (arrays, q_meas)
        return True

    def step(self, t: float, state: State, record: bool = True,
             q_limit: np.ndarray | None = None) -> np.ndarray:
        """Plan at time ``t`` (s) for the measured ``state``; returns ``dq`` (rad/s).

        ``record=False`` for intermediate integrator stages (not counted in statistics).
        With :attr:`hold_limits`, step 5 keeps ``q_limit + dq dt`` (default ``state.q``: the
        joint angles the rates will be integrated from) inside the URDF limits."""
        dq = self._step(t, state, record)
        if self.hold_limits:
            self._hold(state.q if q_limit is None else q_limit, record)
        return dq

    def _hold(self, q: np.ndarray, record: bool) -> None:
        """Step 5: clip each joint rate to ``[(lo - q) / dt, (hi - q) / dt]`` and take the base
        twist again for the clipped rates (momentum conservation, eq. 6)."""
        dt = self._limit_dt
        rlo, rhi, dq = self._rlo, self._rhi, self.dq
        np.subtract(self._lo, q, out=rlo)
        rlo /= dt
        np.subtract(self._hi, q, out=rhi)
        rhi /= dt
        np.logical_or(dq < rlo, dq > rhi, out=self.limit_held)
        if not self.limit_held.any():
            return
        np.clip(dq, np.minimum(rlo, 0.0), np.maximum(rhi, 0.0), out=dq)
        v, w = self._base_twist(dq)
        self.v_b[:] = v
        self.w_b[:] = w
        if record:
            self.limit_held_cycles += 1

    def _step(self, t: float, state: State, record: bool) -> np.ndarray:
        ws = self.ws
        ws.compute(state)
        impl = self.impl
        set_time = getattr(self.planner, "set_time", None)
        if set_time is not None:
            set_time(t)
        if impl == "native" and self._bind_c():
            # steps 1-2 (as _references_f), the planner, steps 3-4 (as below) in two calls
            g, par = self.gains, self._c_par
            par[4] = g.k_ee
            par[5] = g.k_att
            if _refs_fn(ctypes.c_double(t), *self._c_refs) == 0:
                self.ee_err_m, self.att_err_rad = self._c_err.tolist()
                res = self.planner.step(ws, self.cmd_w, self.cmd_v, *self._momentum_args())
                if self.k_avoid:
                    self._avoid(res.dq, state.q)
                if self.k_repel:
                    self._repel(res.dq, state, record)
                self.result = res
                if res.dq is self._c_objs[4]:
                    scale = _post_fn(*self._c_post)
                    self.rate_scale = scale
                    if scale < 1.0 and record:
                        self.rate_limit_engaged_cycles += 1
                    if self.task.reactionless:
                        self.cmd_w[:] = 0.0
                    return self.dq
                return self._finish(res, record)
        if impl != "arrays" and type(self.ee_path) is LinearPath and type(
                self.att_path) in _FAST_ATT:
            self._references_f(t, state)
        else:
            self._references(t, state)
        res = self.planner.step(ws, self.cmd_w, self.cmd_v, *self._momentum_args())
        if self.k_avoid:
            self._avoid(res.dq, state.q)
        if self.k_repel:
            self._repel(res.dq, state, record)
        self.result = res
        return self._finish(res, record)

    def _null_basis(self, ee: bool = True) -> np.ndarray:
        """An orthonormal basis (rows) of the null space of ``[I_M; J_M]`` (``ee``, else of
        ``I_M`` alone) at the workspace's configuration (rank from the SVD, relative tolerance
        1e-9): joint rates that move neither the base attitude nor (``ee``) the
        end-effector."""
        ws = self.ws
        A = ws.I_M / max(np.linalg.norm(ws.I_M), 1e-300)
        if ee:
            A = np.vstack([A, ws.J_M / max(np.linalg.norm(ws.J_M), 1e-300)])
        _, s, Vt = np.linalg.svd(A)
        return Vt[int(np.sum(s > 1e-9 * s[0])):]

    def _avoid(self, dq: np.ndarray, q: np.ndarray) -> None:
        """Step 2b: add ``-k N D (q - q_mid)`` to ``dq`` in place, ``N`` the projector onto the
        null space of ``[I_M; J_M]`` (:meth:`_null_basis`)."""
        Z = self._null_basis()
        if len(Z):
            z = -self.k_avoid * self._wavoid * (q - self._mid)
            dq += Z.T @ (Z @ z)

    def _repel(self, dq: np.ndarray, state: State, record: bool) -> None:
        """Step 2c: for each checked pair at distance ``d`` below ``a = COLLISION_ACTIVATE``
        times its margin ``m``, the joint rate along the gradient ``g`` of ``d`` (m/rad, coal's
        witness points through Pinocchio's joint Jacobians at the fixed system CoM:
        :meth:`~spacearm.model.collision.CollisionWorkspace.rows`) that opens it at
        ``k (a m - d)`` m/s; their sum, projected onto the null space of ``[I_M; J_M]`` (or of
        ``I_M``: :attr:`repel_keeps_ee`), added to ``dq`` in place (the tasks kept unchanged;
        the pairs' rates then only what that null space can give)."""
        cws = self._cws
        cws.set_configuration(state.base_pos_world, state.base_quat_wxyz, state.q)
        reach = COLLISION_ACTIVATE * cws.cm.margins
        d, _ = cws.distances(cutoff=reach)
        near = np.flatnonzero(d < reach)
        if not len(near):
            return
        Z = self._null_basis(self.repel_keeps_ee)
        if not len(Z):
            return
        cws.exact(near)
        rq, _ = cws.rows(near)
        z = np.zeros(self.robot.n)
        for g, want in zip(rq, self.k_repel * (reach[near] - d[near]), strict=True):
            gg = float(g @ g)
            if gg > 1e-12:
                z += g * (want / gg)
        dq += Z.T @ (Z @ z)
        if record:
            self.repel_cycles += 1

    def _finish(self, res, record: bool) -> np.ndarray:
        """Steps 3-4 on the planner's result: joint-rate limit, base twist."""
        dq = self.dq
        dq[:] = res.dq
        scale = 1.0
        if self.rate_limit is not None:
            # max(|dq| / rate_limit) (as np.max: a NaN wins), in floats: one call fewer
            worst = -math.inf
            for d, r in zip(dq.tolist(), self._rate_limit_list, strict=True):
                w = abs(d) / r
                if w > worst or w != w:
                    worst = w
                    if w != w:
                        break
            if worst > 1.0:
                scale = 1.0 / worst
                dq *= scale
                if record:
                    self.rate_limit_engaged_cycles += 1
        self.rate_scale = scale
        self.head[_head("rate_scale")] = scale
        v, w = self._base_twist(dq)
        self.v_b[:] = v
        self.w_b[:] = w
        if self.task.reactionless:
            self.cmd_w[:] = 0.0
        return dq
