"""Two arms on one satellite (issue 23): Baxter's two arms (example-robot-data) plan both hands'
targets and a base attitude change with the global planner; the log is checked from its own
columns with Pinocchio (momentum at every row, each hand's final point), and the scenario keys
of several end-effectors stop bad input at the edge."""

from __future__ import annotations

import math
import pickle
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from spacearm.cli import main
from spacearm.config.scenario import load_scenario
from spacearm.errors import InputError
from spacearm.maths.attitude import attitude_error, quat_from_euler_zyx
from spacearm.runners.outcome import Acceptance, RunFacts, decide
from spacearm.runners.plan import plan_scenario
from spacearm.telemetry.runlog import read_run_log

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "baxter-two-arms.toml"
HANDS = ("left_gripper", "right_gripper")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    scen = load_scenario(SCENARIO)
    out = tmp_path_factory.mktemp("two-arms") / "baxter.csv"
    res = plan_scenario(scen, out)
    return scen, res, read_run_log(out)


def _pin_state(robot, log, k):
    """Pinocchio's (q, v) of log row ``k``: base pose and twist (world) and the joints."""
    q = np.concatenate([log.base_pos[k], log.base_quat[k][[1, 2, 3, 0]], log.q[k]])
    R = pin.Quaternion(*log.base_quat[k]).toRotationMatrix()  # (w, x, y, z)
    v = np.concatenate([R.T @ log.base_vel[k], R.T @ log.base_omega[k], log.dq[k]])
    return q, v


def test_the_robot_has_both_arms():
    robot = load_scenario(SCENARIO).build_robot()
    assert robot.n == 14 and robot.ee_links == HANDS
    assert robot.ee_link == "left_gripper"   # the single-end-effector attributes: the first
    assert robot.ee_frame_id == robot.ee_frame_ids[0]
    assert {j[:5] for j in robot.joint_names} == {"left_", "right"}
    # nothing on either chain is locked; what is off both (head, fingers) is
    locked = " ".join(n for n in robot.notes if "locked at" in n)
    assert "'head_pan'" in locked and "'left_s0'" not in locked and "'right_w2'" not in locked
    again = pickle.loads(pickle.dumps(robot))   # rebuilt from its arguments (other processes)
    assert again.ee_links == HANDS and again.joint_names == robot.joint_names
    assert again.ee_frame_ids == robot.ee_frame_ids and again.q0 == robot.q0


def test_both_hands_and_the_attitude_are_met(run):
    scen, res, log = run
    assert res.status == "met", res.reason
    s = res.summary
    hands = s["target_ee_errors_mm"]
    assert set(hands) == set(HANDS)
    assert all(e < scen.planner.ee_tolerance_mm for e in hands.values()), hands
    assert s["target_ee_error_mm"] == pytest.approx(hands["left_gripper"])
    assert s["target_attitude_error_deg"] < scen.planner.attitude_tolerance_deg
    assert log.meta["robot"]["ee_links"] == list(HANDS)
    assert log.meta["optimal"]["ee_links"] == list(HANDS)
    assert len(log.meta["optimal"]["final_ee_errors_mm"]) == 2


def test_the_log_momentum_is_zero_recomputed_with_pinocchio(run):
    """Linear and angular momentum (about the CoM, world) at every row, from the logged base
    pose, twist and joints: zero to the integration's accuracy."""
    scen, _, log = run
    robot = scen.build_robot()
    model, data = robot.model, robot.model.createData()
    worst_P = worst_L = 0.0
    peak_arm = 0.0
    for k in range(len(log)):
        q, v = _pin_state(robot, log, k)
        h = pin.computeCentroidalMomentum(model, data, q, v)  # at the CoM, world axes
        worst_P = max(worst_P, float(np.linalg.norm(h.linear)))
        worst_L = max(worst_L, float(np.linalg.norm(h.angular)))
        # the arms' own momentum with the base held: what the zero total has to cancel
        v_arm = v.copy()
        v_arm[:6] = 0.0
        peak_arm = max(peak_arm, float(np.linalg.norm(
            pin.computeCentroidalMomentum(model, data, q, v_arm).angular)))
    assert peak_arm > 1e-3   # the arms do move the base: the check is not vacuous
    assert worst_P < 1e-9, worst_P
    assert worst_L < 1e-9 * max(1.0, peak_arm), (worst_L, peak_arm)


def test_each_hand_reaches_its_target_recomputed_from_the_log(run):
    """Each hand's final point from the last row's base pose and joints (Pinocchio, by link
    name) against its start plus its displacement: within the plan's tolerance; and the
    log's own columns (ee_*, ee2_*) are those points."""
    scen, _, log = run
    robot = scen.build_robot()
    model, data = robot.model, robot.model.createData()
    points = []
    for k in (0, len(log) - 1):
        q, _ = _pin_state(robot, log, k)
        pin.framesForwardKinematics(model, data, q)
        points.append([data.oMf[model.getFrameId(h, pin.FrameType.BODY)].translation.copy()
                       for h in HANDS])
    start, end = np.array(points[0]), np.array(points[1])
    disp = np.array(scen.task.displacements_m)
    err_mm = np.linalg.norm(end - start - disp, axis=1) * 1e3
    assert np.all(err_mm < scen.planner.ee_tolerance_mm), err_mm
    assert np.all(np.linalg.norm(disp, axis=1) > 0.05)   # both hands do move
    np.testing.assert_allclose(log.cols(["ee_x", "ee_y", "ee_z"])[-1], end[0], atol=1e-12)
    np.testing.assert_allclose(log.cols(["ee2_x", "ee2_y", "ee2_z"])[-1], end[1], atol=1e-12)
    assert log.meta["columns"]["ee2_x"] == "m"
    _, ang = attitude_error(quat_from_euler_zyx(*scen.task.base_attitude_target_rad),
                            log.base_quat[-1])
    assert math.degrees(float(ang)) < scen.planner.attitude_tolerance_deg
    _, moved = attitude_error(log.base_quat[0], log.base_quat[-1])
    assert math.degrees(float(moved)) > 2.9   # the base did turn (3 deg of yaw)


def _mujoco_of(robot):
    """MuJoCo's model of the run's robot (tests/helpers/mjharness.py: free-floating, zero
    gravity, the URDF's inertias verbatim) without geometry and transmissions (Baxter's meshes
    are not MuJoCo's formats; its <transmission> elements name joints too), and the qpos
    index of each of the robot's joints, by name (MuJoCo keeps the file's order)."""
    import mujoco
    from helpers.mjharness import mujoco_model_from_urdf

    text = robot.urdf_text
    for tag in ("collision", "visual", "transmission"):
        text = re.sub(rf"<{tag}\b.*?</{tag}>", "", text, flags=re.S)
    model = mujoco_model_from_urdf(text, base=robot.base_link)
    adr = [int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)])
           for j in robot.joint_names]
    return mujoco, model, np.array(adr)


def test_the_log_momentum_is_zero_in_mujoco(run):
    """MuJoCo, an independent engine, on every logged row: the total momentum (linear, and
    angular about the CoM, world) is zero and each hand's final point is the target's."""
    scen, _, log = run
    robot = scen.build_robot()
    mujoco, model, adr = _mujoco_of(robot)
    from helpers.mjharness import quat_to_matrix, total_momentum_world

    data = mujoco.MjData(model)
    assert float(model.body_subtreemass[1]) == pytest.approx(robot.total_mass, rel=1e-12)
    worst, arms = 0.0, 0.0
    for k in range(len(log)):
        R = quat_to_matrix(log.base_quat[k])
        data.qpos[0:3], data.qpos[3:7] = log.base_pos[k], log.base_quat[k]
        data.qpos[adr] = log.q[k]
        data.qvel[0:3], data.qvel[3:6] = log.base_vel[k], R.T @ log.base_omega[k]
        data.qvel[adr - 1] = log.dq[k]   # a hinge's dof address is its qpos address - 1
        mujoco.mj_forward(model, data)
        P, L = total_momentum_world(model, data)
        worst = max(worst, float(np.linalg.norm(P)), float(np.linalg.norm(L)))
        data.qvel[0:6] = 0.0
        mujoco.mj_forward(model, data)
        arms = max(arms, float(np.linalg.norm(total_momentum_world(model, data)[1])))
    assert arms > 1e-3
    assert worst < 1e-9, worst
    def hands(k):  # MuJoCo's bodies of the end-effector links (zero offsets), row k
        data.qpos[0:3], data.qpos[3:7] = log.base_pos[k], log.base_quat[k]
        data.qpos[adr] = log.q[k]
        mujoco.mj_kinematics(model, data)
        return [data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, h)].copy()
                for h in HANDS]

    start, end = hands(0), hands(len(log) - 1)
    for i in range(2):
        err = np.linalg.norm(end[i] - start[i] - np.array(scen.task.displacements_m[i]))
        assert err * 1e3 < scen.planner.ee_tolerance_mm, (HANDS[i], err)


def test_one_hand_off_its_target_is_missed_by_name():
    """The verdict judges every hand: one hand out of tolerance misses the run, naming it,
    even when the first is on target."""
    facts = RunFacts(t_task_s=10.0, t_end_s=10.0, targets={
        "target_attitude_error_deg": 0.0, "target_ee_error_mm": 0.01,
        "target_ee_errors_mm": {"left_gripper": 0.01, "right_gripper": 2.5}})
    out = decide(facts, Acceptance(math.radians(0.05), 1e-3))
    assert out.status == "missed"
    assert "'right_gripper' 2.5 mm" in out.reason and "left_gripper" not in out.reason


@pytest.mark.parametrize("algorithm", ["rns", "ej", "tprns", "ctp"])
def test_local_planners_refuse_two_arms_at_the_edge(tmp_path, capsys, algorithm):
    out = tmp_path / "x.csv"
    rc = main(["plan", str(SCENARIO), "--out", str(out), "--algorithm", algorithm])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"'{algorithm}'" in err and "optimal" in err
    assert not out.exists()


def test_the_dynamic_run_refuses_two_arms(tmp_path, capsys):
    out = tmp_path / "x.csv"
    rc = main(["simulate", str(SCENARIO), "--dynamic", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "ee_links" in err and "simulate --dynamic" in err
    assert not out.exists()


def _variant(tmp_path, old: str, new: str) -> Path:
    text = SCENARIO.read_text()
    assert old in text
    p = tmp_path / "variant.toml"
    p.write_text(text.replace(old, new))
    # the wrapper URDF beside the scenario
    (tmp_path / "baxter-on-satellite.urdf").write_text(
        (ROOT / "scenarios" / "baxter-on-satellite.urdf").read_text())
    return p


LINKS = 'ee_links = ["left_gripper", "right_gripper"]'
DISP = "ee_displacement_mm = [[60.0, 40.0, 30.0], [60.0, -40.0, -20.0]]"


@pytest.mark.parametrize("old,new,fragments", [
    (DISP, "ee_displacement_mm = [[60.0, 40.0, 30.0]]",
     ("task.ee_displacement_mm", "expected 2 arrays of 3 numbers", "got 1 vectors")),
    (DISP, "ee_displacement_mm = [60.0, 40.0, 30.0]",
     ("task.ee_displacement_mm", "one per end-effector", "got one 3-vector")),
    (DISP, "ee_displacement_mm = [[60.0, 40.0], [60.0, -40.0, -20.0]]",
     ("task.ee_displacement_mm", "at index 0 got 2 numbers")),
    (DISP, "ee_displacement_mm = [[6e9, 40.0, 30.0], [60.0, -40.0, -20.0]]",
     ("task.ee_displacement_mm", "physical range")),
    (LINKS, 'ee_links = ["left_gripper", "no_such_hand"]',
     ("robot.ee_links", "unknown end-effector link 'no_such_hand'")),
    (LINKS, 'ee_links = ["left_gripper", "torso"]',
     ("robot.ee_links", "'torso' is not below the base")),
    (LINKS, 'ee_links = ["left_gripper", "left_gripper"]',
     ("robot.ee_links", "twice")),
    (LINKS, 'ee_links = "left_gripper"', ("robot.ee_links", "expected an array of link names")),
    (LINKS, LINKS + '\nee_link = "left_gripper"',
     ("robot.ee_links", "either robot.ee_link or robot.ee_links")),
    (LINKS, LINKS + "\nee_offsets_m = [[0, 0, 0.1]]",
     ("robot.ee_offsets_m", "expected 2 arrays of 3 numbers")),
    (LINKS, LINKS + "\nee_offset_m = [0, 0, 0.1]", ("robot.ee_offset_m", "ee_offsets_m")),
    ('algorithm = "optimal"', 'algorithm = "optimal"\nee_path_tolerance_mm = 5.0',
     ("planner.ee_path_tolerance_mm", "one end-effector")),
    ('algorithm = "optimal"', 'algorithm = "tprns"',
     ("planner.algorithm", "'tprns'", 'use algorithm = "optimal"')),
])
def test_bad_two_arm_input_stops_at_the_edge(tmp_path, old, new, fragments):
    path = _variant(tmp_path, old, new)
    with pytest.raises(InputError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, msg


def test_several_displacements_need_ee_links(tmp_path):
    path = _variant(tmp_path, LINKS, 'ee_link = "left_gripper"')
    text = path.read_text().replace("q0_deg = [0, -30, 0, 70, 0, 50, 0, 0, -30, 0, 70, 0, 50, 0]",
                                    "q0_deg = [0, -30, 0, 70, 0, 50, 0]")
    path.write_text(text)
    with pytest.raises(InputError, match=r"task.ee_displacement_mm: one 3-vector per "
                                         r"end-effector needs robot.ee_links"):
        load_scenario(path)


def test_ee_offsets_place_each_point(tmp_path):
    """``robot.ee_offsets_m``: each hand's point in its own link's frame."""
    base = load_scenario(SCENARIO).build_robot()
    path = _variant(tmp_path, LINKS, LINKS + "\nee_offsets_m = [[0, 0, 0], [0, 0, 0.1]]")
    robot = load_scenario(path).build_robot()
    assert robot.ee_offsets == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.1))
    d0, d1 = base.model.createData(), robot.model.createData()
    q = pin.neutral(base.model)
    q[7:] = base.q0
    pin.framesForwardKinematics(base.model, d0, q)
    pin.framesForwardKinematics(robot.model, d1, q)
    a = d0.oMf[base.ee_frame_ids[1]]
    b = d1.oMf[robot.ee_frame_ids[1]]
    np.testing.assert_allclose(b.translation, a.act(np.array([0.0, 0.0, 0.1])), atol=1e-12)
    np.testing.assert_allclose(d1.oMf[robot.ee_frame_ids[0]].translation,
                               d0.oMf[base.ee_frame_ids[0]].translation, atol=1e-15)


def test_stacked_final_constraints_match_central_differences():
    """The global planner's final equalities of two hands (attitude, then each hand's point)
    and their exact Jacobian (the stacked ``d_T`` / ``J_d_T``) against central differences;
    the C++ twin of the integration gives the same stacked end points as the reference."""
    from spacearm.planners.optimal import OptimalOptions, OptimalProblem

    robot = load_scenario(SCENARIO).build_robot()
    disp = np.array([[0.06, 0.04, 0.03], [0.06, -0.04, -0.02]])
    pr = OptimalProblem(robot, robot.q0, disp, quat_from_euler_zyx(0.0, 0.0, 0.05), 10.0, None,
                        OptimalOptions(intervals=20))
    assert pr.k == 2 and pr.p_target.shape == (6,)
    rng = np.random.default_rng(7)
    x = 0.05 * rng.standard_normal(pr.nvar)
    ev = pr._eval(x)
    eq, J = ev["eq"].copy(), ev["eq_jac"].copy()
    assert eq.shape == (9,) and J.shape == (9, pr.nvar)
    eps = 1e-6
    fd = np.empty_like(J)
    for j in range(pr.nvar):
        xp, xm = x.copy(), x.copy()
        xp[j] += eps
        xm[j] -= eps
        fd[:, j] = (pr._eval(xp)["eq"] - pr._eval(xm)["eq"]) / (2 * eps)
    scale = np.abs(fd).max(axis=1, keepdims=True)
    assert np.all(scale[3:] > 1e-3)   # both hands' rows move with the path
    np.testing.assert_allclose(J / scale, fd / scale, atol=2e-6)
    C = x.reshape(pr.m, pr.n)
    a, b = pr.zm.evaluate(C), pr.zm.evaluate_reference(C)
    assert a.d_T.shape == (6,) and a.J_d_T.shape == (6, robot.n)
    np.testing.assert_allclose(a.R, b.R, atol=1e-12)
    np.testing.assert_allclose(a.dphi, b.dphi, atol=1e-10)
    np.testing.assert_allclose(a.d_T, b.d_T, atol=0.0)
