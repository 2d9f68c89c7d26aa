"""Issue 17: every run says whether its task was met, the same way in every mode.

The shipped examples, real arms from example-robot-data (the Panda on its satellite, the
xArm7) and random robots, through the command line: the exit status and the result line
follow the outcome (met 0, missed 3, failed 1), `rt --lockstep` and `simulate --dynamic`
agree, the global planner is deterministic, a stopped clock fails the run.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.robotgen import random_scenario

from spacearm.config.scenario import load_scenario
from spacearm.planners.optimal import OptimalOptions, solve_task
from spacearm.telemetry.runlog import read_run_log

ROOT = Path(__file__).resolve().parents[2]
SC = ROOT / "scenarios"
SPACEARM = [sys.executable, "-m", "spacearm"]
EXIT = {"met": 0, "failed": 1, "missed": 3}
XARM = "package://example-robot-data/robots/xarm_description/urdf/xarm7.urdf"


def run(*args, timeout=600, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([*SPACEARM, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, **kw)


def outcome_of(csv: Path) -> tuple[str, dict]:
    meta = read_run_log(csv).meta
    return meta["status"], meta["summary"]


def check_consistent(status: str, s: dict) -> None:
    """The verdict agrees with the final errors from the targets and the limits."""
    acc = s["acceptance"]
    within = (s["target_attitude_error_deg"] <= acc["attitude_tolerance_deg"]
              and s["target_ee_error_mm"] <= acc["ee_tolerance_mm"])
    if status == "met":
        assert within and not s["limit_violations"], s
        assert s["peak_rate_over_velocity_limit"] <= 1.01
    if status == "missed":
        assert not within and not s["limit_violations"], s


def test_tprns_on_example_1_is_missed_not_success(tmp_path):
    out = tmp_path / "t.csv"
    r = run("plan", SC / "paper-example1.toml", "--algorithm", "tprns", "--out", out)
    assert r.returncode == 3, r.stdout + r.stderr
    line = r.stdout.strip()
    assert line.startswith("paper-example1: missed: end-effector 195.2 mm from its target "
                           "(tolerance 1 mm)"), line
    assert "from the targets: attitude 0.0000 deg (tolerance 0.05), end-effector 195.246" in line
    assert "from the references:" in line
    status, s = outcome_of(out)
    assert status == "missed" and s["status"] == "missed"
    check_consistent(status, s)


@pytest.mark.parametrize("example", ["paper-example1", "paper-example2"])
def test_optimal_meets_examples_1_and_2_in_every_mode(tmp_path, example):
    for mode in (["plan"], ["simulate", "--dynamic"], ["rt", "--lockstep"]):
        out = tmp_path / f"{mode[0]}.csv"
        r = run(*mode[:1], SC / f"{example}.toml", *mode[1:], "--algorithm", "optimal",
                "--out", out)
        assert r.returncode == 0, (mode, r.stdout + r.stderr)
        status, s = outcome_of(out)
        assert status == "met"
        check_consistent(status, s)
        assert s["target_ee_error_mm"] < 1.0 and s["target_attitude_error_deg"] < 0.05


XARM_TOML = f"""[robot]
urdf = "{XARM}"
q0_deg = [0, -30, 0, 60, 0, 90, 0]

[task]
duration_s = 10.0
ramp_s = 2.0
ee_displacement_mm = [40.0, 30.0, -30.0]
reactionless = true

[planner]
algorithm = "rns"
"""


def test_xarm7_rates_beyond_their_urdf_limit_fail_the_run(tmp_path):
    """RNS on the xArm7's reactionless task: the planned rates flip at its singularity, the
    measured rates pass the URDF's 3.14 rad/s (the issue's 7.43 rad/s case); it used to end
    with exit 0. Now it fails, naming the joint, the time and the rate, and says that the
    chatter comes from the planned rates, not from servo gains the user never set."""
    p = tmp_path / "xarm.toml"
    p.write_text(XARM_TOML)
    out = tmp_path / "x.csv"
    r = run("simulate", p, "--dynamic", "--out", out)
    assert r.returncode == 1, r.stdout + r.stderr
    status, s = outcome_of(out)
    assert status == "failed"
    reason = s["reason"]
    assert "beyond its URDF velocity limit 3.14 rad/s" in reason and "t=" in reason
    assert "the planned joint rates flip (the rns planner" in reason
    assert "remove servo.kp/kd" not in reason
    assert s["peak_rate_over_velocity_limit"] > 2.0
    assert s["limit_violations"][0]["kind"] == "velocity"


def test_a_met_plan_at_a_joint_limit_does_not_fail_for_rounding(tmp_path):
    """The Panda on its satellite, (3, 3, 0) deg slew, global planner: it used to end 9.3e-15
    rad beyond panda_joint2's lower limit and fail; the planner keeps a margin now and the
    position check has a tolerance."""
    text = (SC / "panda-on-satellite.toml").read_text()
    p = tmp_path / "panda-slew.toml"
    text = re.sub(r"base_attitude_deg = \[[^\]]*\]", "base_attitude_deg = [3.0, 3.0, 0.0]", text)
    text = text.replace(f'urdf = "{"panda-on-satellite.urdf"}"',
                        f'urdf = "{(SC / "panda-on-satellite.urdf").as_posix()}"')
    p.write_text(text)
    out = tmp_path / "p.csv"
    r = run("plan", p, "--algorithm", "optimal", "--out", out)
    status, s = outcome_of(out)
    assert r.returncode == EXIT[status], r.stdout
    assert status == "met", r.stdout
    lg = read_run_log(out)
    lo = np.array(lg.meta["robot"]["lower_limits_rad"])
    hi = np.array(lg.meta["robot"]["upper_limits_rad"])
    assert np.all(lg.q >= lo) and np.all(lg.q <= hi)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_random_robots_never_exit_0_off_target(tmp_path, seed):
    p = random_scenario(tmp_path, seed, name=f"r{seed}", ee_displacement_mm=(60.0, -40.0, 30.0),
                        base_attitude_deg=(2.0, -1.0, 1.0), algorithm="tprns")
    seen = set()
    for alg in ("tprns", "ctp", "rns"):
        for mode in (["plan"], ["simulate", "--dynamic"]):
            out = tmp_path / f"{alg}-{mode[0]}.csv"
            r = run(*mode, p, "--algorithm", alg, "--out", out)
            status, s = outcome_of(out)
            assert r.returncode == EXIT[status], (alg, mode, r.stdout)
            check_consistent(status, s)
            assert r.stdout.startswith(f"r{seed}: {status}")
            seen.add(status)
    assert seen - {"met"}  # these tasks are hard for the local planners


def _opts(**kw) -> OptimalOptions:
    return OptimalOptions(attitude_tolerance_rad=math.radians(0.01), ee_tolerance_m=1e-4,
                          **kw)


def _solve(robot, scen, **kw):
    t = scen.task
    return solve_task(robot, ee_displacement_m=t.ee_displacement_m,
                      base_attitude_rad=t.base_attitude_rad, reactionless=t.reactionless,
                      duration_s=t.duration_s, rate_limit=scen.robot.joint_rate_limit_rad_s,
                      options=_opts(**kw), step_s=0.005)[1]


def test_the_global_planner_is_deterministic_under_load():
    scen = load_scenario(SC / "paper-example2.toml")
    robot = scen.build_robot()
    quiet = _solve(robot, scen)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(3)]
    try:
        loaded = _solve(robot, scen)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert quiet.success and loaded.success
    assert np.array_equal(quiet.C, loaded.C)  # bit for bit: no wall clock in the answer
    assert quiet.iterations == loaded.iterations and quiet.stopped_by == loaded.stopped_by


def test_the_global_planners_reasons_tell_budget_from_infeasible():
    scen = load_scenario(SC / "paper-example1.toml")
    robot = scen.build_robot()
    short = _solve(robot, scen, max_iterations=2, max_rounds=1)
    assert not short.success and short.stopped_by == "iteration budget"
    assert short.reason.startswith("solver stopped at its budget (2 iterations per round")
    assert "best path:" in short.reason and "no feasible path" not in short.reason
    guard = _solve(robot, scen, time_limit_s=1e-9)
    assert guard.stopped_by == "time limit" and guard.reason.startswith("wall-clock guard")
    far = load_scenario(SC / "paper-example1.toml",
                        overrides={"task.ee_displacement_mm": [5000.0, 0.0, 0.0]})
    bad = _solve(robot, far)
    assert not bad.success and bad.stopped_by in ("infeasible", "iteration budget")
    assert "beyond the arm's reach" in bad.reason


def test_a_missed_global_plan_is_a_note_the_run_is_judged_by_its_state(tmp_path):
    p = tmp_path / "e1.toml"
    p.write_text((SC / "paper-example1.toml").read_text().replace(
        'algorithm = "tprns"', 'algorithm = "optimal"\nmax_iterations = 2\nmax_rounds = 1'))
    out = tmp_path / "o.csv"
    r = run("plan", p, "--out", out)
    status, s = outcome_of(out)
    assert r.returncode == EXIT[status]
    assert status == "missed"  # two iterations do not get there
    assert any(n.startswith("optimal planner: solver stopped at its budget")
               for n in s["notes"])
    assert "note: optimal planner: solver stopped at its budget" in r.stdout


CASES = [("paper-example1", "tprns"), ("paper-example1", "rns"), ("paper-example1", "optimal"),
         ("paper-example3", "rns"), ("panda-on-satellite", None),
         ("panda-on-satellite-reactionless", None)]


@pytest.mark.parametrize("example, alg", CASES)
def test_rt_lockstep_and_simulate_dynamic_give_the_same_verdict(tmp_path, example, alg):
    extra = [] if alg is None else ["--algorithm", alg]
    a = run("simulate", SC / f"{example}.toml", "--dynamic", *extra, "--out", tmp_path / "a.csv")
    b = run("rt", SC / f"{example}.toml", "--lockstep", *extra, "--out", tmp_path / "b.csv")
    sa, s1 = outcome_of(tmp_path / "a.csv")
    sb, s2 = outcome_of(tmp_path / "b.csv")
    assert (sa, a.returncode) == (sb, b.returncode), (s1["reason"], s2["reason"], b.stderr)
    assert a.returncode == EXIT[sa]
    assert s1["reason"] == s2["reason"]
    for k in ("target_attitude_error_deg", "target_ee_error_mm", "servo_chatter_joints",
              "peak_rate_over_velocity_limit", "limit_violations"):
        assert s1[k] == s2[k], k
    check_consistent(sa, s1)


def _rt_with_pids(tmp_path, log: Path, *args):
    """Start ``rt``; return once its clock keeps time (rows are being logged)."""
    pidfile = tmp_path / "pids.json"
    env = {**os.environ, "SPACEARM_RT_PIDS": str(pidfile)}
    proc = subprocess.Popen([*SPACEARM, "rt", *map(str, args), "--out", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=ROOT)
    t_end = time.time() + 120

    def logging_rows() -> bool:  # the log's first rows are flushed (100 rows: 1 s at 100 Hz)
        parts = list(log.parent.glob(log.name + "*.part")) + [log.with_name(log.name + ".part")]
        return any(p.exists() and p.stat().st_size > 2000 for p in parts)

    while not (pidfile.exists() and logging_rows()) and time.time() < t_end \
            and proc.poll() is None:
        time.sleep(0.05)
    assert pidfile.exists() and logging_rows(), proc.communicate()
    return proc, json.loads(pidfile.read_text())


@pytest.mark.parametrize("on_stall", ["stop", "continue"])
def test_a_stopped_clock_fails_the_run(tmp_path, on_stall):
    proc, pids = _rt_with_pids(tmp_path, tmp_path / "r.csv", SC / "paper-example1.toml",
                               "--duration", "8", "--on-stall", on_stall)
    try:
        os.kill(pids["clock"], signal.SIGSTOP)
        time.sleep(3.0)
        os.kill(pids["clock"], signal.SIGCONT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, out + err
    assert "stall" in out and "clock" in out
    status, s = outcome_of(tmp_path / "r.csv")
    assert status == "failed" and "clock" in s["reason"]
