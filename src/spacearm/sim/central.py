"""The central controller's planning part (paper Fig. 1 and Fig. 4): references, feedback,
the planner and the joint-rate limit, as one step function over an explicit state.

Each control cycle at time ``t`` and measured state:

1. references: end-effector point on a straight line with a trapezoidal velocity profile;
   base attitude on a constant-axis rotation (SLERP) with a trapezoidal angle profile, or
   held (reactionless, ``w_b = 0``);
2. feedback (gains 0 = open loop, the paper's default): ``x_dot = v_ref + k_ee (p_ref - p)``,
   ``w_b = w_ref + k_att e`` with ``e`` the quaternion attitude error (world);
3. the planner gives ``dq``; if it exceeds a joint-rate limit the whole vector is scaled by
   one factor ``rate_scale <= 1`` (direction kept);
4. the base twist from momentum conservation for that ``dq`` (eq. 6, L0 = P = 0).

The same object serves the kinematic, the dynamic and the real-time simulations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..attitude import attitude_error, quat_from_euler_zyx
from ..model import SpaceRobot, State
from ..planners import PlannerParams, make_planner
from ..trajectory import HoldAttitude, LinearPath, SlerpAttitudePath, Trapezoid


@dataclass
class TaskConfig:
    """The two tasks (SI): end-effector displacement (world, m), base attitude target as ZYX
    (roll, pitch, yaw) rad from the initial attitude, or reactionless; timing (s)."""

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


class CentralController:
    """References + feedback + planner + joint-rate limit. ``step`` returns the cycle's
    command and fills :attr:`out` (a dict of arrays reused every cycle)."""

    def __init__(
        self,
        robot: SpaceRobot,
        algorithm: str,
        task: TaskConfig,
        params: PlannerParams | None = None,
        gains: ControlGains | None = None,
        rate_limit: np.ndarray | None = None,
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
        self.cmd_v = np.zeros(3)
        self.cmd_w = np.zeros(3)
        self.rate_scale = 1.0
        self.ee_ref = np.zeros(3)
        self.q_ref = np.array([1.0, 0.0, 0.0, 0.0])
        self.att_err_rad = 0.0
        self.ee_err_m = 0.0
        self.result = None
        self.rate_limit_engaged_cycles = 0

    def reset(self, state: State) -> None:
        """Anchor the references at the initial state (end-effector point, base attitude)."""
        ws = self.ws
        ws.compute(state)
        p0 = ws.p_ee_world.copy()
        self.ee_path = LinearPath(p0, np.array(self.task.ee_displacement_m), self.profile)
        q0 = state.base_quat_wxyz.copy()
        if self.task.reactionless or self.task.base_attitude_rad is None:
            self.att_path = HoldAttitude(q0)
        else:
            from ..attitude import quat_mul

            target = quat_mul(quat_from_euler_zyx(*self.task.base_attitude_rad), q0)
            self.att_path = SlerpAttitudePath(q0, target, self.profile)

    def set_params(self, params: PlannerParams, gains: ControlGains | None = None) -> None:
        """Change the planner parameters (and gains) at a cycle boundary."""
        self.params = params
        self.planner = make_planner(self.algorithm, self.robot.n, params,
                                    reactionless=self.task.reactionless)
        if gains is not None:
            self.gains = gains

    def step(self, t: float, state: State, record: bool = True) -> np.ndarray:
        """Plan at time ``t`` (s) for the measured ``state``; returns ``dq`` (rad/s).

        ``record=False`` for intermediate integrator stages (not counted in statistics)."""
        ws = self.ws
        ws.compute(state)
        ee_path, att = self.ee_path, self.att_path
        self.ee_ref[:] = ee_path.position(t)
        self.q_ref[:] = att.attitude(t)
        e_pos = self.ee_ref - ws.p_ee_world
        e_att, ang = attitude_error(self.q_ref, state.base_quat_wxyz)
        self.ee_err_m = math.sqrt(float(e_pos @ e_pos))
        self.att_err_rad = float(ang)
        g = self.gains
        self.cmd_v[:] = ee_path.velocity(t)
        self.cmd_w[:] = att.omega(t)
        if g.k_ee:
            self.cmd_v += g.k_ee * e_pos
        if g.k_att and not self.task.reactionless:
            self.cmd_w += g.k_att * e_att
        elif g.k_att and self.task.reactionless:
            # reactionless: the base task is w_b = 0 by construction (eqs. 20, 30)
            pass
        res = self.planner.step(ws, self.cmd_w, self.cmd_v)
        self.result = res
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
        v, w = ws.base_velocity(dq)
        self.v_b[:] = v
        self.w_b[:] = w
        if self.task.reactionless:
            self.cmd_w[:] = 0.0
        return dq
