"""The global planner's timed tube and objectives (issue 20): Example 1 within 5 mm of the
paper's timed trajectory at every instant, and the objectives each minimise their own measure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from spacearm.config.scenario import load_scenario
from spacearm.errors import InputError
from spacearm.maths.trajectory import Trapezoid
from spacearm.runners.plan import plan_scenario

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "scenarios" / "paper-example1.toml"


def _plan(**planner):
    over = {"planner.algorithm": "optimal", **{f"planner.{k}": v for k, v in planner.items()}}
    sc = load_scenario(EX1, over)
    res = plan_scenario(sc, None, memory=True)
    return sc, res, res.log.log()


def _timed_deviation_mm(sc, log) -> float:
    """The logged end-effector's largest distance from ee(0) + s(t) D (m -> mm)."""
    tr = Trapezoid(sc.task.duration_s, sc.task.ramp_s)
    p0 = log.ee[0]
    D = np.array(sc.task.ee_displacement_m)
    ref = np.array([p0 + tr.s(t) * D for t in log.t])
    return float(np.max(np.linalg.norm(log.ee - ref, axis=1)) * 1e3)


@pytest.fixture(scope="module")
def smooth():
    return _plan()


def test_trajectory_tube_keeps_the_timed_reference(smooth):
    sc, res, log = _plan(ee_path="trajectory", ee_path_tolerance_mm=5.0)
    assert res.status == "met", res.reason
    assert _timed_deviation_mm(sc, log) <= 5.0 * 1.01  # the log's RK4 vs the plan's Magnus
    # the geometric plan is far from the timed path: the check would see a wrong tube
    sc0, _, log0 = smooth
    assert _timed_deviation_mm(sc0, log0) > 50.0


def test_objectives_minimise_their_own_measure(smooth):
    _, res_s, log_s = smooth
    _, res_j, log_j = _plan(objective="joint_travel")
    assert res_j.status == "met", res_j.reason

    def travel(log):
        return float(np.sum(np.trapezoid(log.dq**2, log.t, axis=0)))

    assert travel(log_j) <= travel(log_s) * (1 + 1e-3)
    _, res_b, log_b = _plan(objective="base_rate")
    assert res_b.status == "met", res_b.reason

    def base_rate(log):
        return float(np.trapezoid(np.sum(log.data[:, 11:14] ** 2, axis=1), log.t))

    assert base_rate(log_b) <= base_rate(log_s) * (1 + 1e-3)


def test_bad_modes_stop_at_the_edge(tmp_path):
    with pytest.raises(InputError, match=r"planner.ee_path: \"trajectory\" needs "
                                         r"planner.ee_path_tolerance_mm"):
        load_scenario(EX1, {"planner.ee_path": "trajectory"})
    with pytest.raises(InputError, match=r"planner.objective: unknown objective 'fast'"):
        load_scenario(EX1, {"planner.objective": "fast"})


def _minimum_time(tmp_path, **over):
    sc = load_scenario(EX1, {"planner.algorithm": "optimal", "planner.objective": "time",
                             **over})
    res = plan_scenario(sc, tmp_path / "run.csv")
    side = json.loads((tmp_path / "run.json").read_text())
    return sc, res, side, np.loadtxt(tmp_path / "run.csv", delimiter=",", comments="#",
                                     skiprows=1, usecols=0)


def test_minimum_time_under_the_rate_limits_alone(tmp_path):
    """Example 1 in the shortest duration its 2 rad/s joint rates allow (torques unlimited):
    at most 0.3 s (issue 20), the run lasting the solved duration in whole control cycles."""
    sc, res, side, t = _minimum_time(tmp_path, **{"servo.torque_limit_Nm": 1e10})
    assert res.status == "met", res.reason
    opt = side["optimal"]
    T, T_min = opt["duration_s"], opt["minimum_duration_s"]
    assert T <= 0.3
    assert T_min <= T < T_min + sc.planner.dt_s + 1e-9
    assert side["scenario"]["task"]["duration_s"] == pytest.approx(T)
    assert t[-1] == pytest.approx(T)  # the run used it: its log ends there
    assert opt["peak_rate_over_limit"] >= 0.98  # no slack left: a rate limit binds
    assert opt["peak_rate_over_limit"] <= 1.0


def test_minimum_time_under_the_urdf_torque_limits(tmp_path):
    """With the URDF's efforts (200 N m, of which the plan keeps 0.8) the minimum is longer:
    the torque or the rate limit binds at it, and neither is exceeded."""
    sc, res, side, t = _minimum_time(tmp_path)
    assert res.status == "met", res.reason
    opt = side["optimal"]
    assert 0.3 < opt["duration_s"] < sc.task.duration_s
    assert t[-1] == pytest.approx(opt["duration_s"])
    assert opt["peak_torque_over_limit"] <= 1.0 and opt["peak_rate_over_limit"] <= 1.0
    assert max(opt["peak_torque_over_limit"], opt["peak_rate_over_limit"]) >= 0.95


def test_rt_flies_the_solved_duration_from_a_warm_start(tmp_path):
    """rt (lock-step) with objective "time" (the URDF torques: the 0.28 s of the rates alone
    asks for accelerations the servo cannot follow) and --warm-start: the supervisor and the
    central task solve the same path, the run lasts its duration and is met as the plan is."""
    import subprocess
    import sys

    scen = tmp_path / "fast.toml"
    scen.write_text(EX1.read_text(encoding="utf-8").replace(
        'algorithm = "tprns"', 'algorithm = "optimal"\nobjective = "time"'), encoding="utf-8")
    plan = tmp_path / "plan.csv"
    r = subprocess.run([sys.executable, "-m", "spacearm", "plan", str(scen), "--out",
                        str(plan)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    T = json.loads(plan.with_suffix(".json").read_text())["optimal"]["duration_s"]
    warm = str(plan.with_suffix(".json"))
    logs = {}
    for name, cmd in (("rt", ["rt", str(scen), "--lockstep"]),
                      ("dynamic", ["simulate", str(scen), "--dynamic"])):
        out = tmp_path / f"{name}.csv"
        r = subprocess.run([sys.executable, "-m", "spacearm", *cmd, "--warm-start", warm,
                            "--out", str(out)], capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stdout + r.stderr
        side = json.loads(out.with_suffix(".json").read_text())
        assert side["status"] == "met"
        T_run = side["optimal"]["duration_s"]
        assert T_run <= T + 1e-9  # from the plan's path: as short or shorter
        logs[name] = np.loadtxt(out, delimiter=",", comments="#", skiprows=1)
        assert logs[name][-1, 0] == pytest.approx(T_run)  # the run lasted it
    # the central task's solve is the supervisor's: rt --lockstep equals simulate --dynamic
    assert logs["rt"].shape == logs["dynamic"].shape
    assert np.allclose(logs["rt"], logs["dynamic"], rtol=0, atol=1e-9)
    bad = subprocess.run([sys.executable, "-m", "spacearm", "rt", str(EX1), "--lockstep",
                          "--warm-start", str(plan.with_suffix(".json"))],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "--warm-start: only for the global planner" in bad.stderr


def test_a_re_plan_keeps_the_task_solve_s_constraints():
    """A re-plan (issue 22) of a run whose solve keeps issue 20's constraints keeps them: the
    timed tube around the task's own reference on the run's clock, the collision model, the
    torque limits and the conditioning bound of the task's start. Asked at t = 3 s from the
    path's own state (a nominal run's measurement), it is applied and its path stays within
    the tube of the task's timed reference."""
    from spacearm.planners.optimal.replan import APPLIED
    from spacearm.runners.plan import attach_optimal, build_controller
    from spacearm.runners.tasks import make_replanner

    sc = load_scenario(EX1, {"planner.algorithm": "optimal", "planner.ee_path": "trajectory",
                             "planner.ee_path_tolerance_mm": 5.0,
                             "planner.replan_period_s": 1.0})
    robot = sc.build_robot()
    ctrl = build_controller(sc, robot, drift_feedback=True)
    attach_optimal(ctrl, sc, robot)
    assert ctrl.planner.solution.success, ctrl.planner.solution.reason
    ctrl.reset(sc.initial_state(robot))
    rp = make_replanner(ctrl, sc)
    first, traj = ctrl.planner.problem, ctrl.planner.trajectory
    t = 3.0
    r = rp.request(t, traj.attitude(t), ctrl.ws.r_com_world.copy(), traj.q(t))
    pr = r.problem
    assert pr.t0 == pytest.approx(t + rp.policy.window_s) and pr.profile is not None
    # the task's constraints, as its own solve kept them
    assert pr.clear is not None and len(pr.clear.margins) == len(first.clear.margins)
    assert np.array_equal(pr.tau_lim, first.tau_lim)
    assert pr.sigma_thr == first.sigma_thr
    # the tube's reference: the task's timed reference from the re-plan's start on
    s = np.linspace(0.0, 1.0, 21)
    task_s = (pr.t0 + s * pr.T) / first.T
    np.testing.assert_allclose(pr.reference_point(s), first.reference_point(task_s),
                               atol=1e-12)
    assert r.code == APPLIED, r.solution.reason
    new = r.trajectory
    ts = np.linspace(pr.t0, first.T, 50)
    dev = [np.linalg.norm(new.position(tt) - first.reference_point([tt / first.T])[0])
           for tt in ts]
    assert max(dev) <= 5e-3 * 1.01
