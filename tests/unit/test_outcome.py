"""The verdict of a run (spacearm.runners.outcome) and its row watchers (runners.watch): the
checks and their order, the tolerances, the honest chatter reasons."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spacearm.config.scenario import parse_scenario
from spacearm.model.robot import SpaceRobot
from spacearm.runners.outcome import Acceptance, RunFacts, decide, exit_status
from spacearm.runners.watch import (
    HOLD_TOLERANCE_RAD,
    POSITION_TOLERANCE_RAD,
    VELOCITY_TOLERANCE,
    LimitWatch,
    ServoWatch,
)
from spacearm.telemetry.schema import layout

ACC = Acceptance(math.radians(0.05), 1e-3)


def facts(att=0.0, ee=0.0, **kw) -> RunFacts:
    f = RunFacts(t_end_s=10.0, t_task_s=10.0,
                 targets={"target_attitude_error_deg": att, "target_ee_error_mm": ee})
    for k, v in kw.items():
        setattr(f, k, v)
    return f


def test_met_only_within_both_tolerances():
    assert decide(facts(0.049, 0.99), ACC).status == "met"
    out = decide(facts(0.051, 0.5), ACC)
    assert out.status == "missed" and "base attitude 0.051 deg" in out.reason
    assert "tolerance 0.05 deg" in out.reason
    out = decide(facts(0.0, 195.25), ACC)
    assert out.status == "missed" and out.reason.startswith("end-effector 195.2 mm")
    out = decide(facts(1.0, 2.0), ACC)
    assert "base attitude" in out.reason and "end-effector" in out.reason
    assert decide(facts(math.nan, 0.0), ACC).status == "missed"  # NaN is never within


def test_a_short_run_says_it_ended_before_the_task():
    f = facts(0.0, 30.0)
    f.t_end_s = 2.0
    out = decide(f, ACC)
    assert out.status == "missed" and "ended at t=2.000 s, before the task's end at 10 s" in \
        out.reason


def test_failures_come_in_the_documented_order_and_beat_the_targets():
    f = facts(0.0, 0.0, stop="t=1 s: blow-up", servo=["servo chatter"],
              limits=["joint 1 rate"], stalls=["1 stall(s)"], lost=["3 rows lost"],
              outputs=["disk full"])
    out = decide(f, ACC)
    assert out.status == "failed"
    assert out.reason == ("t=1 s: blow-up; disk full; 3 rows lost; 1 stall(s); joint 1 rate; "
                          "servo chatter")
    assert decide(facts(0.0, 0.0, stalls=["a stall"]), ACC).status == "failed"
    assert decide(facts(9.0, 9.0, interrupted="SIGTERM"), ACC).status == "interrupted"
    no_rows = RunFacts(t_task_s=10.0)
    assert decide(no_rows, ACC).status == "failed"


def test_notes_never_change_the_verdict():
    out = decide(facts(0.0, 0.0, notes=["optimal planner: solver stopped at its budget"]), ACC)
    assert out.status == "met" and out.notes


def test_exit_statuses():
    assert [exit_status(s) for s in ("met", "missed", "failed")] == [0, 3, 1]
    assert exit_status("interrupted", "stopped by SIGTERM") == 143
    assert exit_status("interrupted", "Ctrl-C") == 130


# ------------------------------------------------------------------------------ watchers


@pytest.fixture(scope="module")
def robot():
    return SpaceRobot.builtin("zhou2017")


def rows_with(robot, dynamic, t, q=None, dq=None, tau=None, dq_ref=None):
    L = layout(robot.n, dynamic=dynamic)
    R = np.zeros((len(t), len(L.names)))
    R[:, L["t"].start] = t
    for name, v in (("q", q), ("dq", dq), ("tau", tau), ("dq_ref", dq_ref)):
        if v is not None:
            R[:, L[name]] = v
    return R


def test_velocity_limit_has_its_tolerance(robot):
    lim = robot.velocity_limits[0]  # 2 rad/s on every joint of zhou2017
    t = np.arange(4) * 0.01
    dq = np.zeros((4, robot.n))
    dq[1, 2] = lim * (1 + 1e-12)  # the limiter's rounding: held
    dq[2, 2] = lim * (1 + 0.5 * VELOCITY_TOLERANCE)  # the servo's tracking: held
    w = LimitWatch(robot, dynamic=False)
    w.update(rows_with(robot, False, t, dq=dq))
    assert w.velocity is None and w.violations() == []
    dq[3, 4] = -lim * 1.36
    w.update(rows_with(robot, False, t + 1.0, dq=dq))
    assert w.velocity is not None
    text = w.texts()[0]
    assert "t=1.030 s: joint 5 'joint5' rate 2.72 rad/s beyond its URDF velocity limit 2" in text
    assert "1 row(s)" in text and "1.36 x the limit" in text


def test_position_limit_has_its_tolerance(robot):
    hi = robot.upper_limits[6]
    t = np.arange(3) * 0.01
    q = np.zeros((3, robot.n))
    q[1, 6] = hi + 9.3e-15  # a path ending on its limit: held
    w = LimitWatch(robot, dynamic=False)
    w.update(rows_with(robot, False, t, q=q))
    assert w.position is None
    q[2, 6] = hi + 2 * POSITION_TOLERANCE_RAD
    w.update(rows_with(robot, False, t, q=q))
    assert w.position is not None and "joint 7 'joint7'" in w.position.text()
    held = LimitWatch(robot, dynamic=False, on_joint_limit="hold")
    q[2, 6] = hi + 0.5 * HOLD_TOLERANCE_RAD
    held.update(rows_with(robot, False, t, q=q))
    assert held.position is None


def _chatter_rows(robot, n_rows: int, planned_flip: bool) -> np.ndarray:
    t = np.arange(n_rows) * 0.01
    tau = np.zeros((n_rows, robot.n))
    tau[:, 1] = 5.0 * (-1.0) ** np.arange(n_rows)  # turns back on every row
    ref = np.zeros((n_rows, robot.n))
    if planned_flip:
        ref[:, 1] = 1.9 * (-1.0) ** np.arange(n_rows)
    else:
        ref[:, 1] = np.linspace(0.0, 0.5, n_rows)
    return rows_with(robot, True, t, tau=tau, dq_ref=ref)


@pytest.mark.parametrize("planned, gains, says", [
    (True, "robot", "the planned joint rates flip (the rns planner at its algorithmic"),
    (False, "robot", "the servo gains derived for this arm are too high"),
    (False, "scenario", "remove servo.kp/kd"),
])
def test_chatter_reason_names_its_cause(robot, planned, gains, says):
    w = ServoWatch(robot, np.full(robot.n, 100.0))
    rows = _chatter_rows(robot, 200, planned)
    w.update(rows[:77])  # in blocks, as the runners drain them
    w.update(rows[77:])
    assert w.chatter() == ["joint2"]
    why = w.chatter_reason(algorithm="rns", singularity="algorithmic", gains=gains)
    assert why.startswith("servo chatter on joint 2 'joint2'") and says in why
    if not planned:
        assert "planned" not in why


def test_a_chattering_episode_within_a_long_run_is_chatter(robot):
    """The fraction is judged over any CHATTER_WINDOW_S of rows: a 1.2 s episode turning back
    on every row within a 10 s run (12 % of its rows) is chatter, named with its window's end,
    whichever batches the rows come in; a torque held over control cycles (a turn at most
    every 10th row) and a smooth one are not; a run shorter than the window is judged whole."""
    from spacearm.runners.watch import CHATTER_WINDOW_S

    n_rows = 1001
    t = np.arange(n_rows) * 0.01
    tau = np.zeros((n_rows, robot.n))
    tau[:, 0] = 3.0 * np.sin(t)  # smooth
    tau[:, 2] = np.repeat(np.sin(np.arange(0, n_rows, 10) * 0.37) * 2.0, 10)[:n_rows]  # held
    ep = (t >= 5.0) & (t < 6.2)
    tau[ep, 1] = 5.0 * (-1.0) ** np.arange(int(ep.sum()))
    rows = rows_with(robot, True, t, tau=tau, dq_ref=np.zeros((n_rows, robot.n)))
    for cuts in ([n_rows], [77, 530, n_rows], list(range(13, n_rows, 13)) + [n_rows]):
        w = ServoWatch(robot, np.full(robot.n, 100.0))
        a = 0
        for b in cuts:
            w.update(rows[a:b])
            a = b
        assert w.chatter() == ["joint2"], cuts
        assert w.turns[1] / (n_rows - 2) < 0.3 < w.window_frac[1]  # the whole run would pass
        why = w.chatter_reason(algorithm="optimal", singularity="none", gains="robot")
        assert f"of the {CHATTER_WINDOW_S:g} s ending at t = " in why
        assert 6.0 <= w.window_t[1] <= 6.2 + CHATTER_WINDOW_S
    short = ServoWatch(robot, np.full(robot.n, 100.0))
    short.update(rows[470:540])  # 0.7 s, the episode's first 0.4 s: judged as a whole
    assert short.chatter() == ["joint2"] and short.window_frac[1] == 0.0
    why = short.chatter_reason(algorithm="optimal", singularity="none", gains="robot")
    assert "% of the rows, by up to" in why


def test_noise_explained_reversals_are_not_chatter(robot):
    """With a noise floor (the dither the sensors' noise explains, 1 sigma per row and
    joint), reversals within NOISE_SIGMAS of it are not counted and the largest floor is
    reported; the same reversals beyond it (an unstable servo's grow) still are; the
    batches' seams keep each row's own floor."""
    from spacearm.runners.watch import NOISE_SIGMAS

    rows = _chatter_rows(robot, 200, False)  # joint 2 turns back by 10 N m on every row
    sig = np.zeros((200, robot.n))

    def floor(batch):
        k = np.searchsorted(rows[:, 0], batch[:, 0])  # the batch's rows by their time
        return sig[k]

    sig[:, 1] = 10.0 / NOISE_SIGMAS + 1e-9  # the noise explains every reversal
    w = ServoWatch(robot, np.full(robot.n, 100.0), floor)
    w.update(rows[:77])
    w.update(rows[77:])
    assert w.chatter() == [] and w.to_dict()["servo_noise_dither_Nm"] == pytest.approx(2.0)
    sig[:, 1] = 10.0 / NOISE_SIGMAS - 1e-6  # just short of it: every reversal counts
    w = ServoWatch(robot, np.full(robot.n, 100.0), floor)
    w.update(rows[:77])
    w.update(rows[77:])
    assert w.chatter() == ["joint2"]
    assert "servo_noise_dither_Nm" not in ServoWatch(robot, np.full(robot.n, 100.0)).to_dict()


def test_blow_up_bound_lies_above_the_robots_velocity_limits(tmp_path):
    """An arm whose URDF allows 10 rad/s (SO-101, KUKA iiwa from pybullet) gets a blow-up bound
    above it, so that its own rate limiter (which clips to 10) never trips it."""
    from helpers.robotgen import random_robot_urdf

    urdf = tmp_path / "fast.urdf"
    urdf.write_text(random_robot_urdf(1, 7).replace('velocity="1.0"', 'velocity="10"'))
    data = {"robot": {"urdf": str(urdf), "ee_link": "ee_link"},
            "task": {"ee_displacement_mm": [10.0, 0.0, 0.0], "base_attitude_deg": [1, 0, 0]},
            "planner": {"algorithm": "ctp"}}
    scen = parse_scenario(data, "fast.toml", tmp_path)
    assert scen.simulation.max_joint_rate_rad_s == 20.0
    data["robot"]["joint_rate_limit_rad_s"] = 15.0
    assert parse_scenario(data, "fast.toml", tmp_path).simulation.max_joint_rate_rad_s == 30.0
    zhou = parse_scenario({**data, "robot": {"builtin": "zhou2017"}}, "z.toml", tmp_path)
    assert zhou.simulation.max_joint_rate_rad_s == 10.0  # 2 rad/s limits: the floor of 10


def test_acceptance_and_the_planners_tolerances_default_from_it(tmp_path):
    data = {"robot": {"builtin": "zhou2017"},
            "task": {"ee_displacement_mm": [10.0, 0.0, 0.0], "base_attitude_deg": [1, 0, 0]},
            "planner": {"algorithm": "optimal"}}
    s = parse_scenario(data, "a.toml", tmp_path)
    assert math.degrees(s.task.attitude_tolerance_rad) == pytest.approx(0.05)
    assert s.task.ee_tolerance_m == pytest.approx(1e-3)
    assert s.planner.attitude_tolerance_deg == pytest.approx(0.01)
    assert s.planner.ee_tolerance_mm == pytest.approx(0.1)
    data["task"].update(attitude_tolerance_deg=0.5, ee_tolerance_mm=5.0)
    s = parse_scenario(data, "a.toml", tmp_path)
    assert s.planner.attitude_tolerance_deg == pytest.approx(0.1)
    assert s.planner.ee_tolerance_mm == pytest.approx(0.5)
    assert Acceptance.of(s).to_dict() == pytest.approx(
        {"attitude_tolerance_deg": 0.5, "ee_tolerance_mm": 5.0})
