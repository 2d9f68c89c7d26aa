"""What a noisy plant's sensors explain in the servo torque: the floor of the chatter check.

The chatter check (:class:`~spacearm.runners.watch.ServoWatch`) counts a torque that turns
back between rows by more than a small step. With ``[plant]`` noise every real servo dithers:
this module gives, per joint and row, the standard deviation ``s`` (N m) of the row-to-row
torque change that the measurement noise causes along the paths the loop has by design
(docs/plant.md, "Noise and the chatter check"); a turn within :data:`~.watch.NOISE_SIGMAS`
``s`` is that dither, not a turn of chatter.

* **The servo's own encoder reading**: its stiffness ``kp_s`` on a white angle noise
  ``sigma_q`` changes the torque by ``sqrt(2) kp_s sigma_q`` between two rows.
* **The central task's estimate through the feedback**: an estimate noise ``e`` moves the
  task errors by ``B e`` - the star tracker's attitude ``[-I; [p_ee - r_b]x]`` (the attitude
  error and the end-effector point computed from the estimated base), the encoders'
  angles ``[0; J_Te]`` (fixed-base end-effector Jacobian) - the command by
  ``dq = G^# K B e`` (``K`` the feedback gains, ``G = [-I_S^-1 I_M; J_G]``, ``G^#`` its
  minimum-norm inverse - the least joint motion a planner can answer an error with - damped
  as the global planner's feedback is below its conditioning bound ``sigma_thr`` (the
  default margin times ``G``'s smallest singular value at ``q0``), so that no direction's
  gain exceeds ``1 / sigma_thr``: a singular configuration does not raise the floor without
  bound) and the torque by
  ``H* dq / dt`` (the computed torque's feed-forward ``ddq_ref = (dq - dq_ref) / dt``) and
  ``(H* kd_c + kd_s) dq`` (its damping and the servo's), with the computed torque's own
  stiffness ``H* kp_c`` on the estimated angles.
* **The estimate's noise** (:mod:`spacearm.control.estimator`): a filter pulling by
  ``alpha = dt / tau`` changes by its innovation ``alpha n_k`` per cycle (first and second
  differences ``alpha sigma`` and ``sqrt(2) alpha sigma``), an unfiltered one by the white
  noise itself (``sqrt(2) sigma`` and ``sqrt(6) sigma``); the gyro's noise ``sigma_w``
  propagates by the mean of two rates (both differences ``dt sigma_w / sqrt(2)``).

The sources are independent, so their variances add. Rows are the control cycles' (one per
``dt``); the matrices are evaluated at each row's configuration.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from spacearm.control.computed_torque import ComputedTorque
from spacearm.model.momentum import Workspace
from spacearm.model.robot import State
from spacearm.planners.optimal.solve import OptimalOptions
from spacearm.telemetry.schema import layout

if TYPE_CHECKING:
    from spacearm.config.scenario import Scenario
    from spacearm.model.robot import SpaceRobot

__all__ = ["NoiseFloor", "estimate_differences"]


def estimate_differences(sigma: float, tau_s: float, dt_s: float,
                         rate_sigma: float = 0.0) -> tuple[float, float]:
    """The standard deviations of the first and second row-to-row differences of an estimate
    whose measurement has white noise ``sigma`` (per axis), filtered with the time constant
    ``tau_s`` (0: the measurement itself) and propagated by rates with white noise
    ``rate_sigma`` (per second; only when filtered). Module doc."""
    if tau_s <= 0.0:
        return math.sqrt(2.0) * sigma, math.sqrt(6.0) * sigma
    alpha = min(1.0, dt_s / tau_s)
    gyro = dt_s * rate_sigma / math.sqrt(2.0)
    return (math.hypot(alpha * sigma, gyro), math.hypot(math.sqrt(2.0) * alpha * sigma, gyro))


class NoiseFloor:
    """The per-row standard deviations ``s`` (rows x n, N m) of the module doc for a dynamic
    run of ``scenario`` whose estimates have the time constants ``attitude_tau_s`` and
    ``joint_tau_s`` (the central task's, :func:`spacearm.runners.tasks.attitude_filter`);
    ``k_att``, ``k_ee`` (1/s): the feedback gains the central controller closes."""

    def __init__(self, robot: SpaceRobot, scenario: Scenario, *, attitude_tau_s: float,
                 joint_tau_s: float, k_att: float, k_ee: float) -> None:
        n = robot.n
        self.n = n
        pl = scenario.plant
        dt = scenario.planner.dt_s
        self.dt = dt
        self.k_att, self.k_ee = float(k_att), float(k_ee)
        self.att = estimate_differences(pl.attitude_noise_rad, attitude_tau_s, dt,
                                        pl.rate_noise_rad_s)
        self.joint = estimate_differences(pl.joint_noise_rad, joint_tau_s, dt)
        kp_s = np.array(scenario.servo.kp, dtype=float)
        self.kd_s = np.array(scenario.servo.kd, dtype=float)
        self.kp_c = np.array(scenario.simulation.kp, dtype=float)
        self.kd_c = np.array(scenario.simulation.kd, dtype=float)
        self.servo_var = (math.sqrt(2.0) * kp_s * pl.joint_noise_rad) ** 2
        self.feedback = bool((self.k_att or self.k_ee) and (self.att[0] or self.joint[0])
                             or self.joint[0])
        L = layout(n, dynamic=True)
        self.i_pos, self.i_quat, self.i_q = L["base"], L["base_q"], L["q"]
        self.ws = Workspace(robot)
        self.ct = ComputedTorque(robot)
        self.state = State(n)
        self.mass = robot.total_mass
        s0 = np.linalg.svd(self._G(scenario.initial_state(robot)), compute_uv=False)[-1]
        self.sigma_thr = OptimalOptions().conditioning_margin * float(s0)

    def _G(self, state: State) -> np.ndarray:
        ws = self.ws.compute(state)
        return np.vstack([-ws.I_S_inv @ ws.I_M, ws.J_G])

    def _inverse(self, G: np.ndarray) -> np.ndarray:
        """``G^#`` (module doc): damped by ``lambda^2 = sigma_thr^2 (1 - x^2) / 2``,
        ``x = sigma_min / sigma_thr``, below the bound (the global planner's feedback)."""
        U, S, Vt = np.linalg.svd(G, full_matrices=False)
        thr = self.sigma_thr
        lam2 = 0.5 * (thr * thr - S[-1] * S[-1]) if S[-1] < thr else 0.0
        gain = np.where(S > 0.0, S / (S * S + lam2), 0.0)
        return (Vt.T * gain) @ U.T

    def at_state(self, state: State) -> np.ndarray:
        """``s`` (n, N m) at ``state`` (its configuration; the velocities do not enter)."""
        var = self.servo_var.copy()
        if not self.feedback:
            return np.sqrt(var)
        G = self._G(state)
        ws = self.ws
        H, _ = self.ct.inertia_bias(state)
        n = self.n
        Gp = self._inverse(G)
        ff = H / self.dt  # per unit change of dq: the feed-forward
        damp = H * self.kd_c[None, :] + np.diag(self.kd_s)  # and the damping: H* diag(kd_c)
        d = ws.p_ee_world - state.base_pos_world
        cross = np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
        if self.att[0]:
            dq = Gp @ np.vstack([-self.k_att * np.eye(3), self.k_ee * cross])  # n x 3
            var += np.sum((ff @ dq) ** 2, axis=1) * self.att[1] ** 2
            var += np.sum((damp @ dq) ** 2, axis=1) * self.att[0] ** 2
        if self.joint[0]:
            J_Te = ws.J_M + ws.J_Tw / self.mass  # notes E3: J_M = J_Te - J_Tw / M
            dq = Gp @ np.vstack([np.zeros((3, n)), -self.k_ee * J_Te])  # n x n
            var += np.sum((ff @ dq) ** 2, axis=1) * self.joint[1] ** 2
            var += np.sum((damp @ dq - H * self.kp_c[None, :]) ** 2, axis=1) * self.joint[0] ** 2
        return np.sqrt(var)

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        """``s`` (rows x n, N m) at each log row's configuration."""
        out = np.empty((len(rows), self.n))
        st = self.state
        for k, row in enumerate(rows):
            st.x[0:3] = row[self.i_pos]
            st.x[3:7] = row[self.i_quat]
            st.x[7 : 7 + self.n] = row[self.i_q]
            out[k] = self.at_state(st)
        return out
