"""Random free-floating serial robots (URDF text) and random states, for cross-engine tests.

``random_robot_urdf(seed, n_joints, mesh)`` builds a satellite base ``base_link`` with a serial
chain ``link1..linkN`` on revolute joints ``joint1..jointN`` (arbitrary unit axes, arbitrary joint
origins) and a massless ``ee_link`` on the fixed joint ``ee_joint``. All inertias are SPD and
satisfy the triangle inequalities (they are built from positive second moments of mass), and are
written as full tensors in randomly rotated inertial frames with random CoM offsets.

Every number is written with 17 significant digits so that every parser reads the same doubles.
The output is deterministic for a given seed (``numpy.random.default_rng(seed)``).

With ``mesh=True`` every massive link also gets ``<visual>`` and ``<collision>`` primitive
geometry (box / cylinder / sphere) whose implied mass properties deliberately disagree with the
``<inertial>`` block: a consumer that recomputes inertias from geometry, or lets geometry add mass,
is caught by the mass / energy / momentum cross-checks. (No mesh *files* are referenced, so the
URDF stays self-contained.) The geometry uses a separate random stream, so ``mesh=True`` yields
exactly the same kinematics and mass model as ``mesh=False`` for the same seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["random_robot_urdf", "random_scenario", "random_state", "random_rotation",
           "rpy_from_matrix"]


def _f(x: float) -> str:
    return format(float(x), ".17g")


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly random rotation matrix (from a uniformly random unit quaternion)."""
    qv = rng.normal(size=4)
    w, x, y, z = qv / np.linalg.norm(qv)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rpy_from_matrix(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def _random_inertia(rng: np.random.Generator, mass: float, size_lo: float, size_hi: float):
    """Full SPD inertia tensor (about the CoM) obeying the triangle inequalities.

    Built as I = R diag(s2+s3, s1+s3, s1+s2) R^T from positive second moments s_k = m c_k^2,
    so every principal moment is a sum of two positive numbers and any two exceed the third.
    """
    c = rng.uniform(size_lo, size_hi, size=3)
    s = mass * c**2
    principal = np.array([s[1] + s[2], s[0] + s[2], s[0] + s[1]])
    R = random_rotation(rng)
    inertia = R @ np.diag(principal) @ R.T
    return 0.5 * (inertia + inertia.T)


def _inertial_xml(rng, mass, com_box, size_lo, size_hi, indent="    ") -> str:
    com = rng.uniform(-com_box, com_box, size=3)
    rpy = rng.uniform(-np.pi, np.pi, size=3)  # random inertial frame orientation
    inertia = _random_inertia(rng, mass, size_lo, size_hi)
    return (
        f"{indent}<inertial>\n"
        f'{indent}  <origin xyz="{_vec(com)}" rpy="{_vec(rpy)}"/>\n'
        f'{indent}  <mass value="{_f(mass)}"/>\n'
        f'{indent}  <inertia ixx="{_f(inertia[0, 0])}" ixy="{_f(inertia[0, 1])}" '
        f'ixz="{_f(inertia[0, 2])}" iyy="{_f(inertia[1, 1])}" iyz="{_f(inertia[1, 2])}" '
        f'izz="{_f(inertia[2, 2])}"/>\n'
        f"{indent}</inertial>\n"
    )


def _geometry_xml(rng, indent="    ") -> str:
    """A visual and a collision element with random primitive shapes (mass-inconsistent)."""
    out = []
    for tag in ("visual", "collision"):
        kind = rng.integers(3)
        if kind == 0:
            geo = f'<box size="{_vec(rng.uniform(0.05, 0.6, size=3))}"/>'
        elif kind == 1:
            geo = (
                f'<cylinder radius="{_f(rng.uniform(0.03, 0.2))}" '
                f'length="{_f(rng.uniform(0.1, 0.8))}"/>'
            )
        else:
            geo = f'<sphere radius="{_f(rng.uniform(0.05, 0.3))}"/>'
        out.append(
            f"{indent}<{tag}>\n"
            f'{indent}  <origin xyz="{_vec(rng.uniform(-0.2, 0.2, size=3))}" '
            f'rpy="{_vec(rng.uniform(-np.pi, np.pi, size=3))}"/>\n'
            f"{indent}  <geometry>{geo}</geometry>\n"
            f"{indent}</{tag}>\n"
        )
    return "".join(out)


def _random_offset(rng, lo=0.1, hi=1.0) -> np.ndarray:
    d = rng.normal(size=3)
    return d / np.linalg.norm(d) * rng.uniform(lo, hi)


def random_robot_urdf(seed: int, n_joints: int = 7, mesh: bool = False) -> str:
    """URDF text of a random free-floating serial robot (see module docstring)."""
    if n_joints < 1:
        raise ValueError("n_joints must be >= 1")
    rng = np.random.default_rng(seed)
    # Geometry draws from its own stream: mesh=True gives the same mass model as mesh=False.
    geo_rng = np.random.default_rng([seed, 1])
    parts = [f'<?xml version="1.0"?>\n<robot name="random_robot_{seed}_{n_joints}">\n']

    base_mass = rng.uniform(50.0, 600.0)
    parts.append('  <link name="base_link">\n')
    parts.append(_inertial_xml(rng, base_mass, 0.1, 0.2, 1.0))
    if mesh:
        parts.append(_geometry_xml(geo_rng))
    parts.append("  </link>\n")

    parent = "base_link"
    for i in range(1, n_joints + 1):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        xyz = _random_offset(rng)
        rpy = rng.uniform(-np.pi, np.pi, size=3)
        parts.append(
            f'  <joint name="joint{i}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n'
            f'    <child link="link{i}"/>\n'
            f'    <origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>\n'
            f'    <axis xyz="{_vec(axis)}"/>\n'
            f'    <limit lower="-3.14" upper="3.14" velocity="1.0" effort="100"/>\n'
            f"  </joint>\n"
        )
        mass = rng.uniform(1.0, 40.0)
        parts.append(f'  <link name="link{i}">\n')
        parts.append(_inertial_xml(rng, mass, 0.3, 0.03, 0.4))
        if mesh:
            parts.append(_geometry_xml(geo_rng))
        parts.append("  </link>\n")
        parent = f"link{i}"

    ee_xyz = _random_offset(rng, 0.05, 0.5)
    ee_rpy = rng.uniform(-np.pi, np.pi, size=3)
    parts.append(
        f'  <joint name="ee_joint" type="fixed">\n'
        f'    <parent link="{parent}"/>\n'
        f'    <child link="ee_link"/>\n'
        f'    <origin xyz="{_vec(ee_xyz)}" rpy="{_vec(ee_rpy)}"/>\n'
        f"  </joint>\n"
        f'  <link name="ee_link"/>\n'
    )
    parts.append("</robot>\n")
    return "".join(parts)


def random_state(rng: np.random.Generator, n: int) -> dict:
    """Random state dict in the project's conventions (world-frame base twist, wxyz quaternion).

    Position within 1 m of the origin, uniformly random unit quaternion, base linear and angular
    velocity of magnitude ~0.5 (m/s, rad/s), q ~ U[-pi, pi], dq ~ N(0, 0.5^2).
    """
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    if quat[0] < 0:
        quat = -quat

    def _dir(mag):
        d = rng.normal(size=3)
        return d / np.linalg.norm(d) * mag

    return {
        "base_pos_world": _dir(rng.uniform(0.0, 1.0)),
        "base_quat_wxyz": quat,
        "base_vel_world": _dir(0.5 * rng.uniform(0.5, 1.5)),
        "base_omega_world": _dir(0.5 * rng.uniform(0.5, 1.5)),
        "q": rng.uniform(-np.pi, np.pi, size=n),
        "dq": rng.normal(0.0, 0.5, size=n),
    }


def random_scenario(directory: Path, seed: int, *, name: str | None = None,
                    ee_displacement_mm=(20.0, -10.0, 15.0), base_attitude_deg=(1.0, -1.0, 0.5),
                    algorithm: str = "optimal") -> Path:
    """A scenario file ``NAME.toml`` (and its URDF) in ``directory`` (``name`` default
    ``random-SEED``): a 4 s task from q0 = (10, 20, ..., 70) deg on the random 7-joint robot of
    ``seed``; by default the global planner's random 7-DOF task
    (tests/integration/test_optimal.py, benchmarks/global_planner.py ``--random``)."""
    name = name or f"random-{seed}"
    urdf = directory / f"{name}.urdf"
    urdf.write_text(random_robot_urdf(seed, n_joints=7), encoding="utf-8")
    path = directory / f"{name}.toml"
    path.write_text(
        f"""[robot]
urdf = "{urdf.as_posix()}"
ee_link = "ee_link"
q0_deg = [10, 20, 30, 40, 50, 60, 70]

[task]
duration_s = 4.0
ramp_s = 1.0
ee_displacement_mm = [{", ".join(f"{v:.1f}" for v in ee_displacement_mm)}]
base_attitude_deg = [{", ".join(f"{v:.1f}" for v in base_attitude_deg)}]

[planner]
algorithm = "{algorithm}"
dt_s = 0.01
""", encoding="utf-8")
    return path
