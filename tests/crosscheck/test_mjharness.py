"""Self-tests of the MuJoCo harness and random-robot generator (no spacearm code needed).

Pinocchio and MuJoCo are compared on the same URDF: masses, inertias, link poses, kinetic
energy, centroidal momentum, end-effector position and forward dynamics.
"""

from __future__ import annotations

import pathlib
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from helpers.mjharness import (
    arm_momentum_scale,
    base_body_id,
    ee_position,
    get_state,
    joint_accelerations,
    kinetic_energy,
    mujoco_model_from_urdf,
    pinocchio_q_v,
    quat_to_matrix,
    set_state,
    total_momentum_world,
    total_momentum_world_bodies,
    total_momentum_world_subtree,
)
from helpers.robotgen import random_robot_urdf, random_state

SHIPPED = (
    pathlib.Path(__file__).resolve().parents[2] / "src" / "spacearm" / "models"
    / "zhou2017_7dof.urdf"
)
SEEDS = [0, 1, 2, 3, 4, 5, 11, 42]
N_STATES = 4


def _pin_model(urdf: str) -> pin.Model:
    build = getattr(pin, "buildModelFromString", None) or pin.buildModelFromXML
    model = build(urdf, pin.JointModelFreeFlyer())
    model.gravity.setZero()  # space robot: pinocchio defaults to -9.81 z
    return model


def _cases():
    cases = [pytest.param((random_robot_urdf(s, 7), "ee_link"), id=f"seed{s}") for s in SEEDS]
    cases += [pytest.param((random_robot_urdf(7, n), "ee_link"), id=f"n{n}") for n in (1, 2, 12)]
    cases.append(pytest.param((random_robot_urdf(3, 6, mesh=True), "ee_link"), id="mesh"))
    if SHIPPED.exists():
        cases.append(pytest.param((SHIPPED.read_text(), "tcp"), id="shipped"))
    return cases


@pytest.fixture(params=_cases())
def robot(request):
    urdf, ee = request.param
    pm = _pin_model(urdf)
    mm = mujoco_model_from_urdf(urdf)
    return {"urdf": urdf, "ee": ee, "pm": pm, "pd": pm.createData(), "mm": mm,
            "md": mujoco.MjData(mm), "n": mm.njnt - 1}


def _states(n, seed=123):
    rng = np.random.default_rng(seed)
    return [random_state(rng, n) for _ in range(N_STATES)]


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


# ----------------------------------------------------------------------------- generator


def test_generator_deterministic_and_well_formed():
    a, b = random_robot_urdf(5, 7), random_robot_urdf(5, 7)
    assert a == b
    assert a != random_robot_urdf(6, 7)
    root = ET.fromstring(a)
    links = [lk.get("name") for lk in root.iter("link")]
    assert links == ["base_link"] + [f"link{i}" for i in range(1, 8)] + ["ee_link"]
    joints = list(root.iter("joint"))
    assert [j.get("name") for j in joints] == [f"joint{i}" for i in range(1, 8)] + ["ee_joint"]
    assert joints[-1].get("type") == "fixed"
    axes = []
    for j in joints[:-1]:
        assert j.get("type") == "revolute"
        lim = j.find("limit")
        assert (lim.get("lower"), lim.get("upper"), lim.get("velocity"), lim.get("effort")) == (
            "-3.14", "3.14", "1.0", "100")
        axis = np.array([float(x) for x in j.find("axis").get("xyz").split()])
        assert abs(np.linalg.norm(axis) - 1) < 1e-15
        axes.append(axis)
        off = np.linalg.norm([float(x) for x in j.find("origin").get("xyz").split()])
        assert 0.1 - 1e-12 <= off <= 1.0 + 1e-12
    assert np.min(np.abs(np.array(axes))) > 1e-4  # arbitrary directions, not coordinate axes
    for lk in root.iter("link"):
        inert = lk.find("inertial")
        if lk.get("name") == "ee_link":
            assert inert is None
            continue
        m = float(inert.find("mass").get("value"))
        lo, hi = (50, 600) if lk.get("name") == "base_link" else (1, 40)
        assert lo <= m <= hi
        e = inert.find("inertia")
        g = {k: float(e.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        inertia = np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]],
                            [g["ixz"], g["iyz"], g["izz"]]])
        ev = np.linalg.eigvalsh(inertia)
        assert ev[0] > 0 and ev[0] + ev[1] > ev[2]
        assert np.max(np.abs(inertia - np.diag(np.diag(inertia)))) > 1e-6  # rotated axes
        if lk.get("name") == "base_link":
            com = [float(x) for x in inert.find("origin").get("xyz").split()]
            assert np.max(np.abs(com)) <= 0.1


def test_random_state_fields():
    st = random_state(np.random.default_rng(0), 5)
    assert set(st) == {"base_pos_world", "base_quat_wxyz", "base_vel_world",
                       "base_omega_world", "q", "dq"}
    assert abs(np.linalg.norm(st["base_quat_wxyz"]) - 1) < 1e-15
    assert np.linalg.norm(st["base_pos_world"]) <= 1.0
    assert st["q"].shape == st["dq"].shape == (5,)
    assert np.all(np.abs(st["q"]) <= np.pi)


# ----------------------------------------------------------------------------- model import


def test_model_options(robot):
    mm = robot["mm"]
    assert np.all(mm.opt.gravity == 0)
    assert mm.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert np.all(mm.dof_damping == 0) and np.all(mm.dof_armature == 0)
    assert np.all(mm.dof_frictionloss == 0)
    assert mm.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    assert mm.nq == 7 + robot["n"] and mm.nv == 6 + robot["n"]
    assert mm.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert mm.jnt_bodyid[0] == base_body_id(mm) == 1


def test_joint_order_and_axes_match_pinocchio(robot):
    pm, mm = robot["pm"], robot["mm"]
    for k in range(1, mm.njnt):
        name = mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_JOINT, k)
        jid = pm.getJointId(name)
        assert jid == k + 1  # pinocchio: 0 universe, 1 root_joint
        assert pm.idx_qs[jid] == mm.jnt_qposadr[k] and pm.idx_vs[jid] == mm.jnt_dofadr[k]


def test_masses_and_inertias_match_pinocchio(robot):
    pm, mm = robot["pm"], robot["mm"]
    total_pin = sum(pm.inertias[j].mass for j in range(1, pm.njoints))
    assert abs(mm.body_subtreemass[1] - total_pin) <= 1e-12 * total_pin
    for j in range(1, pm.njoints):
        # MuJoCo body moved by pinocchio joint j (the free joint moves base_link)
        jname = "base_free" if j == 1 else pm.names[j]
        b = mm.jnt_bodyid[mm.joint(jname).id]
        Y = pm.inertias[j]
        assert abs(mm.body_mass[b] - Y.mass) <= 1e-12 * Y.mass
        assert np.allclose(mm.body_ipos[b], Y.lever, rtol=0, atol=1e-13)
        Ri = quat_to_matrix(mm.body_iquat[b])
        inertia_body = Ri @ np.diag(mm.body_inertia[b]) @ Ri.T
        assert np.allclose(inertia_body, Y.inertia, rtol=1e-12, atol=1e-12 * np.trace(Y.inertia))
    # massless ee body is present and not fused away
    ee = robot["ee"]
    assert mm.body(ee).mass[0] == 0.0


def test_mesh_geometry_does_not_change_mass_model():
    plain = mujoco_model_from_urdf(random_robot_urdf(3, 6))
    meshy = mujoco_model_from_urdf(random_robot_urdf(3, 6, mesh=True))
    assert meshy.ngeom > 0 and plain.ngeom == 0
    for f in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos", "body_quat",
              "jnt_axis"):
        np.testing.assert_array_equal(getattr(plain, f), getattr(meshy, f))


# ----------------------------------------------------------------------------- conventions


def test_state_round_trip(robot):
    mm, md = robot["mm"], robot["md"]
    for st in _states(robot["n"]):
        set_state(mm, md, st)
        back = get_state(mm, md)
        for k, v in st.items():
            np.testing.assert_allclose(back[k], v, rtol=0, atol=1e-14, err_msg=k)


def test_base_body_frame_is_urdf_link_frame_not_com(robot):
    mm, md = robot["mm"], robot["md"]
    st = _states(robot["n"])[0]
    set_state(mm, md, st)
    b = base_body_id(mm)
    np.testing.assert_allclose(md.xpos[b], st["base_pos_world"], atol=1e-15)
    np.testing.assert_allclose(md.xmat[b].reshape(3, 3), quat_to_matrix(st["base_quat_wxyz"]),
                               atol=1e-15)
    R = quat_to_matrix(st["base_quat_wxyz"])
    np.testing.assert_allclose(md.xipos[b], st["base_pos_world"] + R @ mm.body_ipos[b],
                               atol=1e-14)
    if np.linalg.norm(mm.body_ipos[b]) > 1e-6:
        assert np.linalg.norm(md.xipos[b] - md.xpos[b]) > 1e-6


def test_free_joint_velocity_frames(robot):
    """qvel[0:3] = world velocity of the base origin, qvel[3:6] = angular velocity, body axes."""
    mm, md = robot["mm"], robot["md"]
    st = _states(robot["n"])[1]
    set_state(mm, md, st)
    res = np.zeros(6)
    b = base_body_id(mm)
    mujoco.mj_objectVelocity(mm, md, mujoco.mjtObj.mjOBJ_XBODY, b, res, 0)  # world axes
    np.testing.assert_allclose(res[:3], st["base_omega_world"], atol=1e-14)
    np.testing.assert_allclose(res[3:], st["base_vel_world"], atol=1e-14)
    # finite difference of the base pose under MuJoCo's own position integration
    dt = 1e-7
    qpos = md.qpos.copy()
    mujoco.mj_integratePos(mm, qpos, md.qvel, dt)
    np.testing.assert_allclose((qpos[0:3] - md.qpos[0:3]) / dt, st["base_vel_world"], atol=1e-8)
    R0, R1 = quat_to_matrix(md.qpos[3:7]), quat_to_matrix(qpos[3:7])
    W = (R1 - R0) @ R0.T / dt  # skew(omega_world) to O(dt)
    w = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(w, st["base_omega_world"], atol=1e-6)


# ----------------------------------------------------------------------------- vs pinocchio


def test_link_poses_and_ee_match_pinocchio(robot):
    pm, pd, mm, md = robot["pm"], robot["pd"], robot["mm"], robot["md"]
    for st in _states(robot["n"]):
        set_state(mm, md, st)
        q, _ = pinocchio_q_v(st)
        pin.framesForwardKinematics(pm, pd, q)
        for b in range(1, mm.nbody):
            name = mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_BODY, b)
            M = pd.oMf[pm.getFrameId(name, pin.FrameType.BODY)]
            np.testing.assert_allclose(md.xpos[b], M.translation, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(md.xmat[b].reshape(3, 3), M.rotation, atol=1e-12)
        ee = pd.oMf[pm.getFrameId(robot["ee"])].translation
        np.testing.assert_allclose(ee_position(mm, md, robot["ee"]), ee, atol=1e-12)


def test_kinetic_energy_matches_pinocchio(robot):
    pm, pd, mm, md = robot["pm"], robot["pd"], robot["mm"], robot["md"]
    for st in _states(robot["n"]):
        set_state(mm, md, st)
        q, v = pinocchio_q_v(st)
        M = pin.crba(pm, pd, q)
        M = np.triu(M) + np.triu(M, 1).T
        e_pin = 0.5 * v @ M @ v
        assert abs(kinetic_energy(mm, md) - e_pin) <= 1e-11 * e_pin
        mujoco.mj_energyVel(mm, md)
        assert abs(md.energy[1] - e_pin) <= 1e-11 * e_pin


def test_total_momentum_matches_pinocchio(robot):
    pm, pd, mm, md = robot["pm"], robot["pd"], robot["mm"], robot["md"]
    for st in _states(robot["n"]):
        set_state(mm, md, st)
        q, v = pinocchio_q_v(st)
        hg = pin.computeCentroidalMomentum(pm, pd, q, v)
        P, L = total_momentum_world(mm, md)
        h = np.concatenate([P, L])
        scale = np.linalg.norm(np.concatenate([hg.linear, hg.angular]))
        assert np.linalg.norm(h - np.concatenate([hg.linear, hg.angular])) <= 1e-10 * scale
        # the two MuJoCo routes agree independently
        P1, L1 = total_momentum_world_subtree(mm, md)
        P2, L2 = total_momentum_world_bodies(mm, md)
        assert _rel(P1, P2) < 1e-12 and _rel(L1, L2) < 1e-12
        np.testing.assert_allclose(md.subtree_com[1], pin.centerOfMass(pm, pd, q), atol=1e-12)


def test_forward_dynamics_matches_pinocchio_aba(robot):
    pm, pd, mm, md = robot["pm"], robot["pd"], robot["mm"], robot["md"]
    rng = np.random.default_rng(9)
    for st in _states(robot["n"]):
        set_state(mm, md, st)
        tau = rng.normal(0, 20, size=robot["n"])
        acc = joint_accelerations(mm, md, tau)
        q, v = pinocchio_q_v(st)
        a = pin.aba(pm, pd, q, v, np.concatenate([np.zeros(6), tau]))
        R = quat_to_matrix(st["base_quat_wxyz"])
        # pinocchio a[0:3] = d/dt(R^T v_world): origin acceleration = R (a_lin + w_loc x v_loc)
        acc_world = R @ (a[0:3] + np.cross(v[3:6], v[0:3]))
        scale = np.linalg.norm(a) + 1.0
        assert np.linalg.norm(acc["ddq"] - a[6:]) <= 1e-9 * scale
        assert np.linalg.norm(acc["base_acc_world"] - acc_world) <= 1e-9 * scale
        assert np.linalg.norm(acc["base_alpha_local"] - a[3:6]) <= 1e-9 * scale
        assert np.linalg.norm(acc["base_alpha_world"] - R @ a[3:6]) <= 1e-9 * scale


def test_momentum_conserved_by_mujoco_rk4():
    urdf = random_robot_urdf(21, 5)
    mm = mujoco_model_from_urdf(urdf)
    md = mujoco.MjData(mm)
    mm.opt.timestep = 1e-3
    set_state(mm, md, random_state(np.random.default_rng(4), 5))
    P0, L0 = total_momentum_world(mm, md)
    scale = arm_momentum_scale(mm, md)
    assert scale > 0
    for _ in range(200):
        mujoco.mj_step(mm, md)
    mujoco.mj_forward(mm, md)
    P1, L1 = total_momentum_world(mm, md)
    assert np.linalg.norm(P1 - P0) <= 1e-8 * scale
    assert np.linalg.norm(L1 - L0) <= 1e-7 * scale


def test_arm_momentum_scale_ignores_base_twist(robot):
    mm, md = robot["mm"], robot["md"]
    st = _states(robot["n"])[2]
    set_state(mm, md, st)
    s1 = arm_momentum_scale(mm, md)
    qvel = md.qvel.copy()
    st2 = dict(st, base_vel_world=3 * st["base_vel_world"],
               base_omega_world=-st["base_omega_world"])
    set_state(mm, md, st2)
    assert abs(arm_momentum_scale(mm, md) - s1) <= 1e-12 * s1
    np.testing.assert_array_equal(md.qvel[6:], qvel[6:])  # data not disturbed
    set_state(mm, md, dict(st, dq=np.zeros(robot["n"])))
    assert arm_momentum_scale(mm, md) == 0.0
