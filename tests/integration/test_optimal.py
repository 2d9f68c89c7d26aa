"""The global planner (algorithm "optimal"): both tasks met, checked by an independent engine.

The logged joint path of each run is integrated again in MuJoCo (free joint, zero gravity):
the base velocity at every stage from MuJoCo's own mass matrix under zero momentum, the pose
by RK4 on MuJoCo's Lie-group position integration. The final base attitude and end-effector
point of that integration must be within the scenario's tolerances of the targets.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from helpers.mjharness import mujoco_model_from_urdf
from helpers.robotgen import random_robot_urdf, random_scenario

from spacearm.cli import main
from spacearm.config.scenario import load_scenario
from spacearm.maths.attitude import attitude_error, quat_from_euler_zyx
from spacearm.model.robot import SpaceRobot
from spacearm.planners.optimal import OptimalOptions, OptimalProblem, solve_optimal
from spacearm.planners.optimal.basis import PathBasis
from spacearm.planners.optimal.zero_momentum import ZeroMomentumPath, so3_log
from spacearm.runners.dynamic import simulate_dynamic
from spacearm.runners.kinematic import rk4_zero_momentum
from spacearm.runners.plan import plan_scenario
from spacearm.telemetry.runlog import read_run_log

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
EXAMPLES = ("paper-example1", "paper-example2")
ATT_TOL_DEG, EE_TOL_MM = 0.01, 0.1


# ------------------------------------------------------------------------------ MuJoCo


def mujoco_replay(log, ee_body: str, scale: float = 1.0):
    """Integrate the logged joint path (times ``scale``, about q0) in MuJoCo from rest at the
    origin; returns (final base quaternion wxyz, final and initial end-effector points)."""
    urdf = Path(log.path).with_suffix(".json").parent / log.meta["robot_urdf"]
    model = mujoco_model_from_urdf(urdf.read_text(encoding="utf-8"))
    data = mujoco.MjData(model)
    n = log.n
    q = log.q[0] + scale * (log.q - log.q[0])
    dq = scale * log.dq
    t = log.t
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ee_body)
    M = np.zeros((model.nv, model.nv))

    def base_vel(qpos, qj, dqj):
        data.qpos[:] = qpos
        data.qpos[7:] = qj
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, M)
        v = np.zeros(model.nv)
        v[6:] = dqj
        v[:6] = -np.linalg.solve(M[:6, :6], M[:6, 6:] @ dqj)  # zero total momentum
        return v

    def stage(qpos, v, h):
        out = qpos.copy()
        mujoco.mj_integratePos(model, out, v, h)
        return out

    qpos = np.zeros(model.nq)
    qpos[3] = 1.0
    qpos[7:] = q[0]
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    p0 = data.xpos[bid].copy()
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        qm, dqm = 0.5 * (q[k] + q[k + 1]), 0.5 * (dq[k] + dq[k + 1])
        k1 = base_vel(qpos, q[k], dq[k])
        k2 = base_vel(stage(qpos, k1, 0.5 * h), qm, dqm)
        k3 = base_vel(stage(qpos, k2, 0.5 * h), qm, dqm)
        k4 = base_vel(stage(qpos, k3, h), q[k + 1], dq[k + 1])
        v = (k1 + 2 * k2 + 2 * k3 + k4) / 6.0
        v[6:] = 0.0
        qpos = stage(qpos, v, h)
        qpos[7 : 7 + n] = q[k + 1]
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return qpos[3:7].copy(), data.xpos[bid].copy(), p0


def target_misses(scenario, log, ee_body, scale=1.0):
    quat, p, p0 = mujoco_replay(log, ee_body, scale)
    task = scenario.task
    _, ang = attitude_error(quat_from_euler_zyx(*task.base_attitude_target_rad), quat)
    ee = np.linalg.norm(p - (p0 + np.array(task.ee_displacement_m)))
    return math.degrees(float(ang)), float(ee) * 1e3


# ------------------------------------------------------------------------------ runs


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    out = tmp_path_factory.mktemp("optimal")
    runs = {}
    for case in EXAMPLES:
        for tube in (None, 5.0):
            ov = {"planner.algorithm": "optimal"}
            if tube is not None:
                ov["planner.ee_path_tolerance_mm"] = tube
            scen = load_scenario(SCENARIOS / f"{case}.toml", overrides=ov)
            res = plan_scenario(scen, out / f"{case}-{tube}.csv")
            runs[case, tube] = (scen, res, read_run_log(res.csv_path))
    return runs


def segment_distance_mm(log, p0, p1):
    ee = log.cols(["ee_x", "ee_y", "ee_z"])
    d = p1 - p0
    u = np.clip((ee - p0) @ d / (d @ d), 0.0, 1.0)
    return float(np.max(np.linalg.norm(ee - p0 - u[:, None] * d, axis=1))) * 1e3


@pytest.mark.parametrize("tube", (None, 5.0))
@pytest.mark.parametrize("case", EXAMPLES)
def test_both_targets_met_in_mujoco(plans, case, tube):
    scen, res, log = plans[case, tube]
    assert res.status == "met", res.reason
    s = res.summary
    assert s["target_attitude_error_deg"] < ATT_TOL_DEG
    assert s["target_ee_error_mm"] < EE_TOL_MM
    att, ee = target_misses(scen, log, "tcp")
    assert att < ATT_TOL_DEG, att
    assert ee < EE_TOL_MM, ee


def test_the_mujoco_check_can_fail(plans):
    scen, _, log = plans["paper-example1", None]
    att, ee = target_misses(scen, log, "tcp", scale=0.98)
    assert att > ATT_TOL_DEG or ee > EE_TOL_MM


@pytest.mark.parametrize("case", EXAMPLES)
def test_path_stays_in_the_tube_and_limits(plans, case):
    scen, res, log = plans[case, 5.0]
    ee = log.cols(["ee_x", "ee_y", "ee_z"])
    p0 = ee[0]
    dist = segment_distance_mm(log, p0, p0 + np.array(scen.task.ee_displacement_m))
    assert dist <= 5.0 + 1e-6
    _, _, free = plans[case, None]
    free_dist = segment_distance_mm(free, p0, p0 + np.array(scen.task.ee_displacement_m))
    assert free_dist > 20.0  # unconstrained, the path leaves the line: the tube does work
    robot = scen.build_robot()
    for lg in (log, free):
        q, dq = lg.q, lg.dq
        assert np.all(np.abs(dq) <= np.array(scen.robot.joint_rate_limit_rad_s) + 1e-12)
        assert np.all(q >= np.array(robot.lower_limits)) and np.all(
            q <= np.array(robot.upper_limits))
        assert np.abs(dq[0]).max() < 1e-12 and np.abs(dq[-1]).max() < 1e-12  # at rest


def test_sidecar_records_the_solve(plans):
    _, res, _ = plans["paper-example1", 5.0]
    meta = json.loads(res.csv_path.with_suffix(".json").read_text())
    rec = meta["optimal"]
    assert "SLSQP" in rec["solver"] and rec["success"] is True
    assert rec["iterations"] > 0 and rec["solve_time_s"] > 0
    assert rec["zero_momentum_integrations"] > 0
    assert rec["final_attitude_error_deg"] < ATT_TOL_DEG
    assert rec["final_ee_error_mm"] < EE_TOL_MM
    assert rec["attitude_tolerance_deg"] == pytest.approx(0.01)
    assert rec["ee_tolerance_mm"] == pytest.approx(0.1)
    assert rec["ee_path_tolerance_mm"] == pytest.approx(5.0)
    assert rec["max_path_deviation_mm"] <= 5.0


def test_references_are_the_optimised_trajectory(plans):
    """Open loop on its own path, the run follows its references to rounding."""
    _, res, log = plans["paper-example2", None]
    assert res.summary["max_attitude_error_deg"] < 1e-4
    assert res.summary["max_ee_error_mm"] < 1e-3
    ee_ref = log.cols(["ee_ref_x", "ee_ref_y", "ee_ref_z"])
    assert np.ptp(ee_ref[:, 1]) > 0.05  # moves (56 mm along y)


def test_dynamic_run_ends_within_bounds():
    scen = load_scenario(SCENARIOS / "paper-example1.toml",
                         overrides={"planner.algorithm": "optimal"})
    run = simulate_dynamic(scen, None)
    assert run.status == "met", run.reason
    assert run.summary["target_attitude_error_deg"] < 0.1
    assert run.summary["target_ee_error_mm"] < 2.0


# ------------------------------------------------------------------------------ random robots


@pytest.mark.parametrize("seed", (3, 4))
def test_random_7dof_robots(tmp_path, seed):
    scen = load_scenario(random_scenario(tmp_path, seed))
    res = plan_scenario(scen, tmp_path / "o.csv")
    assert res.status == "met", res.reason
    log = read_run_log(res.csv_path)
    att, ee = target_misses(scen, log, "ee_link")
    assert att < ATT_TOL_DEG and ee < EE_TOL_MM, (att, ee)
    assert np.all(np.abs(log.dq) <= np.array(scen.robot.joint_rate_limit_rad_s) + 1e-12)


# ------------------------------------------------------------------------------ failures


def _failing(tmp_path, name, body):
    path = tmp_path / f"{name}.toml"
    path.write_text(body, encoding="utf-8")
    out = tmp_path / f"{name}.csv"
    return path, out


FAR = """[robot]
builtin = "zhou2017"
q0_deg = [0, -90, 0, 0, 0, 0, 0]
[task]
duration_s = 4.0
ramp_s = 1.0
ee_displacement_mm = [3000.0, 0.0, 0.0]
base_attitude_deg = [1.0, 1.0, 0.0]
[planner]
algorithm = "optimal"
"""
SLEW = """[robot]
builtin = "zhou2017"
q0_deg = [0, -90, 0, 0, 0, 0, 0]
joint_rate_limit_rad_s = 0.05
[task]
duration_s = 4.0
ramp_s = 1.0
ee_displacement_mm = [0.0, 0.0, 0.0]
base_attitude_deg = [30.0, 0.0, 0.0]
[planner]
algorithm = "optimal"
"""


@pytest.mark.parametrize("name,body,words", [("far", FAR, "reach"),
                                             ("slew", SLEW, "rate limits")])
def test_unreachable_tasks_are_missed_with_the_reason_and_a_log(tmp_path, capsys, name, body,
                                                                words):
    """The best path is run and logged; the run misses its targets (exit 3) and the solver's
    reason (infeasible, or at its budget; why) is its note."""
    path, out = _failing(tmp_path, name, body)
    rc = main(["plan", str(path), "--out", str(out)])
    err = capsys.readouterr()
    assert rc == 3
    assert err.out.startswith(f"{name}: missed: ")
    assert ("note: optimal planner: no feasible path found" in err.out
            or "note: optimal planner: solver stopped at its budget" in err.out)
    assert words in err.out and "no path meets the task" not in err.out
    assert "Traceback" not in err.err
    log = read_run_log(out)
    assert len(log) == int(round(4.0 / 0.01)) + 1
    assert np.all(np.isfinite(log.data))
    assert log.meta["status"] == "missed"
    assert any("optimal planner" in n for n in log.meta["summary"]["notes"])
    assert log.meta["optimal"]["success"] is False


def test_bad_planner_keys_stop_at_the_edge(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(FAR.replace('algorithm = "optimal"',
                                'algorithm = "optimal"\nee_path_tolerance_mm = -1'))
    rc = main(["plan", str(path), "--out", str(tmp_path / "x.csv")])
    assert rc == 2
    assert "planner.ee_path_tolerance_mm" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


# ------------------------------------------------------------------------------ the maths


def test_paths_start_and_end_at_rest_without_acceleration():
    b = PathBasis(6)
    for order in (1, 2):
        assert np.abs(b.values([0.0, 1.0], order)).max() < 1e-12
    assert b.values([0.0, 1.0], 0)[:, 0].tolist() == [0.0, 1.0]


def test_attitude_integration_matches_the_kinematic_simulation():
    robot = SpaceRobot.builtin()
    basis = PathBasis(4)
    C = 0.3 * np.random.default_rng(3).standard_normal((basis.m, robot.n))
    zm = ZeroMomentumPath(robot, basis, np.array(robot.q0), 4.0, 40)
    phi = so3_log(zm.evaluate(C, derivs=False).R[-1])
    ws, st = robot.workspace(), robot.state()
    dt = 0.002
    for k in range(int(round(4.0 / dt))):
        rk4_zero_momentum(ws, st, zm.joint_path(C, [(k + 0.5) * dt / 4.0], 1)[0], dt)
    from spacearm.maths.attitude import quat_to_matrix

    ref = so3_log(quat_to_matrix(st.base_quat_wxyz))
    assert np.linalg.norm(phi) > 0.1
    assert np.linalg.norm(phi - ref) < 1e-6


def test_attitude_sensitivities_match_finite_differences():
    robot = SpaceRobot(random_robot_urdf(5, n_joints=7), source="random:5", ee_link="ee_link")
    basis = PathBasis(3)
    C = 0.2 * np.random.default_rng(1).standard_normal((basis.m, robot.n))
    zm = ZeroMomentumPath(robot, basis, np.zeros(robot.n), 3.0, 30)
    ev = zm.evaluate(C)
    R0 = ev.R[-1]
    c = C.ravel()
    eps = 1e-6
    FD = np.zeros_like(ev.dphi[-1])
    for i in range(c.size):
        dc = np.zeros_like(c)
        dc[i] = eps
        Rp = zm.evaluate((c + dc).reshape(C.shape), derivs=False).R[-1]
        Rm = zm.evaluate((c - dc).reshape(C.shape), derivs=False).R[-1]
        FD[:, i] = (so3_log(Rp @ R0.T) - so3_log(Rm @ R0.T)) / (2 * eps)
    scale = np.abs(FD).max()
    assert scale > 1e-3
    assert np.abs(ev.dphi[-1] - FD).max() < 1e-3 * scale


def test_reactionless_task_holds_the_attitude_along_the_path():
    robot = SpaceRobot.builtin()
    opts = OptimalOptions()
    pr = OptimalProblem(robot, robot.q0, (0.0, -0.05, -0.02), (1.0, 0.0, 0.0, 0.0), 10.0,
                        robot.velocity_limits, opts, reactionless=True)
    sol = solve_optimal(pr)
    assert sol.success, sol.reason
    assert sol.max_attitude_deviation_rad <= opts.attitude_tolerance_rad * 1.001
    assert sol.final_ee_error_m < opts.ee_tolerance_m


def test_paper_example3_reactionless_holds_the_attitude_all_along(tmp_path):
    scen = load_scenario(SCENARIOS / "paper-example3.toml",
                         overrides={"planner.algorithm": "optimal"})
    res = plan_scenario(scen, tmp_path / "e3.csv")
    assert res.status == "met", res.reason
    log = read_run_log(res.csv_path)
    quat = log.cols(["base_qw", "base_qx", "base_qy", "base_qz"])
    held = [math.degrees(attitude_error((1.0, 0.0, 0.0, 0.0), q)[1]) for q in quat]
    assert max(held) <= ATT_TOL_DEG
    att, ee = target_misses(scen, log, "tcp")
    assert att < ATT_TOL_DEG and ee < EE_TOL_MM, (att, ee)


def test_beyond_the_paper_figures_come_from_the_log(plans):
    from spacearm.experiments.beyond import format_markdown, log_metrics

    scen, res, log = plans["paper-example1", 5.0]
    m = log_metrics(res.csv_path, scen)
    assert m["final_attitude_error_deg"] == pytest.approx(
        res.summary["target_attitude_error_deg"], abs=1e-9)
    assert m["final_ee_error_mm"] == pytest.approx(res.summary["target_ee_error_mm"], abs=1e-6)
    assert m["max_line_distance_mm"] <= 5.0
    assert m["peak_joint_rate_rad_s"] == pytest.approx(float(np.abs(log.dq).max()))
    row = {"example": 1, "reading": "main", "algorithm": "optimal", "mode": "open loop",
           "status": res.status, "reason": "", "solve_time_s": 0.5, **m}
    md = format_markdown([row])
    assert "#### Example 1 (`main`)" in md and "**optimal**" in md
