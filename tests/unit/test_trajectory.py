"""Tests for spacearm.maths.trajectory: trapezoidal profile, straight line, SLERP, hold."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from spacearm.maths.attitude import (
    quat_conj,
    quat_exp,
    quat_from_euler_zyx,
    quat_integrate,
    quat_log,
    quat_mul,
    quat_normalize,
)
from spacearm.maths.trajectory import HoldAttitude, LinearPath, SlerpAttitudePath, Trapezoid

PROFILES = [(10.0, 2.0), (10.0, 5.0), (1.0, 0.01), (3.0, 1.0)]


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> bool:
    return bool(np.allclose(a, b, atol=atol) or np.allclose(a, -b, atol=atol))


# ------------------------------------------------------------------------------ Trapezoid


@pytest.mark.parametrize(("T", "ta"), PROFILES)
def test_trapezoid_endpoints_and_clamping(T, ta):
    p = Trapezoid(T, ta)
    assert p.s(0.0) == 0.0
    assert p.s(T) == pytest.approx(1.0, abs=1e-15)
    assert p.s(-1.0) == 0.0 and p.s(T + 1.0) == 1.0
    for t in (-1.0, 0.0, T, T + 1.0):
        assert p.sdot(t) == 0.0
    assert p.sddot(-1.0) == 0.0 and p.sddot(T + 1.0) == 0.0
    assert p.s(0.5 * T) == pytest.approx(0.5, abs=1e-14)  # symmetric profile


@pytest.mark.parametrize(("T", "ta"), PROFILES)
def test_trapezoid_peak_rate_and_shape(T, ta):
    p = Trapezoid(T, ta)
    v = 1.0 / (T - ta)
    assert p.peak_rate == pytest.approx(v)
    ts = np.linspace(-0.1 * T, 1.1 * T, 20001)
    sd = np.array([p.sdot(t) for t in ts])
    assert sd.max() == pytest.approx(v, rel=1e-12)
    assert sd.min() >= 0.0
    assert p.sdot(0.5 * T) == pytest.approx(v)
    assert p.sddot(0.5 * ta) == pytest.approx(v / ta)
    assert p.sddot(T - 0.5 * ta) == pytest.approx(-v / ta)
    if ta < 0.5 * T:
        assert p.sddot(0.5 * T) == 0.0
    s = np.array([p.s(t) for t in ts])
    assert np.all(np.diff(s) >= 0.0)  # monotone
    assert s.min() == 0.0 and s.max() == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize(("T", "ta"), PROFILES)
def test_trapezoid_continuity(T, ta):
    p = Trapezoid(T, ta)
    eps = 1e-9
    for tb in (0.0, ta, T - ta, T):
        assert p.s(tb - eps) == pytest.approx(p.s(tb + eps), abs=1e-7)
        assert p.sdot(tb - eps) == pytest.approx(p.sdot(tb + eps), abs=1e-6)


@pytest.mark.parametrize(("T", "ta"), PROFILES)
def test_trapezoid_derivatives_integrate(T, ta):
    p = Trapezoid(T, ta)
    breaks = [ta, T - ta]
    for t in np.linspace(0.0, T, 13):
        s_int, _ = quad(p.sdot, 0.0, t, points=[b for b in breaks if 0 < b < t], limit=200)
        assert s_int == pytest.approx(p.s(t), abs=1e-12)
        sd_int, _ = quad(p.sddot, 0.0, t, points=[b for b in breaks if 0 < b < t], limit=200)
        assert sd_int == pytest.approx(p.sdot(t), abs=1e-10)
    # Finite differences too.
    h = 1e-6
    for t in np.linspace(0.01 * T, 0.99 * T, 37):
        if min(abs(t - b) for b in breaks) < 1e-4:
            continue
        assert (p.s(t + h) - p.s(t - h)) / (2 * h) == pytest.approx(p.sdot(t), abs=1e-7)
        assert (p.sdot(t + h) - p.sdot(t - h)) / (2 * h) == pytest.approx(p.sddot(t), abs=1e-6)


@pytest.mark.parametrize(
    ("T", "ta", "match"),
    [
        (0.0, 1.0, "duration"),
        (-1.0, 0.1, "duration"),
        (math.nan, 0.1, "duration"),
        (math.inf, 0.1, "duration"),
        (10.0, 0.0, "ramp"),
        (10.0, -1.0, "ramp"),
        (10.0, 5.0001, "ramp"),
        (10.0, math.nan, "ramp"),
    ],
)
def test_trapezoid_validation(T, ta, match):
    with pytest.raises(ValueError, match=match):
        Trapezoid(T, ta)


def test_trapezoid_triangle_allowed():
    p = Trapezoid(4.0, 2.0)
    assert p.peak_rate == pytest.approx(0.5)
    assert p.s(2.0) == pytest.approx(0.5)
    assert p.s(4.0) == pytest.approx(1.0)


# ----------------------------------------------------------------------------- LinearPath


def test_linear_path():
    prof = Trapezoid(10.0, 2.0)
    p0 = np.array([0.985, 0.0, 1.650])
    d = np.array([-0.035, 0.105, 0.070])
    path = LinearPath(p0, d, prof)
    np.testing.assert_allclose(path.position(0.0), p0)
    np.testing.assert_allclose(path.position(10.0), p0 + d, atol=1e-15)
    np.testing.assert_allclose(path.position(20.0), p0 + d, atol=1e-15)
    np.testing.assert_allclose(path.p1, [0.950, 0.105, 1.720], atol=1e-15)
    for t in (0.5, 3.0, 9.1):
        np.testing.assert_allclose(path.position(t), p0 + prof.s(t) * d)
        np.testing.assert_allclose(path.velocity(t), prof.sdot(t) * d)
        h = 1e-6
        fd = (path.position(t + h) - path.position(t - h)) / (2 * h)
        np.testing.assert_allclose(path.velocity(t), fd, atol=1e-9)
        # On the line from p0 in direction d.
        r = path.position(t) - p0
        assert np.linalg.norm(np.cross(r, d)) < 1e-15
    np.testing.assert_allclose(path.velocity(5.0), d / 8.0)
    np.testing.assert_allclose(path.acceleration(1.0), d / 8.0 / 2.0)


# ------------------------------------------------------------------------------ SLERP path


def test_slerp_endpoints_and_constant_axis():
    prof = Trapezoid(10.0, 2.0)
    q0 = quat_from_euler_zyx(0.1, -0.2, 0.3)
    q1 = quat_from_euler_zyx(math.radians(3.0), math.radians(3.0), 0.0)
    path = SlerpAttitudePath(q0, q1, prof)
    rv = quat_log(quat_mul(q1, quat_conj(q0)))
    axis = rv / np.linalg.norm(rv)
    assert path.angle == pytest.approx(np.linalg.norm(rv))
    assert same_rotation(path.attitude(0.0), q0)
    assert same_rotation(path.attitude(10.0), q1)
    assert same_rotation(path.attitude(15.0), q1)
    assert same_rotation(path.attitude(-1.0), q0)
    for t in np.linspace(0.05, 9.95, 25):
        q = path.attitude(t)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        # Rotation from q0 stays about the same world axis, by s(t) theta.
        rel = quat_log(quat_mul(q, quat_conj(q0)))
        np.testing.assert_allclose(rel, prof.s(t) * path.angle * axis, atol=1e-14)
        w = path.omega(t)
        np.testing.assert_allclose(np.cross(w, axis), 0.0, atol=1e-15)
        assert float(w @ axis) == pytest.approx(prof.sdot(t) * path.angle)
        np.testing.assert_allclose(path.alpha(t), prof.sddot(t) * path.angle * axis)
    np.testing.assert_allclose(path.omega(-1.0), 0.0)
    np.testing.assert_allclose(path.omega(11.0), 0.0)


def test_slerp_omega_integrates_to_attitude():
    """World omega fed to quat_integrate (eq. 38, notes E15) reproduces attitude(t)."""
    prof = Trapezoid(4.0, 1.0)
    q0 = quat_normalize([0.7, 0.2, -0.5, 0.4])
    q1 = quat_normalize([0.1, 0.9, 0.3, -0.2])
    path = SlerpAttitudePath(q0, q1, prof)
    assert path.angle > 1.0  # a large rotation, with q0 far from identity
    n = 4000
    dt = prof.duration_s / n
    q = q0.copy()
    for k in range(n):
        q = quat_integrate(q, path.omega((k + 0.5) * dt), dt)  # midpoint: exact axis, O(dt^2)
        if k % 500 == 499:
            assert same_rotation(q, path.attitude((k + 1) * dt), atol=1e-6)
    assert same_rotation(q, q1, atol=1e-6)
    # Omega is the finite-difference angular velocity of the attitude path, in the world frame.
    h, t = 1e-6, 0.6
    dq = (path.attitude(t + h) - path.attitude(t - h)) / (2 * h)
    w_fd = 2.0 * quat_mul(dq, quat_conj(path.attitude(t)))
    np.testing.assert_allclose(w_fd[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(w_fd[1:], path.omega(t), atol=1e-8)
    # Alpha is the derivative of omega.
    np.testing.assert_allclose(
        (path.omega(t + h) - path.omega(t - h)) / (2 * h), path.alpha(t), atol=1e-6
    )


def test_slerp_takes_shortest_way():
    prof = Trapezoid(2.0, 0.5)
    q0 = quat_normalize([0.3, 0.1, 0.2, 0.9])
    q1 = quat_mul(quat_exp(np.radians(200.0) * np.array([1.0, 0.0, 0.0])), q0)
    path = SlerpAttitudePath(q0, q1, prof)
    assert path.angle == pytest.approx(np.radians(160.0))
    np.testing.assert_allclose(
        path.rotvec, np.radians(160.0) * np.array([-1.0, 0.0, 0.0]), atol=1e-14
    )
    path_neg = SlerpAttitudePath(q0, -q1, prof)  # the sign of q1 does not matter
    np.testing.assert_allclose(path_neg.rotvec, path.rotvec, atol=1e-14)
    assert same_rotation(path.attitude(2.0), q1)


def test_slerp_zero_rotation():
    prof = Trapezoid(10.0, 2.0)
    q0 = quat_from_euler_zyx(0.2, 0.1, -0.3)
    ident = np.array([1.0, 0.0, 0.0, 0.0])
    for a, b in ((q0, q0), (q0, -q0), (ident, ident)):
        path = SlerpAttitudePath(a, b, prof)
        assert path.angle == pytest.approx(0.0, abs=1e-15)
        for t in (0.0, 1.0, 5.0, 10.0):
            assert np.all(np.isfinite(path.attitude(t)))
            assert same_rotation(path.attitude(t), a)
            np.testing.assert_allclose(path.omega(t), 0.0, atol=1e-15)
            np.testing.assert_allclose(path.alpha(t), 0.0, atol=1e-15)
    exact = SlerpAttitudePath(ident, ident, prof)
    assert exact.angle == 0.0
    np.testing.assert_array_equal(exact.attitude(3.0), ident)


def test_hold_attitude():
    q0 = quat_from_euler_zyx(0.0, 0.0, 0.0)
    hold = HoldAttitude(q0)
    for t in (0.0, 3.0, 100.0):
        np.testing.assert_array_equal(hold.attitude(t), q0)
        np.testing.assert_array_equal(hold.omega(t), np.zeros(3))
        np.testing.assert_array_equal(hold.alpha(t), np.zeros(3))
    a = hold.attitude(0.0)
    a[0] = 5.0  # the returned array is a copy
    np.testing.assert_array_equal(hold.attitude(0.0), q0)
