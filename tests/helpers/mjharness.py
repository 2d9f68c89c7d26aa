"""MuJoCo as an independent physics engine for cross-checking spacearm (test-side tooling).

Conventions verified (see tests/crosscheck/test_mjharness.py, which checks each numerically):

* Base pose. ``mujoco_model_from_urdf`` gives the URDF root ``base_link`` a free joint located at
  the *body frame origin*; the MuJoCo body frame of every link is the URDF link frame (the
  inertial frame is separate: ``body_ipos``/``body_iquat``, and ``compiler.alignfree`` is off so
  the free body is *not* re-centred on its CoM). Hence ``data.xpos[base] == qpos[0:3]`` is the
  URDF base-link origin, and ``qpos[3:7]`` is its orientation quaternion (w, x, y, z), world
  from body.
* Free-joint velocity. ``qvel[0:3]`` is the linear velocity of the base *frame origin* in *world*
  axes (it is the time derivative of ``qpos[0:3]``); ``qvel[3:6]`` is the angular velocity in the
  *local base-body* axes, omega_local = R^T omega_world (MuJoCo issues #243, #691: "rotational
  velocities of a free joint are in the local frame"). ``qacc`` lives in the same space:
  ``qacc[0:3]`` = world-frame acceleration of the base origin, ``qacc[3:6]`` = R^T d(omega_world)/dt
  (d/dt(R^T w) = R^T dw/dt since R^T-dot w = -R^T (w x w) = 0).
* Hinge joints ``joint1..N`` are created in URDF order, with the URDF axes (child-frame axes).
* ``data.cvel`` is [rot, lin] at the CoM of the world body's subtree (``subtree_com[0]``), world
  axes; ``mj_objectVelocity(..., mjOBJ_BODY, ...)`` gives [rot, lin] at the body CoM ``xipos``.
* ``data.subtree_linvel[b]`` is the velocity of the subtree CoM of body b (world axes) and
  ``data.subtree_angmom[b]`` the angular momentum of that subtree about its own subtree CoM
  ``subtree_com[b]`` (world axes); both are filled by ``mj_subtreeVel``.

The model has zero gravity, no contacts, no joint limits (``mjDSBL_CONSTRAINT``), zero
damping/armature/frictionloss/stiffness, and uses the RK4 integrator.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

__all__ = [
    "mujoco_model_from_urdf",
    "base_body_id",
    "hinge_joint_ids",
    "set_state",
    "get_state",
    "total_momentum_world",
    "total_momentum_world_subtree",
    "total_momentum_world_bodies",
    "arm_momentum_scale",
    "ee_position",
    "joint_accelerations",
    "kinetic_energy",
    "pinocchio_q_v",
    "quat_to_matrix",
]

BASE_BODY = "base_link"

# Compiler settings that keep the URDF's inertias exactly as written.
_COMPILER_BLOCK = (
    "<mujoco><compiler fusestatic=\"false\" discardvisual=\"true\" inertiafromgeom=\"false\" "
    "balanceinertia=\"false\" boundmass=\"0\" boundinertia=\"0\" alignfree=\"false\" "
    "strippath=\"false\"/></mujoco>"
)


def quat_to_matrix(quat_wxyz) -> np.ndarray:
    """Rotation matrix (world from body) of a unit quaternion (w, x, y, z)."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat_wxyz, dtype=float))
    return mat.reshape(3, 3)


def _urdf_joints(urdf_text: str) -> list[tuple[str, np.ndarray]]:
    """(name, unit axis) of every non-fixed URDF joint, in document order."""
    root = ET.fromstring(urdf_text)
    out = []
    for j in root.iter("joint"):
        if j.get("type") == "fixed":
            continue
        ax = j.find("axis")
        axis = np.array([1.0, 0.0, 0.0]) if ax is None else np.array(
            [float(x) for x in ax.get("xyz").split()]
        )
        out.append((j.get("name"), axis / np.linalg.norm(axis)))
    return out


def _with_compiler_block(urdf_text: str) -> str:
    """Replace/insert the URDF ``<mujoco>`` extension block with the settings above."""
    text = re.sub(r"<mujoco>.*?</mujoco>", "", urdf_text, flags=re.S)
    m = re.search(r"<robot\b[^>]*>", text)
    if m is None:
        raise ValueError("not a URDF: no <robot> element")
    return text[: m.end()] + "\n  " + _COMPILER_BLOCK + text[m.end():]


def mujoco_model_from_urdf(urdf_text: str, base: str = BASE_BODY) -> mujoco.MjModel:
    """Compile a URDF into a free-floating, zero-gravity, constraint-free MuJoCo model.

    The root link ``base`` (default ``base_link``) gets a free joint (at its frame origin);
    inertias are taken
    verbatim from the URDF (no fusing, no inertia from geometry, no balancing or bounds).
    Joint names/order/axes are checked against the URDF's.
    """
    spec = mujoco.MjSpec.from_string(_with_compiler_block(urdf_text))
    c = spec.compiler
    c.fusestatic = False
    c.discardvisual = True
    c.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    c.balanceinertia = False
    c.boundmass = 0.0
    c.boundinertia = 0.0
    c.alignfree = False

    root = base
    base = spec.body(root)
    if base is None or base.parent.name != "world":
        raise ValueError(f"URDF root link must be {root!r}")
    if any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in spec.joints):
        raise ValueError("URDF already has a free joint")
    fj = base.add_freejoint()
    fj.name = "base_free"

    for j in spec.joints:
        j.damping = np.zeros_like(np.asarray(j.damping))
        j.armature = 0.0
        j.frictionloss = 0.0
        j.stiffness = np.zeros_like(np.asarray(j.stiffness))
        j.limited = mujoco.mjtLimited.mjLIMITED_FALSE
    opt = spec.option
    opt.gravity = [0.0, 0.0, 0.0]
    opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    opt.wind = [0.0, 0.0, 0.0]
    opt.density = 0.0
    opt.viscosity = 0.0

    model = spec.compile()
    _check_model(model, urdf_text)
    return model


def _check_model(model: mujoco.MjModel, urdf_text: str) -> None:
    if not (np.all(model.dof_damping == 0) and np.all(model.dof_armature == 0)
            and np.all(model.dof_frictionloss == 0) and np.all(model.jnt_stiffness == 0)):
        raise AssertionError("MuJoCo model has damping/armature/frictionloss/stiffness")
    if np.any(model.opt.gravity != 0):
        raise AssertionError("gravity not zero")
    if model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or model.jnt_bodyid[0] != base_body_id(
        model
    ):
        raise AssertionError("joint 0 must be the base free joint")
    if np.any(model.jnt_pos[0] != 0):
        raise AssertionError("free joint is not at the base frame origin")
    urdf = _urdf_joints(urdf_text)
    if model.njnt - 1 != len(urdf):
        raise AssertionError(f"joint count {model.njnt - 1} != URDF's {len(urdf)}")
    for k, (name, axis) in enumerate(urdf, start=1):
        jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, k)
        if jname != name:
            raise AssertionError(f"joint {k}: {jname!r} != URDF {name!r}")
        if model.jnt_type[k] != mujoco.mjtJoint.mjJNT_HINGE:
            raise AssertionError(f"joint {name} is not a hinge")
        if np.max(np.abs(model.jnt_axis[k] - axis)) > 1e-12 or np.any(model.jnt_pos[k] != 0):
            raise AssertionError(f"joint {name}: axis/pos differ from the URDF")
        if model.jnt_qposadr[k] != 7 + (k - 1) or model.jnt_dofadr[k] != 6 + (k - 1):
            raise AssertionError("unexpected qpos/dof layout")


def base_body_id(model: mujoco.MjModel) -> int:
    """The body of the free joint (joint 0)."""
    return int(model.jnt_bodyid[0])


def hinge_joint_ids(model: mujoco.MjModel) -> np.ndarray:
    """Joint ids of the hinges (chain order; joint 0 is the base free joint)."""
    return np.arange(1, model.njnt)


def _hinge_adrs(model):
    ids = hinge_joint_ids(model)
    return model.jnt_qposadr[ids], model.jnt_dofadr[ids]


def set_state(model: mujoco.MjModel, data: mujoco.MjData, state: dict) -> None:
    """Write a project state dict into ``data.qpos``/``data.qvel`` and run ``mj_forward``."""
    quat = np.asarray(state["base_quat_wxyz"], dtype=float)
    quat = quat / np.linalg.norm(quat)
    R = quat_to_matrix(quat)
    qadr, dadr = _hinge_adrs(model)
    data.qpos[0:3] = state["base_pos_world"]
    data.qpos[3:7] = quat
    data.qpos[qadr] = state["q"]
    data.qvel[0:3] = state["base_vel_world"]  # origin velocity, world axes
    data.qvel[3:6] = R.T @ np.asarray(state["base_omega_world"], dtype=float)  # local axes
    data.qvel[dadr] = state["dq"]
    data.qfrc_applied[:] = 0.0
    data.xfrc_applied[:] = 0.0
    mujoco.mj_forward(model, data)


def get_state(model: mujoco.MjModel, data: mujoco.MjData) -> dict:
    """Inverse of :func:`set_state` (quaternion returned normalised, as stored)."""
    quat = np.array(data.qpos[3:7], dtype=float)
    quat /= np.linalg.norm(quat)
    R = quat_to_matrix(quat)
    qadr, dadr = _hinge_adrs(model)
    return {
        "base_pos_world": np.array(data.qpos[0:3]),
        "base_quat_wxyz": quat,
        "base_vel_world": np.array(data.qvel[0:3]),
        "base_omega_world": R @ np.array(data.qvel[3:6]),
        "q": np.array(data.qpos[qadr]),
        "dq": np.array(data.qvel[dadr]),
    }


def _body_velocities(model, data):
    """Per body (world axes): angular velocity w_i and velocity v_i of its CoM ``xipos``."""
    w = np.zeros((model.nbody, 3))
    v = np.zeros((model.nbody, 3))
    res = np.zeros(6)
    for b in range(1, model.nbody):
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)
        w[b], v[b] = res[:3], res[3:]
    return w, v


def _body_inertia_world(model, data, b):
    R = data.ximat[b].reshape(3, 3)
    return R @ np.diag(model.body_inertia[b]) @ R.T


def total_momentum_world_bodies(model, data):
    """(P, L_about_CoM) summed body by body from ``mj_objectVelocity`` (needs ``mj_forward``)."""
    w, v = _body_velocities(model, data)
    m = model.body_mass
    com = (m[1:, None] * data.xipos[1:]).sum(0) / m[1:].sum()
    P = (m[:, None] * v).sum(0)
    L = np.zeros(3)
    for b in range(1, model.nbody):
        L += _body_inertia_world(model, data, b) @ w[b]
        L += m[b] * np.cross(data.xipos[b] - com, v[b])
    return P, L


def total_momentum_world_subtree(model, data):
    """(P, L_about_CoM) from ``mj_subtreeVel`` of the base body (the whole robot)."""
    mujoco.mj_subtreeVel(model, data)
    b = base_body_id(model)
    return (
        model.body_subtreemass[b] * np.array(data.subtree_linvel[b]),
        np.array(data.subtree_angmom[b]),
    )


def total_momentum_world(model, data):
    """Total linear momentum P (world) and angular momentum about the system CoM (world axes).

    Computed from MuJoCo's subtree quantities and cross-checked against a per-body sum; the two
    must agree (else AssertionError). Requires the kinematics of ``data`` to be current
    (:func:`set_state` runs ``mj_forward``).
    """
    P1, L1 = total_momentum_world_subtree(model, data)
    P2, L2 = total_momentum_world_bodies(model, data)
    scale = 1.0 + np.linalg.norm(P1) + np.linalg.norm(L1)
    if np.linalg.norm(P1 - P2) > 1e-11 * scale or np.linalg.norm(L1 - L2) > 1e-11 * scale:
        raise AssertionError(f"momentum methods disagree: {P1} {P2} {L1} {L2}")
    return P1, L1


def arm_momentum_scale(model, data) -> float:
    """Sum over non-base bodies of |m v| + |I w + m rho x v| with the base held at rest.

    v, w are the CoM velocity / angular velocity produced by the joint rates alone (base twist
    zeroed), rho the body CoM relative to the system CoM. A normaliser for momentum residuals.
    ``data`` is not modified.
    """
    d = mujoco.MjData(model)
    d.qpos[:] = data.qpos
    d.qvel[:] = data.qvel
    d.qvel[0:6] = 0.0
    mujoco.mj_forward(model, d)
    w, v = _body_velocities(model, d)
    m = model.body_mass
    com = (m[1:, None] * d.xipos[1:]).sum(0) / m[1:].sum()
    base = base_body_id(model)
    total = 0.0
    for b in range(1, model.nbody):
        if b == base:
            continue
        p = m[b] * v[b]
        h = _body_inertia_world(model, d, b) @ w[b] + np.cross(d.xipos[b] - com, p)
        total += np.linalg.norm(p) + np.linalg.norm(h)
    return float(total)


def ee_position(model, data, body_name: str = "ee_link") -> np.ndarray:
    """World position of a body's frame origin (runs ``mj_kinematics``)."""
    mujoco.mj_kinematics(model, data)
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    if b < 0:
        raise KeyError(body_name)
    return np.array(data.xpos[b])


def joint_accelerations(model, data, tau) -> dict:
    """Forward dynamics with joint torques ``tau`` (chain order) and zero base wrench.

    Sets ``data.qfrc_applied`` (hinge dofs = tau, rest 0) and runs ``mj_forward``. Returns
    ``qacc`` (full MuJoCo vector), ``base_acc_world`` (qacc[0:3]: world-frame acceleration of the
    base origin), ``base_alpha_world`` (R qacc[3:6]: d omega_world / dt, world axes),
    ``base_alpha_local`` (qacc[3:6]) and ``ddq`` (hinge accelerations).
    """
    _, dadr = _hinge_adrs(model)
    data.qfrc_applied[:] = 0.0
    data.qfrc_applied[dadr] = np.asarray(tau, dtype=float)
    mujoco.mj_forward(model, data)
    R = quat_to_matrix(data.qpos[3:7] / np.linalg.norm(data.qpos[3:7]))
    qacc = np.array(data.qacc)
    return {
        "qacc": qacc,
        "base_acc_world": qacc[0:3].copy(),
        "base_alpha_local": qacc[3:6].copy(),
        "base_alpha_world": R @ qacc[3:6],
        "ddq": qacc[dadr].copy(),
    }


def kinetic_energy(model, data) -> float:
    """0.5 qvel^T M qvel with the dense mass matrix (needs ``mj_forward``)."""
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    return float(0.5 * data.qvel @ M @ data.qvel)


def pinocchio_q_v(state: dict):
    """Pinocchio free-flyer (q, v) of a state: q = [pos, qx, qy, qz, qw, joints],
    v = [R^T v_origin_world, R^T omega_world, dq] (LOCAL twist of the base origin)."""
    w, x, y, z = np.asarray(state["base_quat_wxyz"], dtype=float) / np.linalg.norm(
        state["base_quat_wxyz"]
    )
    R = quat_to_matrix([w, x, y, z])
    q = np.concatenate([state["base_pos_world"], [x, y, z, w], state["q"]])
    v = np.concatenate(
        [R.T @ np.asarray(state["base_vel_world"]), R.T @ np.asarray(state["base_omega_world"]),
         state["dq"]]
    )
    return q, v
