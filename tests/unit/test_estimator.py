"""The dynamic runs' attitude estimate (issue 22, ``control/estimator.py``): the complementary
filter of the star tracker's attitude and the gyro's rate, and its derived time constant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spacearm.control.estimator import AttitudeFilter, filter_time_constant
from spacearm.maths.attitude import quat_conj, quat_exp, quat_log, quat_mul


def test_the_time_constant_follows_the_sensors():
    assert filter_time_constant(0.0, 1e-4, 0.01, 10.0) == 0.0  # a perfect star tracker
    assert filter_time_constant(1e-4, 0.0, 0.01, 10.0) == 10.0  # a perfect gyro: the run
    assert math.isclose(filter_time_constant(2e-4, 1e-3, 0.01, 10.0), 0.2)
    assert filter_time_constant(1e-6, 1.0, 0.01, 10.0) == 0.01  # at least a cycle
    assert filter_time_constant(1.0, 1e-9, 0.01, 10.0) == 10.0  # at most the run


def test_no_time_constant_passes_the_measurement_through():
    f = AttitudeFilter(0.0, 0.01)
    f.reset(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    q = quat_exp([0.01, -0.02, 0.005])
    np.testing.assert_array_equal(f.update(q, np.zeros(3)), q)
    assert not f.active


def test_a_constant_rate_is_followed_exactly():
    dt = 0.01
    w = np.array([0.02, -0.01, 0.03])  # rad/s, world
    q = np.array([1.0, 0.0, 0.0, 0.0])
    f = AttitudeFilter(0.5, dt)
    f.reset(q, w)
    for _ in range(500):
        q = quat_mul(quat_exp(w * dt), q)
        est = f.update(q, w)
    assert np.linalg.norm(quat_log(quat_mul(est, quat_conj(q)))) < 1e-12


def test_a_varying_rate_is_followed_without_lag():
    """A manoeuvre's rate profile (0 -> 1.8 deg/s -> 0 about one axis, exact attitude known),
    perfect sensors and a time constant of the whole run: the estimate integrates the rates
    over each cycle (their mean), not the last cycle's rate, which lagged half a cycle
    (0.5 dt |w| = 0.009 deg mid-run)."""
    dt, T = 0.01, 10.0
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    wmax = math.radians(1.8)
    t = np.arange(0.0, T + dt / 2, dt)
    rate = wmax * np.sin(np.pi * t / T) ** 2
    angle = wmax * (t / 2 - T / (4 * np.pi) * np.sin(2 * np.pi * t / T))  # its integral
    f = AttitudeFilter(T, dt)
    f.reset(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    worst = 0.0
    for k in range(1, len(t)):
        q = quat_exp(angle[k] * axis)
        est = f.update(q, rate[k] * axis)
        worst = max(worst, float(np.linalg.norm(quat_log(quat_mul(est, quat_conj(q))))))
    assert worst < 0.01 * 0.5 * dt * wmax


def test_it_averages_the_star_tracker_noise():
    """A base at rest, white attitude noise sigma per axis: the estimate's error is the
    first-order filter's, standard deviation sigma sqrt(alpha / (2 - alpha)) per axis."""
    dt, tau, sigma = 0.01, 0.2, math.radians(0.01)
    f = AttitudeFilter(tau, dt)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    f.reset(q0, np.zeros(3))
    rng = np.random.default_rng(3)
    err = []
    for k in range(20000):
        meas = quat_exp(sigma * rng.standard_normal(3))
        est = f.update(meas, np.zeros(3))
        if k > 200:
            err.append(quat_log(est))  # the rotation vector of the error (rad)
    err = np.array(err)
    alpha = dt / tau
    expected = sigma * math.sqrt(alpha / (2.0 - alpha))
    np.testing.assert_allclose(err.std(axis=0), expected, rtol=0.1)
    assert expected < 0.2 * sigma  # the point: far below the measurement's own noise


def test_joint_filter_integrates_exact_rates_and_averages_the_encoders():
    """The joint estimate follows a motion known by its exact rates and keeps the encoders'
    white noise out (its error far below the noise), and 0 passes the measurement through."""
    from spacearm.control.estimator import JointFilter

    dt, T = 0.01, 10.0
    rng = np.random.default_rng(5)
    f = JointFilter(T, dt)
    t = np.arange(0.0, T + dt / 2, dt)
    w = 2 * np.pi / T  # a manoeuvre's pace: one period over the run
    q = np.stack([0.5 * np.sin(w * t), 0.05 * t, np.cos(w * t)], axis=1)
    dq = np.stack([0.5 * w * np.cos(w * t), 0.05 * np.ones_like(t), -w * np.sin(w * t)],
                  axis=1)
    f.reset(q[0], dq[0])
    sigma = np.radians(0.001)
    err = []
    for k in range(1, len(t)):
        est = f.update(q[k] + sigma * rng.standard_normal(3), dq[k])
        err.append(np.abs(est - q[k]).max())
    assert max(err[100:]) < 0.5 * sigma  # the noise averaged out, the motion followed
    raw = JointFilter(0.0, dt)
    assert raw.update(q[5] + sigma, dq[5]) == pytest.approx(q[5] + sigma)
    assert JointFilter(0.0, dt).update(q[3] + 1e-3, dq[3]) == pytest.approx(q[3] + 1e-3)
    assert not JointFilter(0.0, dt).active and f.active


@pytest.mark.parametrize("tau, rate_sigma", [(0.0, 0.0), (0.2, 0.0), (0.2, 1e-3), (10.0, 0.0)])
def test_the_chatter_floor_knows_the_estimate_s_differences(tau, rate_sigma):
    """``runners.noise_floor.estimate_differences``: the first and second row-to-row
    differences of the attitude estimate's error (a base at rest, white star-tracker and gyro
    noise) have the standard deviations it gives, filtered or not."""
    from spacearm.runners.noise_floor import estimate_differences

    dt, sigma = 0.01, math.radians(0.01)
    f = AttitudeFilter(tau, dt)
    f.reset(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    rng = np.random.default_rng(11)
    err = []
    for _ in range(30000):
        meas = quat_exp(sigma * rng.standard_normal(3))
        err.append(quat_log(f.update(meas, rate_sigma * rng.standard_normal(3))))
    err = np.array(err)[3000:]
    d1, d2 = estimate_differences(sigma, tau, dt, rate_sigma)
    np.testing.assert_allclose(np.diff(err, axis=0).std(axis=0), d1, rtol=0.06)
    np.testing.assert_allclose(np.diff(err, n=2, axis=0).std(axis=0), d2, rtol=0.06)
