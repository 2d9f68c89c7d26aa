"""Tests for spacearm.maths.attitude: quaternion kinematics (eqs. 36-38, notes E14-E15)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from spacearm.maths.attitude import (
    attitude_error,
    euler_rates_from_omega,
    euler_rates_matrix,
    euler_zyx_from_quat,
    matrix_to_quat,
    quat_conj,
    quat_derivative,
    quat_derivative_body,
    quat_exp,
    quat_from_euler_zyx,
    quat_integrate,
    quat_log,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
)

RNG_SEED = 20170417


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


def random_quat(rng: np.random.Generator) -> np.ndarray:
    return quat_normalize(rng.normal(size=4))


def to_scipy(q: np.ndarray) -> Rotation:
    """scipy is scalar-last."""
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


def from_scipy(r: Rotation) -> np.ndarray:
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> bool:
    """True when a and b are the same rotation (q ~ -q)."""
    return bool(np.allclose(a, b, atol=atol) or np.allclose(a, -b, atol=atol))


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def vee(S: np.ndarray) -> np.ndarray:
    """Vector of the skew-symmetric part of S."""
    A = 0.5 * (S - S.T)
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def rk4_step(q: np.ndarray, w_of_t, t: float, dt: float) -> np.ndarray:
    k1 = quat_derivative(q, w_of_t(t))
    k2 = quat_derivative(q + 0.5 * dt * k1, w_of_t(t + 0.5 * dt))
    k3 = quat_derivative(q + 0.5 * dt * k2, w_of_t(t + 0.5 * dt))
    k4 = quat_derivative(q + dt * k3, w_of_t(t + dt))
    return quat_normalize(q + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))


# --------------------------------------------------------------------------- basic algebra


def test_quat_mul_matches_matrix_product_and_scipy(rng):
    for _ in range(50):
        a, b = random_quat(rng), random_quat(rng)
        ab = quat_mul(a, b)
        np.testing.assert_allclose(
            quat_to_matrix(ab), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-14
        )
        assert same_rotation(ab, from_scipy(to_scipy(a) * to_scipy(b)))
        np.testing.assert_allclose(quat_mul(a, quat_conj(a)), [1, 0, 0, 0], atol=1e-15)


def test_quat_to_matrix_matches_scipy_and_rotate(rng):
    for _ in range(50):
        q = random_quat(rng)
        R = quat_to_matrix(q)
        np.testing.assert_allclose(R, to_scipy(q).as_matrix(), atol=1e-14)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        v = rng.normal(size=3)
        np.testing.assert_allclose(quat_rotate(q, v), R @ v, atol=1e-14)


def test_matrix_to_quat_round_trip_and_scipy(rng):
    qs = [random_quat(rng) for _ in range(200)]
    # Hard cases for naive formulas: identity, 180 deg about each axis and about a diagonal,
    # and rotations close to 180 deg (trace near -1).
    qs += [np.array([1.0, 0, 0, 0]), np.array([0.0, 1, 0, 0]), np.array([0.0, 0, 1, 0])]
    qs += [np.array([0.0, 0, 0, 1]), quat_normalize([0.0, 1, 1, 1])]
    qs += [quat_exp(math.pi * (1 - 1e-9) * quat_normalize(rng.normal(size=4))[1:])]
    qs += [quat_exp((1e-12, -2e-12, 3e-12))]
    for q in qs:
        q2 = matrix_to_quat(quat_to_matrix(q))
        assert q2[0] >= 0.0
        assert np.linalg.norm(q2) == pytest.approx(1.0, abs=1e-15)
        assert same_rotation(q2, q, atol=1e-12)
        R = to_scipy(q).as_matrix()
        assert same_rotation(matrix_to_quat(R), from_scipy(Rotation.from_matrix(R)), atol=1e-12)


def test_quat_exp_log_against_scipy_and_inverse(rng):
    for _ in range(100):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, math.pi)
        rv = angle * axis
        q = quat_exp(rv)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        assert same_rotation(q, from_scipy(Rotation.from_rotvec(rv)))
        np.testing.assert_allclose(quat_log(q), rv, atol=1e-12)
        np.testing.assert_allclose(quat_log(-q), rv, atol=1e-12)  # q and -q: same rotvec


def test_quat_exp_log_near_zero_and_shortest():
    for mag in (0.0, 1e-300, 1e-12, 1e-8, 9.9e-5, 1.01e-4, 1e-3):
        rv = mag * np.array([0.6, -0.8, 0.0])
        q = quat_exp(rv)
        assert np.all(np.isfinite(q))
        np.testing.assert_allclose(q[1:], 0.5 * rv * (1 - mag**2 / 24), rtol=1e-14, atol=0)
        np.testing.assert_allclose(quat_log(q), rv, rtol=1e-12, atol=1e-300)
    # 200 deg about +z is the same rotation as 160 deg about -z: log returns the shortest.
    rv = quat_log(quat_exp(np.radians(200.0) * np.array([0.0, 0.0, 1.0])))
    np.testing.assert_allclose(rv, np.radians(160.0) * np.array([0.0, 0.0, -1.0]), atol=1e-14)
    assert np.linalg.norm(quat_log(np.array([0.0, 1.0, 0.0, 0.0]))) == pytest.approx(math.pi)


# ------------------------------------------------------------------ derivative (eq. 38)


A_VEC = np.array([0.3, -0.5, 0.2])  # rad/s
B_VEC = np.array([-0.4, 0.1, 0.7])  # rad/s
Q_START = quat_normalize([0.9, 0.1, -0.3, 0.2])


def q_closed(t: float) -> np.ndarray:
    """Known trajectory q(t) = exp(a t) ⊗ exp(b t) ⊗ q_start (non-commuting rotations)."""
    return quat_mul(quat_mul(quat_exp(A_VEC * t), quat_exp(B_VEC * t)), Q_START)


def w_closed(t: float) -> np.ndarray:
    """World angular velocity of q_closed: a + R(exp(a t)) b."""
    return A_VEC + quat_to_matrix(quat_exp(A_VEC * t)) @ B_VEC


def test_w_closed_is_right():
    """Independent check of the reference: [w x] = dR/dt R^T by central differences."""
    h = 1e-6
    for t in (0.0, 0.7, 2.3):
        Rdot = (quat_to_matrix(q_closed(t + h)) - quat_to_matrix(q_closed(t - h))) / (2 * h)
        np.testing.assert_allclose(
            vee(Rdot @ quat_to_matrix(q_closed(t)).T), w_closed(t), atol=1e-8
        )


def test_quat_derivative_matches_finite_differences():
    h = 1e-6
    for t in np.linspace(0.0, 3.0, 7):
        fd = (q_closed(t + h) - q_closed(t - h)) / (2 * h)
        np.testing.assert_allclose(quat_derivative(q_closed(t), w_closed(t)), fd, atol=1e-9)


def test_quat_derivative_printed_sign_would_fail():
    """notes E15: using eta I + [eps x] with a world w is wrong (derivatives differ)."""
    t, h = 1.1, 1e-6
    q, w = q_closed(t), w_closed(t)
    fd = (q_closed(t + h) - q_closed(t - h)) / (2 * h)
    wrong = quat_derivative_body(q, w)  # body formula fed a world w
    assert np.linalg.norm(wrong - fd) > 1e-2


def test_body_and_world_forms_agree(rng):
    for _ in range(50):
        q = random_quat(rng)
        w_world = rng.normal(size=3)
        w_body = quat_to_matrix(q).T @ w_world
        np.testing.assert_allclose(
            quat_derivative_body(q, w_body), quat_derivative(q, w_world), atol=1e-15
        )
        # The product forms: 1/2 (0, w) ⊗ q and 1/2 q ⊗ (0, w_body).
        np.testing.assert_allclose(
            quat_derivative(q, w_world), 0.5 * quat_mul(np.r_[0.0, w_world], q), atol=1e-15
        )
        np.testing.assert_allclose(
            quat_derivative_body(q, w_body), 0.5 * quat_mul(q, np.r_[0.0, w_body]), atol=1e-15
        )
        # q_dot is tangent to the unit sphere.
        assert float(q @ quat_derivative(q, w_world)) == pytest.approx(0.0, abs=1e-15)


# ---------------------------------------------------------------------------- integration


def test_integrate_constant_world_rate_matches_closed_form(rng):
    q0 = random_quat(rng)
    w = np.array([0.8, -1.3, 0.5])  # rad/s, |w| ~ 1.6 rad/s
    T, n = 5.0, 1000
    dt = T / n
    expected = quat_mul(quat_exp(w * T), q0)

    q_exp = q0.copy()
    q_rk4 = q0.copy()
    for k in range(n):
        q_exp = quat_integrate(q_exp, w, dt)
        q_rk4 = rk4_step(q_rk4, lambda _t: w, k * dt, dt)
        assert abs(np.linalg.norm(q_exp) - 1.0) < 1e-14
        assert abs(np.linalg.norm(q_rk4) - 1.0) < 1e-14
    np.testing.assert_allclose(q_exp, expected, atol=1e-12)  # exact up to round-off
    np.testing.assert_allclose(q_rk4, expected, atol=1e-10)  # RK4: O(dt^4)
    # Not the body-frame composition q0 ⊗ exp(w T) (which would be the printed-sign result).
    assert not same_rotation(q_exp, quat_mul(q0, quat_exp(w * T)), atol=1e-3)


def test_integrate_single_step_is_exact():
    q0 = quat_normalize([0.3, -0.2, 0.9, 0.1])
    w = np.array([2.0, 0.0, -1.0])
    assert same_rotation(quat_integrate(q0, w, 0.75), quat_mul(quat_exp(1.5 * w / 2), q0))


def test_rk4_time_varying_rate_matches_closed_form():
    T, n = 3.0, 600
    dt = T / n
    q = q_closed(0.0)
    for k in range(n):
        q = rk4_step(q, w_closed, k * dt, dt)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-14
    np.testing.assert_allclose(q, q_closed(T), atol=1e-10)


def test_rk4_time_varying_rate_matches_fine_matrix_reference(rng):
    """Reference: the matrix ODE dR/dt = [w x] R, solved tightly by scipy (no quaternions)."""
    q0 = random_quat(rng)

    def w_of_t(t: float) -> np.ndarray:
        return np.array([math.sin(1.3 * t), 0.5 * math.cos(2.0 * t), 0.4 * t])

    T = 4.0

    def rhs(t, y):
        return (skew(w_of_t(t)) @ y.reshape(3, 3)).ravel()

    sol = solve_ivp(
        rhs, (0.0, T), to_scipy(q0).as_matrix().ravel(), method="DOP853", rtol=1e-12, atol=1e-13
    )
    R_ref = sol.y[:, -1].reshape(3, 3)

    n = 800
    dt = T / n
    q_rk4 = q0.copy()
    q_mid = q0.copy()  # exponential map with the midpoint rate: 2nd order
    for k in range(n):
        q_rk4 = rk4_step(q_rk4, w_of_t, k * dt, dt)
        q_mid = quat_integrate(q_mid, w_of_t((k + 0.5) * dt), dt)
    assert np.linalg.norm(q_rk4) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(quat_to_matrix(q_rk4), R_ref, atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(q_mid), R_ref, atol=1e-4)


# --------------------------------------------------------------------------- Euler angles


def test_quat_from_euler_matches_scipy_zyx(rng):
    for _ in range(100):
        roll, yaw = rng.uniform(-math.pi, math.pi, size=2)
        pitch = rng.uniform(-math.pi / 2, math.pi / 2)
        q = quat_from_euler_zyx(roll, pitch, yaw)
        # scipy: intrinsic 'ZYX' with angles (yaw, pitch, roll) = Rz(yaw) Ry(pitch) Rx(roll).
        ref = Rotation.from_euler("ZYX", [yaw, pitch, roll])
        assert same_rotation(q, from_scipy(ref))
        Rx = Rotation.from_rotvec([roll, 0, 0]).as_matrix()
        Ry = Rotation.from_rotvec([0, pitch, 0]).as_matrix()
        Rz = Rotation.from_rotvec([0, 0, yaw]).as_matrix()
        np.testing.assert_allclose(quat_to_matrix(q), Rz @ Ry @ Rx, atol=1e-14)


def test_euler_round_trip(rng):
    lim = math.radians(89.9)
    for _ in range(500):
        roll, yaw = rng.uniform(-math.pi, math.pi, size=2)
        pitch = rng.uniform(-lim, lim)
        r2, p2, y2 = euler_zyx_from_quat(quat_from_euler_zyx(roll, pitch, yaw))
        np.testing.assert_allclose([r2, p2, y2], [roll, pitch, yaw], atol=1e-11)
        # Same as scipy's decomposition.
        sy, sp, sr = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_euler("ZYX")
        np.testing.assert_allclose([r2, p2, y2], [sr, sp, sy], atol=1e-10)
    # And from random quaternions (both signs).
    for _ in range(200):
        q = random_quat(rng)
        ang = euler_zyx_from_quat(q)
        assert same_rotation(quat_from_euler_zyx(*ang), q)
        assert euler_zyx_from_quat(-q) == pytest.approx(ang, abs=1e-12)


@pytest.mark.parametrize("pitch_sign", [1.0, -1.0])
def test_euler_gimbal_lock_no_nan_same_rotation(rng, pitch_sign):
    for _ in range(50):
        roll, yaw = rng.uniform(-math.pi, math.pi, size=2)
        q = quat_from_euler_zyx(roll, pitch_sign * math.pi / 2, yaw)
        r2, p2, y2 = euler_zyx_from_quat(q)
        assert all(math.isfinite(v) for v in (r2, p2, y2))
        assert r2 == 0.0
        assert p2 == pitch_sign * math.pi / 2
        assert same_rotation(quat_from_euler_zyx(r2, p2, y2), q, atol=1e-12)
    # Slightly non-unit / rounded quaternions beyond |sin(pitch)| = 1 never give NaN.
    q = quat_from_euler_zyx(0.3, math.pi / 2, -0.2) * (1 + 1e-12)
    assert all(math.isfinite(v) for v in euler_zyx_from_quat(q))
    # Just off the lock the general branch is used and the rotation is still reproduced.
    q = quat_from_euler_zyx(0.3, math.pi / 2 - 1e-7, -0.2)
    assert same_rotation(quat_from_euler_zyx(*euler_zyx_from_quat(q)), q, atol=1e-12)


def test_euler_rates_matrix_against_finite_differences(rng):
    """notes E14: w_world = E(angles) @ angle_rates, with w from dR/dt R^T."""
    h = 1e-6
    for _ in range(30):
        c0 = rng.uniform(-1.2, 1.2, size=3)
        c1 = rng.normal(size=3)
        c2 = rng.normal(size=3)

        def ang(t, c0=c0, c1=c1, c2=c2):
            return c0 + c1 * t + c2 * t * t

        def R(t, ang=ang):
            r, p, y = ang(t)
            return Rotation.from_euler("ZYX", [y, p, r]).as_matrix()

        t = rng.uniform(0.0, 0.3)
        rates = c1 + 2 * c2 * t
        w_fd = vee((R(t + h) - R(t - h)) / (2 * h) @ R(t).T)
        E = euler_rates_matrix(*ang(t))
        np.testing.assert_allclose(E @ rates, w_fd, atol=1e-8)
        np.testing.assert_allclose(euler_rates_from_omega(ang(t), w_fd), rates, atol=1e-7)
        np.testing.assert_allclose(E @ euler_rates_from_omega(ang(t), w_fd), w_fd, atol=1e-12)


def test_euler_rates_matrix_printed_order_would_fail():
    """Eq. (36) as printed puts alpha (= roll) where yaw belongs (notes E14): it fails the FD."""
    c0, c1 = np.array([0.4, 0.3, -0.9]), np.array([0.2, -0.5, 0.7])
    h, t = 1e-6, 0.1

    def R(t):
        r, p, y = c0 + c1 * t
        return Rotation.from_euler("ZYX", [y, p, r]).as_matrix()

    w_fd = vee((R(t + h) - R(t - h)) / (2 * h) @ R(t).T)
    a, b, _ = c0 + c1 * t
    printed = np.array(
        [
            [math.cos(a) * math.cos(b), -math.sin(a), 0.0],
            [math.sin(a) * math.cos(b), math.cos(a), 0.0],
            [-math.sin(b), 0.0, 1.0],
        ]
    )
    assert np.linalg.norm(printed @ c1 - w_fd) > 0.1
    np.testing.assert_allclose(euler_rates_matrix(*(c0 + c1 * t)) @ c1, w_fd, atol=1e-8)


def test_euler_rates_from_omega_raises_at_gimbal_lock():
    for p in (math.pi / 2, -math.pi / 2, math.pi / 2 + 1e-12):
        with pytest.raises(ValueError, match="gimbal lock"):
            euler_rates_from_omega((0.1, p, 0.2), np.array([0.1, 0.2, 0.3]))
    # Close to, but not at, the lock: finite.
    r = euler_rates_from_omega((0.1, math.pi / 2 - 1e-6, 0.2), np.array([0.1, 0.2, 0.3]))
    assert np.all(np.isfinite(r))


# ------------------------------------------------------------------------- attitude error


def test_attitude_error_sign_and_frame(rng):
    for _ in range(20):
        q = random_quat(rng)
        angle = 0.01
        q_des = quat_mul(quat_exp(angle * np.array([1.0, 0.0, 0.0])), q)  # world +x
        e, a = attitude_error(q_des, q)
        np.testing.assert_allclose(e, [angle, 0.0, 0.0], atol=1e-14)
        assert a == pytest.approx(angle, abs=1e-14)
        # A body-frame rotation shows up rotated into the world frame.
        q_des_b = quat_mul(q, quat_exp(angle * np.array([1.0, 0.0, 0.0])))
        e_b, _ = attitude_error(q_des_b, q)
        np.testing.assert_allclose(e_b, quat_to_matrix(q) @ [angle, 0.0, 0.0], atol=1e-14)
    e0, a0 = attitude_error(q, q)
    np.testing.assert_allclose(e0, 0.0, atol=1e-15)
    assert a0 == pytest.approx(0.0, abs=1e-15)


def test_attitude_error_magnitude_is_geodesic_angle(rng):
    for _ in range(100):
        q, q_des = random_quat(rng), random_quat(rng)
        e, a = attitude_error(q_des, q)
        geodesic = 2.0 * math.acos(min(1.0, abs(float(q @ q_des))))
        assert a == pytest.approx(geodesic, abs=1e-7)
        assert 0.0 <= a <= math.pi
        assert np.linalg.norm(e) == pytest.approx(a, abs=1e-14)
        # Matches scipy's relative rotation magnitude.
        rel = to_scipy(q_des) * to_scipy(q).inv()
        assert a == pytest.approx(rel.magnitude(), abs=1e-10)
        np.testing.assert_allclose(e, rel.as_rotvec(), atol=1e-9)


def test_attitude_error_shortest_for_q_and_minus_q(rng):
    q = random_quat(rng)
    q_des = quat_mul(quat_exp(np.radians(200.0) * np.array([0.0, 0.0, 1.0])), q)
    expected = np.radians(160.0) * np.array([0.0, 0.0, -1.0])
    for qq, qd in ((q, q_des), (-q, q_des), (q, -q_des), (-q, -q_des)):
        e, a = attitude_error(qd, qq)
        np.testing.assert_allclose(e, expected, atol=1e-12)
        assert a == pytest.approx(np.radians(160.0), abs=1e-12)


def test_attitude_error_feedback_converges(rng):
    k, dt, n = 2.0, 0.01, 1000
    for _ in range(5):
        q_des = random_quat(rng)
        axis = quat_normalize(np.r_[0.0, rng.normal(size=3)])[1:]
        q = quat_mul(quat_exp(-np.radians(170.0) * axis), q_des)  # 170 deg away
        _, a0 = attitude_error(q_des, q)
        angles = [a0]
        for _ in range(n):
            e, _ = attitude_error(q_des, q)
            q = quat_integrate(q, k * e, dt)
            angles.append(attitude_error(q_des, q)[1])
        angles = np.array(angles)
        assert np.all(np.diff(angles) < 0.0)
        # The axis is fixed, so the angle contracts by exactly (1 - k dt) per exact step.
        np.testing.assert_allclose(
            angles, a0 * (1.0 - k * dt) ** np.arange(n + 1), rtol=1e-9, atol=1e-14
        )
        assert angles[-1] < 1e-8
        # Wrong sign diverges (moves away).
        q_bad = quat_mul(quat_exp(0.01 * axis), q_des)
        for _ in range(10):
            q_bad = quat_integrate(q_bad, -k * attitude_error(q_des, q_bad)[0], dt)
        assert attitude_error(q_des, q_bad)[1] > 0.01
