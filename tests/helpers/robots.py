"""Robots and scenarios the tests share: the shipped robot and random ones, states from the
dictionaries of :func:`helpers.robotgen.random_state`, short scenarios on random robots."""

from __future__ import annotations

from pathlib import Path

from helpers.robotgen import random_robot_urdf
from spacearm.model.robot import SpaceRobot, State

#: Seeds of the random robots the momentum tests use.
SEEDS = [0, 1, 2, 3, 4, 5]


def random_robot(seed: int, n: int = 7) -> SpaceRobot:
    return SpaceRobot(random_robot_urdf(seed, n_joints=n), source=f"random:{seed}",
                      ee_link="ee_link")


def robots():
    """(name, robot): the shipped zhou2017, then one random robot per seed of SEEDS."""
    yield "zhou2017", SpaceRobot.builtin("zhou2017")
    for seed in SEEDS:
        yield f"random{seed}", random_robot(seed)


def state_from(robot: SpaceRobot, d: dict) -> State:
    """A State from a :func:`~helpers.robotgen.random_state` dictionary."""
    return robot.state(q=d["q"], dq=d["dq"], base_pos_world=d["base_pos_world"],
                       base_quat_wxyz=d["base_quat_wxyz"], base_vel_world=d["base_vel_world"],
                       base_omega_world=d["base_omega_world"])


def write_random_scenario(directory: Path, seed: int, n: int) -> Path:
    """A short kinematic scenario on a random robot (URDF written beside it)."""
    urdf = directory / f"random-{seed}-{n}.urdf"
    urdf.write_text(random_robot_urdf(seed, n_joints=n), encoding="utf-8")
    path = directory / f"random-{seed}-{n}.toml"
    path.write_text(
        f"""[robot]
urdf = "{urdf.as_posix()}"
ee_link = "ee_link"
q0_deg = [{", ".join(["0"] * n)}]
joint_rate_limit_rad_s = 2.0

[task]
duration_s = 2.0
ramp_s = 0.5
ee_displacement_mm = [10.0, 10.0, 10.0]
base_attitude_deg = [1.0, 1.0, 0.0]

[planner]
algorithm = "tprns"
""",
        encoding="utf-8",
    )
    return path
