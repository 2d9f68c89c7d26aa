"""Unit-quaternion attitude kinematics (Zhou et al. 2017, section 3.3, eqs. 36-38).

Conventions (project-wide):

- quaternions are float64 arrays ``(w, x, y, z)``, scalar first, unit norm; the paper's
  ``q = [eta, eps]`` (eq. 37) with ``eta = w`` and ``eps = (x, y, z)``;
- ``R(q)`` maps body coordinates to world (inertial) coordinates;
- angular velocities are in the world (inertial) frame unless the name ends in ``_body``;
- rotation vectors are ``axis * angle`` in rad; Euler angles ``(roll, pitch, yaw)`` with
  ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (ZYX, notes E14) are for display only.

The small functions here run inside 100 Hz-1 kHz control loops, so they use plain float
arithmetic on the components (no ``np.linalg``) and return fresh arrays; the ``*_f`` variants
take and return the components as Python floats (the same arithmetic: the array functions call
them) for loops that keep their values in floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "attitude_error",
    "attitude_error_f",
    "euler_rates_from_omega",
    "euler_rates_matrix",
    "euler_zyx_from_quat",
    "matrix_to_quat",
    "quat_conj",
    "quat_derivative",
    "quat_derivative_body",
    "quat_exp",
    "quat_exp_f",
    "quat_from_euler_zyx",
    "quat_identity",
    "quat_integrate",
    "quat_log",
    "quat_log_f",
    "quat_mul",
    "quat_mul_f",
    "quat_normalize",
    "quat_rotate",
    "quat_to_matrix",
]

FloatArray = NDArray[np.float64]

#: Below this |cos(pitch)| the ZYX Euler angles are treated as gimbal-locked (eq. 36 singular).
GIMBAL_LOCK_COS = 1e-9

# Small-angle switch for the series in quat_exp / quat_log (series error < 1e-20 there).
_SMALL = 1e-4


def _vals(a: ArrayLike) -> list[float]:
    """Components of a small vector as Python floats (fast path for ndarrays)."""
    if isinstance(a, np.ndarray):
        return a.tolist()
    return np.asarray(a, dtype=float).tolist()


def quat_identity() -> FloatArray:
    """The identity rotation ``(1, 0, 0, 0)``."""
    return np.array([1.0, 0.0, 0.0, 0.0])


def quat_mul(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product ``a ⊗ b`` (``R(a ⊗ b) = R(a) R(b)``: apply ``b`` first)."""
    return np.array(quat_mul_f(*_vals(a), *_vals(b)))


def quat_mul_f(aw: float, ax: float, ay: float, az: float,
               bw: float, bx: float, by: float, bz: float) -> tuple[float, float, float, float]:
    """:func:`quat_mul` on the components as Python floats (the arithmetic it runs)."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conj(q: ArrayLike) -> FloatArray:
    """Conjugate ``(w, -x, -y, -z)``; the inverse rotation for a unit quaternion."""
    w, x, y, z = _vals(q)
    return np.array([w, -x, -y, -z])


def quat_normalize(q: ArrayLike) -> FloatArray:
    """``q / |q|``; raises ValueError for a zero or non-finite quaternion."""
    w, x, y, z = _vals(q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 0.0 and math.isfinite(n)):
        raise ValueError(f"cannot normalise quaternion with norm {n!r}")
    inv = 1.0 / n
    return np.array([w * inv, x * inv, y * inv, z * inv])


def quat_exp(rotvec: ArrayLike) -> FloatArray:
    """Unit quaternion of the rotation vector ``axis * angle`` (rad); exact, robust at 0."""
    return np.array(quat_exp_f(*_vals(rotvec)))


def quat_exp_f(vx: float, vy: float, vz: float) -> tuple[float, float, float, float]:
    """:func:`quat_exp` on the components as Python floats (the arithmetic it runs)."""
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    half = 0.5 * angle
    if angle < _SMALL:
        a2 = angle * angle
        k = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0  # sin(angle/2) / angle
    else:
        k = math.sin(half) / angle
    return (math.cos(half), k * vx, k * vy, k * vz)


def quat_log(q: ArrayLike) -> FloatArray:
    """Rotation vector (rad) of ``q``, shortest: angle in [0, pi] (``q`` and ``-q`` agree).

    ``q`` need not be exactly unit; its norm is ignored.
    """
    return np.array(quat_log_f(*_vals(q)))


def quat_log_f(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """:func:`quat_log` on the components as Python floats (the arithmetic it runs)."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s == 0.0 and w == 0.0:
        raise ValueError("quat_log of the zero quaternion")
    if s < _SMALL * w:
        r2 = (s / w) ** 2
        k = (2.0 / w) * (1.0 - r2 / 3.0 + r2 * r2 / 5.0)  # 2 atan(s/w) / s
    else:
        k = 2.0 * math.atan2(s, w) / s
    return (k * x, k * y, k * z)


def quat_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrix ``R(q)`` (body -> world); ``q`` is normalised implicitly."""
    w, x, y, z = _vals(q)
    n2 = w * w + x * x + y * y + z * z
    s = 2.0 / n2
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    return np.array(
        [
            [1.0 - yy - zz, xy - wz, xz + wy],
            [xy + wz, 1.0 - xx - zz, yz - wx],
            [xz - wy, yz + wx, 1.0 - xx - yy],
        ]
    )


def matrix_to_quat(R: ArrayLike) -> FloatArray:
    """Unit quaternion (``w >= 0``) of a rotation matrix, by Shepperd's method.

    Uses the largest of ``trace, R00, R11, R22`` as pivot, so it is well conditioned for every
    rotation (including 180 deg). The result is renormalised.
    """
    m = np.asarray(R, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"rotation matrix must be 3x3, got shape {m.shape}")
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = m.tolist()
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        t = math.sqrt(1.0 + tr) * 2.0  # 4 w
        w, x, y, z = 0.25 * t, (r21 - r12) / t, (r02 - r20) / t, (r10 - r01) / t
    elif r00 >= r11 and r00 >= r22:
        t = math.sqrt(1.0 + r00 - r11 - r22) * 2.0  # 4 x
        w, x, y, z = (r21 - r12) / t, 0.25 * t, (r01 + r10) / t, (r02 + r20) / t
    elif r11 >= r22:
        t = math.sqrt(1.0 + r11 - r00 - r22) * 2.0  # 4 y
        w, x, y, z = (r02 - r20) / t, (r01 + r10) / t, 0.25 * t, (r12 + r21) / t
    else:
        t = math.sqrt(1.0 + r22 - r00 - r11) * 2.0  # 4 z
        w, x, y, z = (r10 - r01) / t, (r02 + r20) / t, (r12 + r21) / t, 0.25 * t
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    return quat_normalize((w, x, y, z))


def quat_rotate(q: ArrayLike, v: ArrayLike) -> FloatArray:
    """``R(q) v`` for a unit quaternion ``q`` (body vector -> world vector)."""
    w, x, y, z = _vals(q)
    vx, vy, vz = _vals(v)
    # t = 2 eps x v ; v' = v + w t + eps x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return np.array(
        [
            vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx),
        ]
    )


def quat_derivative(q: ArrayLike, w_world: ArrayLike) -> FloatArray:
    """``q_dot`` for a world-frame (inertial) angular velocity: eq. (38) with notes E15.

    ``[eta_dot; eps_dot] = 1/2 [-eps^T; eta I - [eps x]] w``, i.e. ``q_dot = 1/2 (0, w) ⊗ q``.
    """
    w, x, y, z = _vals(q)
    ox, oy, oz = _vals(w_world)
    return np.array(
        [
            -0.5 * (x * ox + y * oy + z * oz),
            0.5 * (w * ox - (y * oz - z * oy)),
            0.5 * (w * oy - (z * ox - x * oz)),
            0.5 * (w * oz - (x * oy - y * ox)),
        ]
    )


def quat_derivative_body(q: ArrayLike, w_body: ArrayLike) -> FloatArray:
    """``q_dot`` for a body-frame angular velocity (notes E15): ``eta I + [eps x]``.

    ``q_dot = 1/2 q ⊗ (0, w_body)``, with ``w_body = R(q)^T w_world``.
    """
    w, x, y, z = _vals(q)
    ox, oy, oz = _vals(w_body)
    return np.array(
        [
            -0.5 * (x * ox + y * oy + z * oz),
            0.5 * (w * ox + (y * oz - z * oy)),
            0.5 * (w * oy + (z * ox - x * oz)),
            0.5 * (w * oz + (x * oy - y * ox)),
        ]
    )


def quat_integrate(q: ArrayLike, w_world: ArrayLike, dt: float) -> FloatArray:
    """One step of eq. (38) for a world angular velocity held constant over ``dt``.

    Exact exponential map ``quat_exp(w dt) ⊗ q``, renormalised (notes E15).
    """
    ox, oy, oz = _vals(w_world)
    return quat_normalize(quat_mul(quat_exp((ox * dt, oy * dt, oz * dt)), q))


def quat_from_euler_zyx(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Quaternion of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (rad; notes E14 convention)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q = np.array(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ]
    )
    return q if q[0] >= 0.0 else -q


def euler_zyx_from_quat(q: ArrayLike) -> tuple[float, float, float]:
    """``(roll, pitch, yaw)`` in rad with ``R(q) = Rz(yaw) Ry(pitch) Rx(roll)`` (notes E14).

    ``roll, yaw`` in (-pi, pi], ``pitch`` in [-pi/2, pi/2]. Never NaN: the sine of pitch is
    clamped to [-1, 1] and pitch is taken as ``atan2(sin, cos)`` (better conditioned than
    ``asin`` near +-90 deg). At gimbal lock (``|cos(pitch)| < GIMBAL_LOCK_COS``) roll and yaw
    are not separable: roll is set to 0, pitch to +-pi/2 and the whole rotation about the
    vertical goes into yaw, so the angles still reproduce ``R(q)``.
    """
    w, x, y, z = _vals(q)
    s = 2.0 / (w * w + x * x + y * y + z * z)
    r00 = 1.0 - s * (y * y + z * z)
    r10 = s * (x * y + w * z)
    r20 = s * (x * z - w * y)
    r21 = s * (y * z + w * x)
    r22 = 1.0 - s * (x * x + y * y)
    sinp = min(1.0, max(-1.0, -r20))
    cosp = math.hypot(r00, r10)
    if cosp < GIMBAL_LOCK_COS:
        r01 = s * (x * y - w * z)
        r11 = 1.0 - s * (x * x + z * z)
        return 0.0, math.copysign(0.5 * math.pi, sinp), math.atan2(-r01, r11)
    return math.atan2(r21, r22), math.atan2(sinp, cosp), math.atan2(r10, r00)


def euler_rates_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """``E`` with ``w_world = E @ (roll_dot, pitch_dot, yaw_dot)``: eq. (36) as in notes E14.

    ``E = [[cy cp, -sy, 0], [sy cp, cy, 0], [-sp, 0, 1]]`` (y = yaw, p = pitch); it does not
    depend on roll and is singular at pitch = +-90 deg.
    """
    del roll  # E does not depend on roll; kept for a uniform (roll, pitch, yaw) signature
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def euler_rates_from_omega(angles: Sequence[float] | ArrayLike, w_world: ArrayLike) -> FloatArray:
    """``(roll_dot, pitch_dot, yaw_dot)`` from a world angular velocity: ``E^-1 w`` (notes E14).

    Closed-form inverse of :func:`euler_rates_matrix`. Raises ValueError at the orientation
    singularity (``|cos(pitch)| < GIMBAL_LOCK_COS``), where the paper switches to quaternions.
    """
    _, pitch, yaw = _vals(angles)
    ox, oy, oz = _vals(w_world)
    cp, sp = math.cos(pitch), math.sin(pitch)
    if abs(cp) < GIMBAL_LOCK_COS:
        raise ValueError(
            f"Euler rates undefined at pitch = {math.degrees(pitch):.6f} deg "
            "(ZYX gimbal lock, eq. 36 singular); use quaternions"
        )
    cy, sy = math.cos(yaw), math.sin(yaw)
    roll_dot = (cy * ox + sy * oy) / cp
    pitch_dot = -sy * ox + cy * oy
    yaw_dot = oz + sp * roll_dot
    return np.array([roll_dot, pitch_dot, yaw_dot])


def attitude_error(q_des: ArrayLike, q: ArrayLike) -> tuple[FloatArray, float]:
    """Quaternion attitude error ``(e_world, angle)`` of ``q`` with respect to ``q_des``.

    ``q_err = q_des ⊗ conj(q)`` (made shortest, ``w >= 0``) is the rotation, expressed in the
    world frame, that carries the current attitude onto the desired one:
    ``R(q_des) = R(q_err) R(q)``. ``e_world = quat_log(q_err)`` is its rotation vector
    (axis * angle, rad, world frame), so the world-frame feedback ``w = k e`` with ``k > 0``
    drives ``q`` to ``q_des`` (the error angle obeys ``d(angle)/dt = -k angle``). ``angle`` is
    the geodesic distance, in [0, pi]. ``q`` and ``-q`` give the same result.
    """
    ex, ey, ez, angle = attitude_error_f(*_vals(q_des), *_vals(q))
    return np.array([ex, ey, ez]), angle


def attitude_error_f(dw: float, dx: float, dy: float, dz: float,
                     w: float, x: float, y: float, z: float
                     ) -> tuple[float, float, float, float]:
    """:func:`attitude_error` on the components of ``q_des`` and ``q`` as Python floats:
    ``(ex, ey, ez, angle)``, the arithmetic it runs (``quat_log(q_des ⊗ conj(q))``)."""
    ex, ey, ez = quat_log_f(*quat_mul_f(dw, dx, dy, dz, w, -x, -y, -z))
    return ex, ey, ez, math.sqrt(ex * ex + ey * ey + ez * ez)
