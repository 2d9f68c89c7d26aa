"""Checks of the shipped, reconstructed Zhou et al. (2017) 7-DOF URDF (see docs/robot.md)."""

from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

URDF = Path(__file__).resolve().parents[2] / "src" / "spacearm" / "models" / "zhou2017_7dof.urdf"

Q0_JOINTS = np.deg2rad([0.0, -90.0, 0.0, 0.0, 0.0, 0.0, 0.0])
TCP_Q0 = np.array([0.985, 0.0, 1.65])
TCP_ZERO = np.array([0.985, -0.85, 0.80])
# joint axes and points on the axes at q0, world frame (reconstruction table)
AXES_Q0 = np.array(
    [[0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=float
)
POINTS_Q0 = np.array(
    [
        [-0.30, 0.0, 0.55],
        [-0.30, 0.0, 0.80],
        [-0.10, 0.0, 0.80],
        [-0.10, 0.20, 1.50],
        [0.80, 0.20, 1.50],
        [0.80, 0.0, 1.50],
        [0.80, 0.0, 1.65],
    ]
)
# bodies: base, link1..link7
MASSES = np.array([300.0, 10.0, 8.0, 14.0, 12.0, 8.0, 6.0, 8.0])
COMS_Q0 = np.array(
    [
        [0.0, 0.0, 0.0],
        [-0.30, 0.0, 0.675],
        [-0.20, 0.0, 0.80],
        [-0.10, 0.20, 1.15],
        [0.35, 0.20, 1.50],
        [0.80, 0.10, 1.50],
        [0.80, 0.0, 1.575],
        [0.8925, 0.0, 1.65],
    ]
)
INERTIAS_Q0 = np.array(
    [
        [55.25, 55.25, 50.00],
        [0.0643, 0.0643, 0.0245],
        [0.0196, 0.0365, 0.0365],
        [0.5888, 0.5888, 0.0343],
        [0.0294, 0.8247, 0.8247],
        [0.0365, 0.0196, 0.0365],
        [0.0186, 0.0186, 0.0147],
        [0.0196, 0.0326, 0.0326],
    ]
)
_LOCAL_AXIS = {"JointModelRX": [1, 0, 0], "JointModelRY": [0, 1, 0], "JointModelRZ": [0, 0, 1]}


@pytest.fixture(scope="module")
def robot():
    model = pin.buildModelFromUrdf(str(URDF), pin.JointModelFreeFlyer())
    return model, model.createData()


def _q(model, joints):
    q = pin.neutral(model)  # base at the origin, identity quaternion
    q[7:] = joints
    return q


def _tcp(model, data, q):
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId("tcp")].translation.copy()


def test_structure(robot):
    model, _ = robot
    assert model.nq == 7 + 7 and model.nv == 6 + 7
    assert [model.names[i] for i in range(2, model.njoints)] == [f"joint{k}" for k in range(1, 8)]
    assert model.existFrame("tcp")
    np.testing.assert_allclose(model.upperPositionLimit[7:], 4.7124)
    np.testing.assert_allclose(model.lowerPositionLimit[7:], -4.7124)
    np.testing.assert_allclose(model.velocityLimit[6:], 2.0)
    np.testing.assert_allclose(model.effortLimit[6:], 200.0)


def test_tcp_at_q0(robot):
    model, data = robot
    np.testing.assert_allclose(_tcp(model, data, _q(model, Q0_JOINTS)), TCP_Q0, rtol=0, atol=1e-9)


def test_tcp_at_zero(robot):
    model, data = robot
    tcp = _tcp(model, data, _q(model, np.zeros(7)))
    np.testing.assert_allclose(tcp, TCP_ZERO, rtol=0, atol=1e-9)


def test_joint_axes_and_points_at_q0(robot):
    model, data = robot
    pin.forwardKinematics(model, data, _q(model, Q0_JOINTS))
    for k in range(7):
        j = k + 2  # 0 universe, 1 free flyer
        oMi = data.oMi[j]
        axis = oMi.rotation @ np.array(_LOCAL_AXIS[model.joints[j].shortname()], dtype=float)
        np.testing.assert_allclose(axis, AXES_Q0[k], rtol=0, atol=1e-12, err_msg=f"joint{k + 1}")
        np.testing.assert_allclose(oMi.translation, POINTS_Q0[k], rtol=0, atol=1e-12)


def test_inertial_parameters_at_q0(robot):
    model, data = robot
    pin.forwardKinematics(model, data, _q(model, Q0_JOINTS))
    for k in range(8):
        j = k + 1
        oMi, body = data.oMi[j], model.inertias[j]
        assert body.mass == pytest.approx(MASSES[k])
        np.testing.assert_allclose(oMi.act(body.lever), COMS_Q0[k], rtol=0, atol=1e-12)
        inertia_world = oMi.rotation @ body.inertia @ oMi.rotation.T
        np.testing.assert_allclose(inertia_world, np.diag(INERTIAS_Q0[k]), rtol=0, atol=1e-12)


def test_total_mass(robot):
    model, _ = robot
    # 300 kg base + 66 kg arm (10+8+14+12+8+6+8), the tabled masses
    assert pin.computeTotalMass(model) == pytest.approx(366.0)
    assert pin.computeTotalMass(model) == pytest.approx(MASSES.sum())


def test_mujoco_loads_urdf():
    mujoco = pytest.importorskip("mujoco")
    model = mujoco.MjModel.from_xml_string(URDF.read_text())
    data = mujoco.MjData(model)
    assert model.nq == 7  # MuJoCo welds the URDF root (base_link) to the world
    assert model.body_mass.sum() == pytest.approx(MASSES.sum())
    data.qpos[model.joint("joint2").qposadr[0]] = -np.pi / 2
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.xpos[model.body("tcp").id], TCP_Q0, rtol=0, atol=1e-9)
    data.qpos[:] = 0.0
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.xpos[model.body("tcp").id], TCP_ZERO, rtol=0, atol=1e-9)
