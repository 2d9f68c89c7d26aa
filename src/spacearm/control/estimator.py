"""The central controller's attitude estimate: the gyro's rate and the star tracker's attitude
fused by a complementary filter (dynamic runs with noisy sensors, ``[plant]``).

Feeding a noisy attitude measurement straight into the feedback turns its noise into joint
rates: the base is heavy, so turning it by a little needs a lot of arm motion (on zhou2017 a
0.01 deg star-tracker noise became 0.015 rad/s of joint-rate noise at 100 Hz through a
3 /s attitude gain, and its finite differences ~5 N m of torque noise). Every cycle the
estimate is propagated with the measured base rate (world axes) and pulled towards the
measured attitude by the fraction ``alpha = dt / tau``:

    q- = exp((w_prev + w_meas) dt / 2) q_est,       q_est = exp(alpha log(q_meas conj(q-))) q-

With white gyro noise of ``sigma_w`` (rad/s per sample) and star-tracker noise ``sigma_a``
(rad per axis), the error variance is about ``sigma_a^2 alpha / 2 + sigma_w^2 dt^2 /
(2 alpha)``, least at ``alpha = sigma_w dt / sigma_a``: the time constant
``tau = sigma_a / sigma_w`` (:func:`filter_time_constant`), the time over which the gyro's
integrated noise grows to the star tracker's; a perfect gyro (``sigma_w = 0``) gives the
whole run. Perfect star-tracker measurements need no filter (``tau = 0``: the measurement is
the estimate, every nominal run).
"""

from __future__ import annotations

import math

import numpy as np

from spacearm.maths.attitude import quat_conj, quat_exp, quat_log, quat_mul, quat_normalize

__all__ = ["AttitudeFilter", "JointFilter", "filter_time_constant"]


def filter_time_constant(attitude_noise_rad: float, rate_noise_rad_s: float, dt_s: float,
                         horizon_s: float) -> float:
    """The filter's time constant (s) for the sensors' noise (module doc): 0 without
    star-tracker noise, else ``sigma_a / sigma_w`` within ``[dt_s, horizon_s]``."""
    if attitude_noise_rad <= 0.0:
        return 0.0
    if rate_noise_rad_s <= 0.0:
        return float(horizon_s)
    return float(min(max(attitude_noise_rad / rate_noise_rad_s, dt_s), horizon_s))


class _Complementary:
    """What both filters share: the time constant ``tau_s`` (s; 0: the measurement passed
    through), the control cycle ``dt_s`` (s) and the pull ``alpha = dt / tau``."""

    def __init__(self, tau_s: float, dt_s: float) -> None:
        self.tau = float(tau_s)
        self.dt = float(dt_s)
        self.alpha = min(1.0, self.dt / self.tau) if self.tau > 0.0 else 1.0

    @property
    def active(self) -> bool:
        return self.tau > 0.0


class JointFilter(_Complementary):
    """The joint angles' estimate, the same complementary filter on the encoders: propagated
    by the measured joint rates (trapezoidal over the cycle), pulled towards the measured
    angles by ``alpha = dt / tau`` (``tau`` from :func:`filter_time_constant` with the
    encoders' and the rates' noise; 0: the measurement as it is).

    Why: the drift feedback acts through ``G^#`` on end-effector errors computed from the
    measured angles, so encoder noise enters it amplified by ``G``'s conditioning; at the
    derived drift gain (:func:`spacearm.control.gains.drift_gain`, 22 /s on zhou2017) a
    0.001 deg encoder noise made the servo torque chatter, the gain the slews need. The rates
    are measured exactly here (``[plant]`` has no joint-rate noise), so ``tau`` is the whole
    run: the estimate integrates them, the measurement only corrects the integration's
    round-off."""

    def __init__(self, tau_s: float, dt_s: float) -> None:
        super().__init__(tau_s, dt_s)
        self.q: np.ndarray | None = None
        self._dq = np.zeros(0)

    def reset(self, q0: np.ndarray, dq0: np.ndarray) -> None:
        """Start from the known initial angles ``q0`` (rad) and rates ``dq0`` (rad/s)."""
        self.q = np.asarray(q0, dtype=float).copy()
        self._dq = np.asarray(dq0, dtype=float).copy()

    def update(self, q_meas: np.ndarray, dq_meas: np.ndarray) -> np.ndarray:
        """The estimate at this cycle from the measured angles and rates; returns it (a new
        array)."""
        if not self.active or self.q is None:
            return np.asarray(q_meas, dtype=float).copy()
        pred = self.q + 0.5 * self.dt * (self._dq + dq_meas)
        q = pred + self.alpha * (np.asarray(q_meas, dtype=float) - pred)
        if np.all(np.isfinite(q)):
            self.q = q
        self._dq[:] = dq_meas
        return self.q.copy()


class AttitudeFilter(_Complementary):
    """The complementary filter of the module doc, at the control cycle ``dt_s`` with the time
    constant ``tau_s`` (0: pass the measurement through)."""

    def __init__(self, tau_s: float, dt_s: float) -> None:
        super().__init__(tau_s, dt_s)
        self.q: np.ndarray | None = None
        self._w = np.zeros(3)

    def reset(self, q0: np.ndarray, w0: np.ndarray) -> None:
        """Start from the known initial attitude ``q0`` and rate ``w0`` (world, rad/s)."""
        self.q = np.asarray(q0, dtype=float).copy()
        self._w[:] = w0

    def update(self, q_meas: np.ndarray, w_meas: np.ndarray) -> np.ndarray:
        """The estimate at this cycle from the measured attitude and rate (with the last
        cycle's, the mean rate over the cycle propagates the estimate); returns the estimate
        (a new array)."""
        if not self.active or self.q is None:
            return np.asarray(q_meas, dtype=float).copy()
        # the mean of the cycle's two rates (trapezoidal, as the joint filter): the last
        # cycle's rate alone lags the attitude by half a cycle, 0.5 dt |w| (0.009 deg at
        # Example 1's 1.8 deg/s), which a long time constant never corrects
        pred = quat_mul(quat_exp(0.5 * self.dt * (self._w + w_meas)), self.q)
        if pred[0] < 0.0:
            pred = -pred
        corr = quat_log(quat_mul(q_meas, quat_conj(pred)))
        q = quat_normalize(quat_mul(quat_exp(self.alpha * corr), pred))
        if math.isfinite(float(q @ q)):
            self.q = q
        self._w[:] = w_meas
        return self.q.copy()
