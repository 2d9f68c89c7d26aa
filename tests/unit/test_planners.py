"""The planners: tests that fail if the math is wrong (notes E7, E8, E11, E12, E13, E16, E17, E18).

Single planning steps at random states check each law's defining property (which task is
exact, what the residuals are in closed form); kinematic runs of the shipped examples check
the issue's required results; runs on random robots check momentum conservation.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from helpers.robotgen import random_robot_urdf, random_rotation, random_state
from helpers.robots import write_random_scenario

from spacearm.config.scenario import load_scenario
from spacearm.model.robot import SpaceRobot
from spacearm.planners import PLANNERS, PlannerParams, make_planner
from spacearm.planners.registry import PER_STEP
from spacearm.runners.plan import plan_scenario
from spacearm.telemetry.runlog import read_run_log

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
EXAMPLES = ("paper-example1", "paper-example2", "paper-example3")
ALGORITHMS = PER_STEP  # every per-step law of the registry (the global one: test_optimal.py)
RATE_LIMIT = 2.0  # rad/s, zhou2017's joint-rate limit
PINV = PlannerParams(inverse="pinv")


# --------------------------------------------------------------------------- helpers


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def random_robot(seed: int, n: int = 7) -> SpaceRobot:
    return SpaceRobot(random_robot_urdf(seed, n_joints=n), source=f"random:{seed}",
                      ee_link="ee_link")


ROBOTS = [("zhou2017", SpaceRobot.builtin("zhou2017"))] + [
    (f"random{seed}", random_robot(seed)) for seed in (0, 1, 2)
]
ROBOT_IDS = [r[0] for r in ROBOTS]


def random_pose(robot: SpaceRobot, rng: np.random.Generator):
    d = random_state(rng, robot.n)
    return robot.state(q=d["q"], base_pos_world=d["base_pos_world"],
                       base_quat_wxyz=d["base_quat_wxyz"])


def regular_workspaces(robot: SpaceRobot, seed: int, count: int, *, min_ratio: float = 0.02,
                       min_sv_JMP: float = 0.0):
    """``count`` snapshots of the workspace at random states well away from dynamic
    singularities (smallest/largest singular value of I_M and of J_M above ``min_ratio``)
    and with the smallest singular value of J_M P above ``min_sv_JMP`` times the largest of
    J_M (CTP's damping threshold is relative to it)."""
    rng = np.random.default_rng(seed)
    ws = robot.workspace()
    out = []
    for _ in range(400):
        ws.compute(random_pose(robot, rng))
        sI = np.linalg.svd(ws.I_M, compute_uv=False)
        sJ = np.linalg.svd(ws.J_M, compute_uv=False)
        _, _, Vt = np.linalg.svd(ws.I_M)
        P = np.eye(robot.n) - Vt[:3].T @ Vt[:3]
        sJP = np.linalg.svd(ws.J_M @ P, compute_uv=False)
        if sI[-1] < min_ratio * sI[0] or sJ[-1] < min_ratio * sJ[0] or sJP[-1] < min_sv_JMP * sJ[0]:
            continue
        out.append(snapshot(ws))
        if len(out) == count:
            return out
    raise AssertionError(f"only {len(out)} of {count} suitable states found")


def snapshot(ws) -> SimpleNamespace:
    """A frozen copy of the quantities the planners read."""
    return SimpleNamespace(I_S=ws.I_S.copy(), I_S_inv=ws.I_S_inv.copy(), I_M=ws.I_M.copy(),
                           J_S=ws.J_S.copy(), J_M=ws.J_M.copy(), J_G=ws.J_G.copy())


def commands(ws, rng: np.random.Generator, *, L0: bool = True):
    """Task velocities of realistic size: w_b ~ 0.01 rad/s, x_dot ~ 0.02 m/s, and a total
    angular momentum L0 of the size a 0.005 rad/s base rate would carry (or zero)."""
    w_b = 0.01 * rng.normal(size=3)
    x_dot = 0.02 * rng.normal(size=3)
    L = ws.I_S @ (0.005 * rng.normal(size=3)) if L0 else np.zeros(3)
    return w_b, x_dot, L


def step(name: str, n: int, ws, w_b, x_dot, L0=None, params: PlannerParams | None = None,
         reactionless: bool = False):
    r = make_planner(name, n, params, reactionless=reactionless).step(ws, w_b, x_dot, L0)
    return SimpleNamespace(dq=r.dq.copy(), R1=r.R1.copy(), R2=r.R2.copy(),
                           singularity=r.singularity, sv_I_M=r.sv_I_M.copy(),
                           sv_J_M=r.sv_J_M.copy(), sv_J_M_P=r.sv_J_M_P.copy(),
                           engaged=r.inverse_engaged)


def momentum_scale(ws, w_b, L0, dq) -> float:
    """Size of the terms of the momentum equation (4): a normaliser for R1."""
    return float(np.linalg.norm(ws.I_S @ w_b) + np.linalg.norm(L0)
                 + np.linalg.norm(ws.I_M, 2) * np.linalg.norm(dq))


def velocity_scale(ws, w_b, x_dot, dq) -> float:
    """Size of the terms of the end-effector equation (5): a normaliser for R2."""
    return float(np.linalg.norm(x_dot) + np.linalg.norm(ws.J_S @ w_b)
                 + np.linalg.norm(ws.J_M, 2) * np.linalg.norm(dq))


def svf_parts(A: np.ndarray, sigma0: float, nu: float):
    """Thin SVD of A, the SVF map f(s) (notes E13) and the SVF inverse V F^-1 U^T."""
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    f = s + 2.0 * sigma0 / (s * s + nu * s + 2.0)
    return U, s, Vt, f, Vt.T @ np.diag(1.0 / f) @ U.T


def true_ee_error(ws, x_dot, L0, R1, R2) -> np.ndarray:
    """End-effector velocity error with the base turning as momentum dictates (notes E18)."""
    return R2 + ws.J_S @ (ws.I_S_inv @ R1)


# --------------------------------------------------------------------------- shipped examples


@pytest.fixture(scope="module")
def example_runs(tmp_path_factory):
    """Every planner on every shipped example: {(example, algorithm): (RunResult, RunLog)}."""
    out = tmp_path_factory.mktemp("examples")
    runs = {}
    for ex in EXAMPLES:
        scenario = load_scenario(SCENARIOS / f"{ex}.toml")
        assert scenario.robot.joint_rate_limit_rad_s == (RATE_LIMIT,) * 7
        for alg in ALGORITHMS:
            res = plan_scenario(scenario, out / f"{ex}-{alg}.csv", algorithm=alg)
            runs[ex, alg] = (res, read_run_log(res.csv_path))
    return runs


@pytest.mark.parametrize("alg", ALGORITHMS)
@pytest.mark.parametrize("ex", EXAMPLES)
def test_every_planner_completes_every_example_within_the_rate_limit(example_runs, ex, alg):
    """Every run completes inside the joint limits, or stops where a joint reaches one: RNS
    and EJ at their algorithmic singularities in examples 1-2 spin joint 7 to the robot's
    assumed +-270 deg (robot.on_joint_limit = "stop", issue 10.2)."""
    res, log = example_runs[ex, alg]
    lo, hi = -4.7124, 4.7124
    if res.status == "failed" and (ex, alg) == ("paper-example2", "tprns"):
        # TP-RNS ends Example 2 with link 1 and link 3 interpenetrating (issue 20): it runs to
        # the end and fails by the clearance check, naming the pair and the time
        assert re.match(r"t=9\.\d+ s: 'link1' and 'link3' in contact", res.reason), res.reason
        assert len(log) == 1001
    elif res.status == "failed":
        assert alg in ("rns", "ej") and ex != "paper-example3", res.reason
        assert "joint limit: joint 7 'joint7'" in res.reason and "upper limit" in res.reason
        assert log.meta["status"] == "failed" and 1 < len(log) < 1001
        assert log.q[-1, 6] > hi and np.all(log.q[:-1] <= hi + 1e-4)  # stopped on the row
    else:
        assert res.status in ("met", "missed"), res.reason
        assert log.meta["status"] in ("met", "missed")
        assert len(log) == 1001  # 10 s at 0.01 s, both ends logged
        assert np.all((log.q >= lo) & (log.q <= hi + 1e-4))
    assert log.meta["algorithm"] == alg
    assert np.all(np.isfinite(log.data)), "NaN or inf in the run log"
    peak = float(np.max(np.abs(log.dq)))
    assert math.isfinite(res.summary["peak_joint_rate_rad_s"])
    assert res.summary["peak_joint_rate_rad_s"] == pytest.approx(peak, rel=1e-12)
    assert peak <= RATE_LIMIT * (1.0 + 1e-9)
    assert peak > 0.0


@pytest.mark.parametrize("alg", ["tprns", "ctp"])
@pytest.mark.parametrize("ex", EXAMPLES)
def test_tprns_and_ctp_meet_the_attitude_task_open_loop(example_runs, ex, alg):
    """The issue's required results: examples 1-2 reach the attitude target, example 3 holds
    the attitude, to 0.05 deg, with the joint-rate limit never engaged."""
    res, log = example_runs[ex, alg]
    s = res.summary
    assert s["rate_limit_engaged_rows"] == 0
    assert np.all(log.col("rate_scale") == 1.0)
    assert s["max_R1_norm"] < 1e-5  # base task primary: the momentum equation is met
    if ex == "paper-example3":
        assert s["max_attitude_error_deg"] <= 0.05
    else:
        assert s["final_attitude_error_deg"] <= 0.05
        # the target really is 3-4 deg away: the planner turned the base
        assert float(np.max(np.linalg.norm(log.base_omega, axis=1))) > 1e-3
    assert float(log.col("att_err_deg")[-1]) == pytest.approx(s["final_attitude_error_deg"])


@pytest.mark.parametrize("ex", EXAMPLES)
def test_ctp_tracks_the_end_effector_better_than_tprns(example_runs, ex):
    """Our planner's design claim: it drops TP-RNS's secondary-task residual (notes E12)."""
    ctp = example_runs[ex, "ctp"][0].summary["final_ee_error_mm"]
    tprns = example_runs[ex, "tprns"][0].summary["final_ee_error_mm"]
    assert ctp < tprns, (ctp, tprns)


@pytest.mark.parametrize("ex", ["paper-example1", "paper-example2"])
def test_swapped_priority_tracks_the_end_effector_in_the_runs(example_runs, ex):
    """End-effector first (notes E11): the end-effector task is met, the attitude is not."""
    s = example_runs[ex, "tprns_swapped"][0].summary
    assert s["max_ee_error_mm"] < 0.01
    assert s["final_attitude_error_deg"] > 1.0


# --------------------------------------------------------------------------- TP-RNS: R1 = 0


@pytest.mark.parametrize("name,robot", ROBOTS, ids=ROBOT_IDS)
def test_tprns_base_task_exact_with_pinv(name, robot):
    """Eq. 28 with the exact inverse: I_M dq = b, so R1 = 0 whatever the end-effector task."""
    rng = np.random.default_rng(100)
    for ws in regular_workspaces(robot, 1, 6):
        w_b, x_dot, L0 = commands(ws, rng)
        r = step("tprns", robot.n, ws, w_b, x_dot, L0, PINV)
        assert np.linalg.norm(r.dq) > 0
        assert np.linalg.norm(r.R1) <= 1e-9 * momentum_scale(ws, w_b, L0, r.dq)
        # and the end-effector part of dq is not zero: it lives in the reaction null space
        r0 = step("tprns", robot.n, ws, w_b, np.zeros(3), L0, PINV)
        d = r.dq - r0.dq
        assert np.linalg.norm(d) > 1e-3 * np.linalg.norm(r.dq)
        assert np.linalg.norm(ws.I_M @ d) <= 1e-9 * np.linalg.norm(ws.I_M, 2) * np.linalg.norm(d)


@pytest.mark.parametrize("name,robot", ROBOTS, ids=ROBOT_IDS)
def test_tprns_svf_leak_is_the_errata17_term(name, robot):
    """With SVF the filtered projector leaks (notes E16-E17):
    R1 = -(I - I_M X) b + U (S - S^2 F^-1) V^T J_M^# x_C, bounded by the filter's size."""
    rng = np.random.default_rng(200)
    p = PlannerParams()  # svf, sigma0 = 5e-7, nu = 15
    for ws in regular_workspaces(robot, 2, 6):
        w_b, x_dot, L0 = commands(ws, rng)
        r = step("tprns", robot.n, ws, w_b, x_dot, L0, p)
        U, s, Vt, f, X_I = svf_parts(ws.I_M, p.sigma0, p.nu)
        X_J = svf_parts(ws.J_M, p.sigma0, p.nu)[4]
        b = L0 - ws.I_S @ w_b
        y = X_J @ (x_dot - ws.J_S @ w_b)
        expected = -(np.eye(3) - ws.I_M @ X_I) @ b + U @ np.diag(s - s * s / f) @ Vt @ y
        scale = momentum_scale(ws, w_b, L0, r.dq)
        np.testing.assert_allclose(r.R1, expected, rtol=0, atol=1e-12 * scale)
        q = s * s + p.nu * s + 2.0
        bound = (np.max(2 * p.sigma0 / (q * f)) * np.linalg.norm(b)
                 + np.max(2 * p.sigma0 * s / (q * f)) * np.linalg.norm(y))
        assert np.linalg.norm(r.R1) <= bound * (1 + 1e-6) + 1e-12 * scale
        # the leak is genuinely there (not rounding) and of the sigma0-related size
        assert np.linalg.norm(r.R1) > 1e-3 * bound
        assert np.linalg.norm(r.R1) <= 1e-6 * scale


@pytest.mark.parametrize("name,robot", ROBOTS, ids=ROBOT_IDS)
def test_ctp_base_task_leaks_only_through_the_filter(name, robot):
    """CTP uses the exact projector: R1 = -(I - I_M X_I) b exactly (notes E17), even with a
    heavy filter (sigma0 = 1e-2), where TP-RNS's R1 carries the extra leak term."""
    rng = np.random.default_rng(300)
    p = PlannerParams(sigma0=1e-2)
    for ws in regular_workspaces(robot, 3, 5):
        w_b, x_dot, L0 = commands(ws, rng)
        X_I = svf_parts(ws.I_M, p.sigma0, p.nu)[4]
        b = L0 - ws.I_S @ w_b
        common = -(np.eye(3) - ws.I_M @ X_I) @ b
        c = step("ctp", robot.n, ws, w_b, x_dot, L0, p)
        t = step("tprns", robot.n, ws, w_b, x_dot, L0, p)
        scale = momentum_scale(ws, w_b, L0, c.dq) + momentum_scale(ws, w_b, L0, t.dq)
        assert np.linalg.norm(common) > 1e-10 * scale  # the filter engages: not rounding
        np.testing.assert_allclose(c.R1, common, rtol=0, atol=1e-12 * scale)
        # TP-RNS: the same term plus notes E17's leak of the end-effector task
        U, s, Vt, f, _ = svf_parts(ws.I_M, p.sigma0, p.nu)
        y = svf_parts(ws.J_M, p.sigma0, p.nu)[4] @ (x_dot - ws.J_S @ w_b)
        leak = U @ np.diag(s - s * s / f) @ Vt @ y
        np.testing.assert_allclose(t.R1, common + leak, rtol=0, atol=1e-12 * scale)
        extra = np.linalg.norm(t.R1 - common)
        assert extra > 100 * np.linalg.norm(c.R1 - common)
        assert extra > 1e-11 * scale
        # pure end-effector motion (b = 0): CTP leaves the base alone, TP-RNS does not
        zero = np.zeros(3)
        c0 = step("ctp", robot.n, ws, zero, x_dot, zero, p)
        t0 = step("tprns", robot.n, ws, zero, x_dot, zero, p)
        s0 = momentum_scale(ws, zero, zero, c0.dq) + momentum_scale(ws, zero, zero, t0.dq)
        assert np.linalg.norm(c0.R1) <= 1e-12 * s0
        U, s, Vt, f, _ = svf_parts(ws.I_M, p.sigma0, p.nu)
        y = svf_parts(ws.J_M, p.sigma0, p.nu)[4] @ x_dot
        leak = U @ np.diag(s - s * s / f) @ Vt @ y  # notes E17's extra term
        np.testing.assert_allclose(t0.R1, leak, rtol=0, atol=1e-12 * s0)
        assert np.linalg.norm(t0.R1) > 1e-10 * s0  # well above rounding
        assert np.linalg.norm(t0.R1) > 1e3 * np.linalg.norm(c0.R1)


# --------------------------------------------------------------------------- swapped priority


def printed_eq29(ws, w_b, x_dot, L0):
    """Eq. 29 as printed: dq = J_M^+ x_C + (I - J_M^+ J_M) I_M^+ (L0 - I_S w_b)."""
    n = ws.I_M.shape[1]
    Jp = np.linalg.pinv(ws.J_M)
    x_C = x_dot - ws.J_S @ w_b
    return Jp @ x_C + (np.eye(n) - Jp @ ws.J_M) @ np.linalg.pinv(ws.I_M) @ (L0 - ws.I_S @ w_b)


@pytest.mark.parametrize("inverse", ["pinv", "svf"])
@pytest.mark.parametrize("name,robot", ROBOTS, ids=ROBOT_IDS)
def test_swapped_form_meets_the_end_effector_task(name, robot, inverse):
    """notes E11/18: the consistent swapped form has zero true end-effector velocity error;
    the printed eq. 29 does not."""
    rng = np.random.default_rng(400)
    p = PlannerParams(inverse=inverse)
    for ws in regular_workspaces(robot, 4, 5):
        w_b, x_dot, L0 = commands(ws, rng)
        r = step("tprns_swapped", robot.n, ws, w_b, x_dot, L0, p)
        err = true_ee_error(ws, x_dot, L0, r.R1, r.R2)
        scale = velocity_scale(ws, w_b, x_dot, r.dq)
        tol = 1e-9 if inverse == "pinv" else 1e-5
        assert np.linalg.norm(err) <= tol * scale
        # and the base task is what gave way: R1 is not small
        assert np.linalg.norm(r.R1) > 1e-3 * momentum_scale(ws, w_b, L0, r.dq)
        # the same from first principles: the base twist momentum conservation gives
        dq29 = printed_eq29(ws, w_b, x_dot, L0)
        for dq, ok in ((r.dq, True), (dq29, False)):
            w_act = ws.I_S_inv @ (L0 - ws.I_M @ dq)
            v_ee = ws.J_S @ w_act + ws.J_M @ dq
            miss = np.linalg.norm(x_dot - v_ee)
            if ok:
                assert miss <= tol * scale
            else:
                assert miss > 1e-2 * np.linalg.norm(x_dot), "eq. 29 should miss the task"


def test_swapped_form_against_the_simulated_base_motion():
    """With L0 = 0, put the robot in the zero-momentum state for the swapped form's dq and
    read the end-effector velocity from Pinocchio's kinematics: it equals x_dot."""
    robot = ROBOTS[0][1]
    rng = np.random.default_rng(401)
    ws = robot.workspace()
    s = random_pose(robot, rng)
    ws.compute(s)
    w_b, x_dot, _ = commands(ws, rng, L0=False)
    r = step("tprns_swapped", robot.n, ws, w_b, x_dot, None, PINV)
    s.dq[:] = r.dq
    ws.zero_momentum_state(s)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.pin_q(s), robot.pin_v(s))
    pin.updateFramePlacements(robot.model, data)
    v = pin.getFrameVelocity(robot.model, data, robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
    np.testing.assert_allclose(v.linear, x_dot, atol=1e-10)


# --------------------------------------------------------------------------- EJ = RNS = CTP


def _compatible_workspaces():
    out = []
    for i, (_, robot) in enumerate(ROBOTS):
        # CTP's damping is off when the smallest singular value of J_M P exceeds ctp_epsilon
        # times the largest of J_M
        for ws in regular_workspaces(robot, 50 + i, 3, min_sv_JMP=1.2 * PINV.ctp_epsilon):
            out.append((robot.n, ws))
    return out


@pytest.fixture(scope="module")
def compatible():
    return _compatible_workspaces()


def test_ej_rns_ctp_are_classical_priority_for_compatible_tasks(compatible):
    """notes E12: with exact inverses and compatible tasks (n = 7 > 6) EJ (eq. 18), RNS
    (eq. 12) and CTP all give the minimum-norm solution of [I_M; J_M] dq = [b; x_C]."""
    rng = np.random.default_rng(500)
    for n, ws in compatible:
        w_b, x_dot, L0 = commands(ws, rng)
        b = L0 - ws.I_S @ w_b
        x_C = x_dot - ws.J_S @ w_b
        ref = np.linalg.pinv(np.vstack([ws.I_M, ws.J_M])) @ np.concatenate([b, x_C])
        for alg in ("rns", "ej", "ctp"):
            r = step(alg, n, ws, w_b, x_dot, L0, PINV)
            np.testing.assert_allclose(r.dq, ref, rtol=0, atol=1e-9 * np.linalg.norm(ref),
                                       err_msg=alg)
            assert np.linalg.norm(r.R1) <= 1e-9 * momentum_scale(ws, w_b, L0, r.dq), alg
            assert np.linalg.norm(r.R2) <= 1e-9 * velocity_scale(ws, w_b, x_dot, r.dq), alg
            assert r.singularity == 0


def test_ej_weights_do_not_change_the_exact_solution(compatible):
    """notes E8: with full row rank and 3 + m < n, lambda_b and lambda_x do not matter."""
    rng = np.random.default_rng(600)
    for n, ws in compatible:
        w_b, x_dot, L0 = commands(ws, rng)
        ref = step("ej", n, ws, w_b, x_dot, L0, PINV).dq
        for lb, lx in ((5.0, 0.2), (0.01, 30.0)):
            p = PlannerParams(inverse="pinv", lambda_b=lb, lambda_x=lx)
            dq = step("ej", n, ws, w_b, x_dot, L0, p).dq
            np.testing.assert_allclose(dq, ref, rtol=0, atol=1e-9 * np.linalg.norm(ref))
        # ... whereas under heavy filtering they do (the error spreads, notes E8)
        a = step("ej", n, ws, w_b, x_dot, L0, PlannerParams(sigma0=1e-1)).dq
        b = step("ej", n, ws, w_b, x_dot, L0, PlannerParams(sigma0=1e-1, lambda_x=30.0)).dq
        assert np.linalg.norm(a - b) > 1e-6 * np.linalg.norm(a)


# --------------------------------------------------------------------------- TP-RNS's R2


@pytest.mark.parametrize("name,robot", ROBOTS, ids=ROBOT_IDS)
def test_tprns_end_effector_residual_in_closed_form(name, robot):
    """Eq. 28 with exact inverses: R2 = (I - J_M P J_M^+) x_C - J_M I_M^+ b (notes E12),
    nonzero in general, zero when both tasks are at rest."""
    rng = np.random.default_rng(700)
    n = robot.n
    for ws in regular_workspaces(robot, 7, 5):
        w_b, x_dot, L0 = commands(ws, rng)
        r = step("tprns", n, ws, w_b, x_dot, L0, PINV)
        Ip = np.linalg.pinv(ws.I_M)
        Jp = np.linalg.pinv(ws.J_M)
        P = np.eye(n) - Ip @ ws.I_M
        b = L0 - ws.I_S @ w_b
        x_C = x_dot - ws.J_S @ w_b
        expected = (np.eye(3) - ws.J_M @ P @ Jp) @ x_C - ws.J_M @ Ip @ b
        scale = velocity_scale(ws, w_b, x_dot, r.dq)
        np.testing.assert_allclose(r.R2, expected, rtol=0, atol=1e-10 * scale)
        assert np.linalg.norm(r.R2) > 1e-2 * np.linalg.norm(x_dot)
        # RNS on the same step meets the end-effector task: the residual is TP-RNS's own
        assert np.linalg.norm(step("rns", n, ws, w_b, x_dot, L0, PINV).R2) <= 1e-9 * scale
        z = step("tprns", n, ws, np.zeros(3), np.zeros(3), np.zeros(3), PINV)
        assert np.all(z.dq == 0) and np.all(z.R2 == 0) and np.all(z.R1 == 0)


def fake_workspace(rng: np.random.Generator, n: int, I_M: np.ndarray, J_M: np.ndarray):
    """A Workspace-like object with hand-built matrices (SI sizes of a ~100 kg base robot)."""
    R = random_rotation(rng)
    I_S = R @ np.diag(rng.uniform(50.0, 150.0, size=3)) @ R.T
    J_S = -skew(rng.normal(size=3))
    I_S_inv = np.linalg.inv(I_S)
    return SimpleNamespace(I_S=I_S, I_S_inv=I_S_inv, I_M=I_M, J_S=J_S, J_M=J_M,
                           J_G=J_M - J_S @ I_S_inv @ I_M)


def matrix_with(rng, singular_values, n, row_space=None):
    """3 x n matrix with given singular values; right singular vectors in ``row_space``
    (an orthonormal n x k basis) if given."""
    U = random_rotation(rng)
    if row_space is None:
        V = np.linalg.qr(rng.normal(size=(n, 3)))[0]
    else:
        V = row_space @ np.linalg.qr(rng.normal(size=(row_space.shape[1], 3)))[0]
    return U @ np.diag(singular_values) @ V.T


def test_tprns_equals_rns_when_J_M_I_M_pinv_vanishes():
    """notes E12: TP-RNS's residual J_M I_M^+ b vanishes iff J_M I_M^+ = 0 (rows of J_M
    orthogonal to those of I_M); then TP-RNS = RNS and both tasks are exact."""
    rng = np.random.default_rng(800)
    n = 7
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    I_M = matrix_with(rng, [60.0, 30.0, 10.0], n, Q[:, :3])
    J_M = matrix_with(rng, [1.0, 0.6, 0.3], n, Q[:, 3:])
    ws = fake_workspace(rng, n, I_M, J_M)
    assert np.abs(J_M @ np.linalg.pinv(I_M)).max() < 1e-14
    w_b, x_dot, L0 = commands(ws, rng)
    t = step("tprns", n, ws, w_b, x_dot, L0, PINV)
    r = step("rns", n, ws, w_b, x_dot, L0, PINV)
    np.testing.assert_allclose(t.dq, r.dq, rtol=0, atol=1e-12 * np.linalg.norm(r.dq))
    assert np.linalg.norm(t.R2) <= 1e-12 * velocity_scale(ws, w_b, x_dot, t.dq)
    assert np.linalg.norm(t.R1) <= 1e-12 * momentum_scale(ws, w_b, L0, t.dq)
    # a generic J_M: they differ
    J2 = matrix_with(rng, [1.0, 0.6, 0.3], n)
    ws2 = fake_workspace(rng, n, I_M, J2)
    t2 = step("tprns", n, ws2, w_b, x_dot, L0, PINV)
    r2 = step("rns", n, ws2, w_b, x_dot, L0, PINV)
    assert np.linalg.norm(t2.dq - r2.dq) > 1e-3 * np.linalg.norm(r2.dq)


# --------------------------------------------------------------------------- reactionless


@pytest.mark.parametrize("alg", ["tprns", "ej", "rns", "ctp"])
@pytest.mark.parametrize("name,robot", ROBOTS, ids=ROBOT_IDS)
def test_reactionless_leaves_the_base_at_rest(name, robot, alg):
    """Eqs. 20 and 30: with reactionless planners I_M dq = 0 (w_b is ignored) for a moving
    end effector, so a robot at rest keeps its base at rest."""
    rng = np.random.default_rng(900)
    for ws in regular_workspaces(robot, 9, 4):
        w_b, x_dot, _ = commands(ws, rng)
        r = step(alg, robot.n, ws, w_b, x_dot, None, PlannerParams(), reactionless=True)
        assert np.linalg.norm(r.dq) > 0
        assert np.linalg.norm(ws.I_M @ r.dq) <= 1e-6 * np.linalg.norm(ws.I_M, 2) * np.linalg.norm(
            r.dq)
        # the residual is taken with w_b = 0 (and L0 = 0)
        np.testing.assert_allclose(r.R1, ws.I_M @ r.dq, rtol=0,
                                   atol=1e-14 * np.linalg.norm(ws.I_M, 2) * np.linalg.norm(r.dq))
        # the non-reactionless planner, given the same w_b, does turn the base
        if alg != "ej":
            nr = step(alg, robot.n, ws, w_b, x_dot, None, PINV)
            assert np.linalg.norm(ws.I_M @ nr.dq) > 1e-3 * np.linalg.norm(ws.I_S @ w_b)
        pr = step(alg, robot.n, ws, w_b, x_dot, None, PINV, reactionless=True)
        assert np.linalg.norm(ws.I_M @ pr.dq) <= 1e-12 * np.linalg.norm(ws.I_M, 2) * (
            np.linalg.norm(pr.dq))


# --------------------------------------------------------------------------- singularity flags


def singular_cases(rng: np.random.Generator, n: int = 7):
    """(label, expected flag, workspace): regular, dynamic (I_M or J_M rank 2), algorithmic
    (both full rank but a direction of J_M's row space inside I_M's)."""
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    I_full = matrix_with(rng, [60.0, 30.0, 10.0], n, Q[:, :3])
    # J_M's row space shares Q[:, 0] with I_M's, the rest outside: rank([I_M; J_M]) = 5
    J_alg = matrix_with(rng, [1.0, 0.6, 0.3], n, Q[:, [0, 3, 4]])
    return [
        ("regular", 0, fake_workspace(rng, n, I_full, matrix_with(rng, [1.0, 0.6, 0.3], n))),
        ("I_M rank 2", 1, fake_workspace(rng, n, matrix_with(rng, [60.0, 30.0, 0.0], n),
                                         matrix_with(rng, [1.0, 0.6, 0.3], n))),
        ("J_M rank 2", 1, fake_workspace(rng, n, I_full, matrix_with(rng, [1.0, 0.6, 0.0], n))),
        ("algorithmic", 2, fake_workspace(rng, n, I_full, J_alg)),
    ]


@pytest.mark.parametrize("alg", ALGORITHMS)
def test_singularity_flags(alg):
    """notes E7: dynamic = rank(I_M) < 3 or rank(J_M) < 3; algorithmic = rank(J_M P) < 3 with
    both full rank, i.e. rank([I_M; J_M]) < 6."""
    rng = np.random.default_rng(1000)
    for label, flag, ws in singular_cases(rng):
        assert np.linalg.matrix_rank(np.vstack([ws.I_M, ws.J_M]), tol=1e-9) == (
            6 if flag == 0 else 5)
        w_b, x_dot, L0 = commands(ws, rng)
        r = step(alg, 7, ws, w_b, x_dot, L0, PlannerParams())
        assert r.singularity == flag, label
        sJP = np.linalg.svd(ws.J_M @ (np.eye(7) - np.linalg.pinv(ws.I_M) @ ws.I_M),
                            compute_uv=False)
        np.testing.assert_allclose(r.sv_J_M_P, sJP, atol=1e-12)
        np.testing.assert_allclose(r.sv_I_M, np.linalg.svd(ws.I_M, compute_uv=False),
                                   atol=1e-12)


@pytest.mark.parametrize("alg", ALGORITHMS)
def test_svf_keeps_rates_bounded_at_singularities(alg):
    """SVF never truncates and bounds every gain by 1/sigma0 (notes E13): the rates stay
    finite and below (|b| + |x_C|) / sigma0 up to the planner's constant at every case."""
    rng = np.random.default_rng(1100)
    for sigma0 in (5e-7, 1e-3):
        p = PlannerParams(sigma0=sigma0)
        for label, _, ws in singular_cases(rng):
            w_b, x_dot, L0 = commands(ws, rng)
            r = step(alg, 7, ws, w_b, x_dot, L0, p)
            assert np.all(np.isfinite(r.dq)), label
            b = np.linalg.norm(L0 - ws.I_S @ w_b)
            x_C = np.linalg.norm(x_dot - ws.J_S @ w_b)
            bound = 4.0 * (b + x_C + np.linalg.norm(ws.I_S_inv @ L0)) / sigma0
            if alg == "ctp":  # plus the damped correction, gain <= 1 / (2 lambda)
                bound += (x_C + np.linalg.norm(ws.J_M, 2) * bound) / (2 * p.ctp_lambda_max)
            assert np.linalg.norm(r.dq) <= bound, label
    # and at a dynamic singularity of I_M the filter does engage
    _, _, ws = singular_cases(rng)[1]
    w_b, x_dot, L0 = commands(ws, rng)
    assert step(alg, 7, ws, w_b, x_dot, L0, PlannerParams()).engaged


def test_flag_names_and_regular_runs():
    assert set(PLANNERS) == set(ALGORITHMS) | {"optimal"}  # the global one: test_optimal.py
    assert {"rns", "ej", "tprns", "tprns_swapped", "ctp"} <= set(ALGORITHMS)
    robot = ROBOTS[0][1]
    ws = robot.workspace()
    ws.compute(robot.state())
    res = make_planner("tprns", robot.n).step(ws, np.zeros(3), np.array([0.01, 0.0, 0.0]))
    assert res.singularity == 0 and res.singularity_name == "none"


# --------------------------------------------------------------------------- random robots

RANDOM_ROBOTS = [(0, 7), (1, 7), (2, 7), (3, 7), (4, 9)]


@pytest.fixture(scope="module")
def random_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("random")
    runs = {}
    for seed, n in RANDOM_ROBOTS:
        scenario = load_scenario(write_random_scenario(out, seed, n))
        robot = scenario.build_robot()
        for alg in ALGORITHMS:
            res = plan_scenario(scenario, out / f"r{seed}-{alg}.csv", algorithm=alg, robot=robot)
            runs[seed, alg] = (robot, res, read_run_log(res.csv_path))
    return runs


@pytest.mark.parametrize("alg", ALGORITHMS)
@pytest.mark.parametrize("seed,n", RANDOM_ROBOTS)
def test_random_robot_runs_conserve_momentum(random_runs, seed, n, alg):
    robot, res, log = random_runs[seed, alg]
    assert res.status in ("met", "missed"), res.reason
    assert robot.n == n and log.n == n
    assert len(log) == 201
    assert np.all(np.isfinite(log.data))
    assert float(np.max(np.abs(log.dq))) <= 2.0 * (1 + 1e-9)
    ws = robot.workspace()
    data = robot.model.createData()
    P_log = log.cols(["mom_P_x", "mom_P_y", "mom_P_z"])
    L_log = log.cols(["mom_L_x", "mom_L_y", "mom_L_z"])
    scales = np.zeros(len(log))
    for k in range(len(log)):
        s = robot.state(q=log.q[k], dq=log.dq[k], base_pos_world=log.base_pos[k],
                        base_quat_wxyz=log.base_quat[k], base_vel_world=log.base_vel[k],
                        base_omega_world=log.base_omega[k])
        ws.compute(s)
        # the arm's own momentum (base held): what the base motion must cancel
        scales[k] = (np.linalg.norm(ws.J_Tw @ s.dq) + np.linalg.norm(ws.I_M @ s.dq))
        # independent of the logged columns: Pinocchio's centroidal momentum
        h = pin.computeCentroidalMomentum(robot.model, data, robot.pin_q(s), robot.pin_v(s))
        if k % 20 == 0:
            ref = scales[k] + 1e-12
            assert np.linalg.norm(h.linear) <= 1e-9 * ref, k
            assert np.linalg.norm(h.angular) <= 1e-9 * ref, k
    assert scales.max() > 0
    ref = scales + 1e-12 * scales.max()
    assert np.all(np.linalg.norm(P_log, axis=1) <= 1e-9 * ref)
    assert np.all(np.linalg.norm(L_log, axis=1) <= 1e-9 * ref)
    if alg in ("tprns", "ctp", "rns"):
        assert res.summary["final_attitude_error_deg"] <= 0.05
