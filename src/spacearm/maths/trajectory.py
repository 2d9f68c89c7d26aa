"""Reference paths for the experiments (Zhou et al. 2017, section 4.2; notes X1).

Both tasks follow trapezoidal velocity profiles: the end effector moves along a straight line
and the base attitude rotates about a constant world axis (SLERP) with a trapezoidal angle
profile. Reactionless runs (example 3) hold the base attitude. Angular velocities and
accelerations are in the world (inertial) frame; quaternions are scalar first (w, x, y, z).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spacearm.maths.attitude import (
    quat_conj,
    quat_exp,
    quat_exp_f,
    quat_log,
    quat_mul,
    quat_mul_f,
    quat_normalize,
)

__all__ = ["AttitudePath", "HoldAttitude", "LinearPath", "SlerpAttitudePath", "Trapezoid"]

FloatArray = NDArray[np.float64]


class Trapezoid:
    """Normalised trapezoidal velocity profile: ``s(0) = 0``, ``s(T) = 1``.

    Constant acceleration ``a = v / ramp`` over ``[0, ramp]``, cruise at the peak rate
    ``v = 1 / (T - ramp)``, constant deceleration over ``[T - ramp, T]``. ``ramp = T / 2`` gives
    a triangular profile. Outside ``[0, T]`` the profile is clamped: ``s = 0`` before, ``s = 1``
    after, ``sdot = sddot = 0``. Methods take a scalar time in seconds and return a float.
    """

    __slots__ = ("duration_s", "ramp_s", "peak_rate", "accel")

    def __init__(self, duration_s: float, ramp_s: float) -> None:
        duration_s = float(duration_s)
        ramp_s = float(ramp_s)
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ValueError(f"trapezoid duration must be finite and > 0 s, got {duration_s!r}")
        if not (math.isfinite(ramp_s) and 0.0 < ramp_s <= 0.5 * duration_s):
            raise ValueError(
                f"trapezoid ramp must satisfy 0 < ramp <= duration/2 = {0.5 * duration_s!r} s, "
                f"got {ramp_s!r}"
            )
        self.duration_s: float = duration_s
        self.ramp_s: float = ramp_s
        #: Peak (cruise) rate of s, 1/s.
        self.peak_rate: float = 1.0 / (duration_s - ramp_s)
        #: Magnitude of the acceleration of s during the ramps, 1/s^2.
        self.accel: float = self.peak_rate / ramp_s

    def __repr__(self) -> str:
        return f"Trapezoid(duration_s={self.duration_s!r}, ramp_s={self.ramp_s!r})"

    def s(self, t: float) -> float:
        """Normalised progress in [0, 1]."""
        T, ta = self.duration_s, self.ramp_s
        if t <= 0.0:
            return 0.0
        if t >= T:
            return 1.0
        if t < ta:
            return 0.5 * self.accel * t * t
        if t <= T - ta:
            return self.peak_rate * (t - 0.5 * ta)
        r = T - t
        return 1.0 - 0.5 * self.accel * r * r

    def sdot(self, t: float) -> float:
        """Rate of ``s``, 1/s (continuous, 0 outside [0, T])."""
        T, ta = self.duration_s, self.ramp_s
        if t <= 0.0 or t >= T:
            return 0.0
        if t < ta:
            return self.accel * t
        if t <= T - ta:
            return self.peak_rate
        return self.accel * (T - t)

    def s_sdot(self, t: float) -> tuple[float, float]:
        """``(s(t), sdot(t))`` in one call (the same arithmetic as :meth:`s` and :meth:`sdot`)."""
        T, ta = self.duration_s, self.ramp_s
        if t <= 0.0:
            return 0.0, 0.0
        if t >= T:
            return 1.0, 0.0
        if t < ta:
            return 0.5 * self.accel * t * t, self.accel * t
        if t <= T - ta:
            return self.peak_rate * (t - 0.5 * ta), self.peak_rate
        r = T - t
        return 1.0 - 0.5 * self.accel * r * r, self.accel * (T - t)

    def sddot(self, t: float) -> float:
        """Second derivative of ``s``, 1/s^2 (piecewise constant; 0 outside (0, T))."""
        T, ta = self.duration_s, self.ramp_s
        if t <= 0.0 or t >= T:
            return 0.0
        if t < ta:
            return self.accel
        if t <= T - ta:
            return 0.0
        return -self.accel


class LinearPath:
    """Straight-line end-effector path ``p(t) = p0 + s(t) d`` (world frame, m)."""

    __slots__ = ("p0", "displacement", "profile")

    def __init__(self, p0: ArrayLike, displacement: ArrayLike, profile: Trapezoid) -> None:
        self.p0: FloatArray = np.array(p0, dtype=float).reshape(3)
        self.displacement: FloatArray = np.array(displacement, dtype=float).reshape(3)
        self.profile = profile

    @property
    def p1(self) -> FloatArray:
        """Final position ``p0 + d``."""
        return self.p0 + self.displacement

    def position(self, t: float) -> FloatArray:
        """``p0 + s(t) d``."""
        return self.p0 + self.profile.s(t) * self.displacement

    def velocity(self, t: float) -> FloatArray:
        """``sdot(t) d`` (m/s)."""
        return self.profile.sdot(t) * self.displacement

    def position_velocity_f(self, t: float) -> tuple[list[float], list[float]]:
        """:meth:`position` and :meth:`velocity` as lists of Python floats (the same
        arithmetic: ``p0 + s d``, ``sdot d`` per component)."""
        s, sd = self.profile.s_sdot(t)
        px, py, pz = self.p0.tolist()
        dx, dy, dz = self.displacement.tolist()
        return [px + s * dx, py + s * dy, pz + s * dz], [sd * dx, sd * dy, sd * dz]

    def acceleration(self, t: float) -> FloatArray:
        """``sddot(t) d`` (m/s^2)."""
        return self.profile.sddot(t) * self.displacement


class AttitudePath(Protocol):
    """A base attitude reference: quaternion, world angular velocity and acceleration."""

    def attitude(self, t: float) -> FloatArray: ...

    def omega(self, t: float) -> FloatArray: ...

    def alpha(self, t: float) -> FloatArray: ...


class SlerpAttitudePath:
    """Constant-axis (shortest) rotation from ``q0`` to ``q1`` with a trapezoidal angle profile.

    ``theta * axis = quat_log(q1 ⊗ conj(q0))`` (world frame, theta in [0, pi]) and
    ``q(t) = quat_exp(s(t) theta axis) ⊗ q0``; so ``omega(t) = sdot(t) theta axis`` and
    ``alpha(t) = sddot(t) theta axis`` in the world frame (eq. 38 with notes E15). A zero
    rotation is allowed (omega = 0 throughout). ``attitude(T)`` equals ``q1`` up to sign.
    """

    __slots__ = ("q0", "q1", "rotvec", "profile")

    def __init__(self, q0: ArrayLike, q1: ArrayLike, profile: Trapezoid) -> None:
        self.q0: FloatArray = quat_normalize(q0)
        self.q1: FloatArray = quat_normalize(q1)
        #: World-frame rotation vector theta * axis (rad) from q0 to q1.
        self.rotvec: FloatArray = quat_log(quat_mul(self.q1, quat_conj(self.q0)))
        self.profile = profile

    @property
    def angle(self) -> float:
        """Total rotation angle theta (rad), in [0, pi]."""
        return float(math.sqrt(float(self.rotvec @ self.rotvec)))

    def attitude(self, t: float) -> FloatArray:
        """``quat_exp(s(t) theta axis) ⊗ q0``."""
        return quat_mul(quat_exp(self.profile.s(t) * self.rotvec), self.q0)

    def attitude_omega_f(self, t: float) -> tuple[tuple[float, ...], list[float]]:
        """:meth:`attitude` and :meth:`omega` as Python floats (the same arithmetic)."""
        s, sd = self.profile.s_sdot(t)
        rx, ry, rz = self.rotvec.tolist()
        q = quat_mul_f(*quat_exp_f(s * rx, s * ry, s * rz), *self.q0.tolist())
        return q, [sd * rx, sd * ry, sd * rz]

    def omega(self, t: float) -> FloatArray:
        """World angular velocity ``sdot(t) theta axis`` (rad/s)."""
        return self.profile.sdot(t) * self.rotvec

    def alpha(self, t: float) -> FloatArray:
        """World angular acceleration ``sddot(t) theta axis`` (rad/s^2)."""
        return self.profile.sddot(t) * self.rotvec


class HoldAttitude:
    """Constant attitude reference (reactionless manipulation, base rate 0)."""

    __slots__ = ("q0",)

    def __init__(self, q0: ArrayLike) -> None:
        self.q0: FloatArray = quat_normalize(q0)

    def attitude(self, t: float) -> FloatArray:
        """``q0`` (a copy)."""
        return self.q0.copy()

    def attitude_omega_f(self, t: float) -> tuple[list[float], list[float]]:
        """:meth:`attitude` and :meth:`omega` as Python floats."""
        return self.q0.tolist(), [0.0, 0.0, 0.0]

    def omega(self, t: float) -> FloatArray:
        """Zero world angular velocity."""
        return np.zeros(3)

    def alpha(self, t: float) -> FloatArray:
        """Zero world angular acceleration."""
        return np.zeros(3)
