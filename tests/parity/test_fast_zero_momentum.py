"""The global planner's C++ twin (``spacearm.native._pinfast.ZeroMomentum``) against its Python
references: the zero-momentum integration of a joint path with its sensitivities
(:meth:`ZeroMomentumPath.evaluate` against :meth:`~ZeroMomentumPath.evaluate_reference`) and
the task matrices with their central differences (:meth:`OptimalProblem.task_matrices`), to
rounding, on the shipped robot, random robots and a real arm; and whole solves, equal to the
solver's tolerance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.robotgen import random_robot_urdf

from spacearm.maths.attitude import quat_from_euler_zyx
from spacearm.model.robot import SpaceRobot
from spacearm.planners.optimal import OptimalOptions, OptimalProblem, solve_optimal
from spacearm.planners.optimal import zero_momentum as zm_mod
from spacearm.planners.optimal.basis import PathBasis
from spacearm.planners.optimal.solve import FD_EPS, neg_logdet_gram
from spacearm.planners.optimal.zero_momentum import ZeroMomentumPath, so3_exp

NATIVE_REQUIRED = (zm_mod._ZeroMomentum is not None, "spacearm.native._pinfast (ZeroMomentum)")
ROOT = Path(__file__).resolve().parents[2]
#: rounding: the two paths differ in their LU solves and summation orders only
RTOL = 1e-12


def _robots():
    yield SpaceRobot.builtin("zhou2017")
    for seed in (2, 5, 11):
        yield SpaceRobot(random_robot_urdf(seed, 3 + seed % 5), source=f"random{seed}")


def _panda() -> SpaceRobot:
    from spacearm.config.scenario import load_scenario

    return load_scenario(ROOT / "scenarios" / "panda-on-satellite.toml").build_robot()


def _close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    assert a.shape == b.shape, what
    scale = max(float(np.max(np.abs(b))), 1e-300)
    err = float(np.max(np.abs(a - b)))
    assert err <= RTOL * scale, f"{what}: native differs from the reference by {err:.3e} " \
                                f"(scale {scale:.3e})"


def _paths(robot: SpaceRobot, seed: int):
    """Paths with and without a start motion and a start attitude, on two grids."""
    rng = np.random.default_rng(seed)
    basis = PathBasis(4)
    for intervals, moving in ((40, False), (17, True)):
        D = rng.normal(scale=0.2, size=(2, robot.n)) if moving else None
        R0 = so3_exp(rng.normal(size=3)) if moving else None
        zm = ZeroMomentumPath(robot, basis, robot.q0, float(rng.uniform(3.0, 20.0)), intervals,
                              start_motion=D, R0=R0)
        assert zm.uses_native
        yield zm, rng.normal(scale=0.4, size=(basis.m, robot.n))


def _compare_paths(robot: SpaceRobot, seed: int) -> None:
    for zm, C in _paths(robot, seed):
        for derivs, rates in ((False, False), (True, False), (True, True)):
            a = zm.evaluate(C, derivs, rates)
            b = zm.evaluate_reference(C, derivs, rates)
            _close(a.R, b.R, "R")
            np.testing.assert_array_equal(a.d_T, b.d_T)
            np.testing.assert_array_equal(a.J_d_T, b.J_d_T)
            if derivs:
                _close(a.dphi, b.dphi, "dphi")
            if rates:
                _close(a.W, b.W, "W")
                _close(a.dW, b.dW, "dW")
            else:
                assert a.W is None and b.W is None


@pytest.mark.parametrize("robot", list(_robots()), ids=lambda r: f"{r.name}-n{r.n}")
def test_native_integration_equals_reference(robot):
    _compare_paths(robot, robot.n)


def test_native_integration_on_a_real_arm():
    _compare_paths(_panda(), 3)


def test_native_integration_with_momentum_takes_the_reference():
    """A nonzero momentum takes the collocation path, which has no twin: both calls give the
    same bits."""
    robot = SpaceRobot.builtin("zhou2017")
    rng = np.random.default_rng(0)
    basis = PathBasis(4)
    zm = ZeroMomentumPath(robot, basis, robot.q0, 10.0, 20, L_world=np.array([0.3, -0.2, 0.1]))
    C = rng.normal(scale=0.3, size=(basis.m, robot.n))
    a, b = zm.evaluate(C, True, True), zm.evaluate_reference(C, True, True)
    for f in ("R", "dphi", "W", "dW"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def _problem(robot: SpaceRobot, **opts) -> OptimalProblem:
    return OptimalProblem(robot, robot.q0, np.array([0.05, -0.03, 0.02]),
                          quat_from_euler_zyx(0.1, -0.05, 0.08), 10.0,
                          np.full(robot.n, 1.0), OptimalOptions(**opts))


@pytest.mark.parametrize("robot", [*_robots(), _panda()], ids=lambda r: f"{r.name}-n{r.n}")
def test_native_task_matrices_equal_reference(robot):
    pr = _problem(robot)
    assert pr._gpinfast is not None
    rng = np.random.default_rng(robot.n)
    qs = robot.q0 + rng.normal(scale=0.5, size=(6, robot.n))
    for eps in (None, 1e-6):
        a = pr.task_matrices(qs, eps)
        b = pr.task_matrices(qs, eps, use_native=False)
        _close(a[0], b[0], "G")
        if eps is None:
            assert a[1] is None and b[1] is None
        else:
            _close(a[1], b[1], "G(q + eps e_j)")
            _close(a[2], b[2], "G(q - eps e_j)")
            # the central differences of the two agree to the rounding of one difference
            da, db = (a[1] - a[2]) / 2e-6, (b[1] - b[2]) / 2e-6
            assert float(np.max(np.abs(da - db))) <= 1e-9 * float(np.max(np.abs(db)))


def _solve(robot, native: bool, monkeypatch):
    with monkeypatch.context() as mp:
        if not native:
            mp.setattr(zm_mod, "_ZeroMomentum", None)
            mp.setattr(zm_mod, "_TWINS", type(zm_mod._TWINS)())
        pr = _problem(robot)
        assert (pr._gpinfast is not None) == native
        assert pr.zm.uses_native == native
        return pr, solve_optimal(pr)


def test_solve_with_the_twin_equals_the_reference_solve(monkeypatch):
    """The whole global plan: the same iterations, the same answer to the solver's tolerance."""
    robot = SpaceRobot.builtin("zhou2017")
    pr_n, nat = _solve(robot, True, monkeypatch)
    pr_r, ref = _solve(robot, False, monkeypatch)
    assert nat.success and ref.success, (nat.reason, ref.reason)
    assert nat.iterations == ref.iterations
    scale = float(np.max(np.abs(ref.C)))
    assert float(np.max(np.abs(nat.C - ref.C))) <= 1e-6 * scale
    tol = OptimalOptions()
    assert nat.final_attitude_error_rad <= tol.attitude_tolerance_rad
    assert nat.final_ee_error_m <= tol.ee_tolerance_m


def _six_or_more():
    """Robots whose G (6 x n) can have full rank: with fewer than 6 joints G G^T is singular
    and its log determinant rounding noise (its sign decides between a value and the cap)."""
    yield SpaceRobot.builtin("zhou2017")
    for seed, n in ((3, 6), (4, 7), (7, 8)):
        yield SpaceRobot(random_robot_urdf(seed, n), source=f"random{seed}")
    yield _panda()


@pytest.mark.parametrize("robot", list(_six_or_more()), ids=lambda r: f"{r.name}-n{r.n}")
def test_native_log_dets_equal_reference(robot):
    """The singularity cost's terms -log det(G G^T) (task_logdets) against the reference
    formula (neg_logdet_gram) on the reference task matrices, values and central
    differences."""
    pr = _problem(robot)
    rng = np.random.default_rng(robot.n + 1)
    qs = np.ascontiguousarray(robot.q0 + rng.normal(scale=0.5, size=(7, robot.n)))
    P, n = qs.shape
    ld, plus, minus = np.empty(P), np.empty((P, n)), np.empty((P, n))
    pr._gpinfast.task_logdets(P, qs, pr.L, FD_EPS, ld, plus, minus)
    G, Gp, Gm = pr.task_matrices(qs, FD_EPS, use_native=False)
    ref = neg_logdet_gram(G)
    assert np.all(ref < 1e3)  # regular points: a real comparison
    np.testing.assert_allclose(ld, ref, rtol=0, atol=1e-11 * max(1.0, float(np.max(np.abs(ref)))))
    d_nat = (plus - minus) / (2 * FD_EPS)
    d_ref = (neg_logdet_gram(Gp) - neg_logdet_gram(Gm)) / (2 * FD_EPS)
    # a difference of two values equal to ~1e-14 over 2e-6: equal to ~1e-8 of the slope
    assert float(np.max(np.abs(d_nat - d_ref))) <= 1e-6 * max(1.0, float(np.max(np.abs(d_ref))))
    # the reference caps an exactly singular G
    Z = np.zeros((1, 6, n))
    assert neg_logdet_gram(Z)[0] == 1e3


def test_singularity_cost_with_the_twin_equals_the_reference(monkeypatch):
    robot = SpaceRobot.builtin("zhou2017")
    pr = _problem(robot)
    rng = np.random.default_rng(8)
    x = np.concatenate([rng.normal(scale=0.2, size=pr.nx), np.zeros(len(pr.pack(
        np.zeros((pr.m, pr.n)))) - pr.nx)])
    v_n, g_n = pr.singularity_cost(x, grad=True)
    monkeypatch.setattr(pr, "_gpinfast", None)
    pr._gkey = None
    v_r, g_r = pr.singularity_cost(x, grad=True)
    assert abs(v_n - v_r) <= 1e-11 * max(1.0, abs(v_r))
    np.testing.assert_allclose(g_n, g_r, rtol=0, atol=1e-6 * max(1.0, float(np.max(np.abs(g_r)))))
