"""The momentum quantities in one C++ pass (``spacearm.native._pinfast.Momentum``: Pinocchio's
C++ ``computeCentroidalMap`` and the C kernel ``sa_momentum``) against the kernel path
(Pinocchio's Python bindings, ``sa_momentum`` through ctypes) bit for bit, and against the
numpy reference (:func:`spacearm.model.momentum.compute_numpy`) to rounding; on the shipped
robot, random robots and a real arm, at random states."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers.robotgen import random_robot_urdf

from spacearm.model import momentum
from spacearm.model.momentum import Workspace, compute_numpy
from spacearm.model.robot import SpaceRobot
from spacearm.native import kernels

NATIVE_REQUIRED = (momentum._Momentum is not None and kernels.lib is not None,
                   "spacearm.native._pinfast (Momentum) and spacearm.native._kernels")
OUT = momentum._OUTPUTS
ROOT = Path(__file__).resolve().parents[2]


def _states(robot: SpaceRobot, count: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        s = robot.state(q=rng.uniform(-np.pi, np.pi, robot.n))
        s.base_pos_world[:] = rng.normal(size=3)
        qq = rng.normal(size=4)
        s.base_quat_wxyz[:] = qq / np.linalg.norm(qq)
        s.dq[:] = rng.normal(size=robot.n)  # ignored: only the pose counts
        yield s


def _kernel_path_with_jacobians(ws: Workspace, state) -> None:
    """The kernel path as it was before the C++ pass: computeJointJacobians, then
    computeCentroidalMap (which rewrites J and oMi), then sa_momentum."""
    np.copyto(ws._x, state.x)
    kernels.lib.sa_fill_qpin(*ws._fill_args)
    pin.computeJointJacobians(ws.model, ws.data, ws.q_pin)
    pin.computeCentroidalMap(ws.model, ws.data, ws.q_pin)
    kernels.lib.sa_momentum(*ws._mom_args)


def _robots():
    yield SpaceRobot.builtin("zhou2017")
    for seed in (1, 4, 9):
        yield SpaceRobot(random_robot_urdf(seed, 3 + seed % 5), source=f"random{seed}")


@pytest.mark.parametrize("robot", list(_robots()), ids=lambda r: f"{r.name}-n{r.n}")
def test_native_equals_kernel_path_bit_for_bit(robot):
    nat = Workspace(robot)
    ker = Workspace(robot, use_native="kernels")
    old = Workspace(robot, use_native="kernels")
    assert (nat.impl, ker.impl) == ("pinfast", "kernels")
    assert nat.uses_native and ker.uses_native
    for s in _states(robot, 300, robot.n):
        assert nat.compute(s) is nat
        ker.compute(s)
        _kernel_path_with_jacobians(old, s)
        for name in OUT:
            a, b, c = getattr(nat, name), getattr(ker, name), getattr(old, name)
            assert np.array_equal(a, b), f"{name}: native != kernels"
            assert np.array_equal(a, c), f"{name}: native != kernels with computeJointJacobians"
        assert np.array_equal(nat._x, s.x)


@pytest.mark.parametrize("robot", list(_robots()), ids=lambda r: f"{r.name}-n{r.n}")
def test_native_equals_numpy_reference(robot):
    nat = Workspace(robot)
    ref = Workspace(robot, use_native=False)
    assert ref.impl == "numpy"
    for s in _states(robot, 100, 7):
        nat.compute(s)
        compute_numpy(ref, s)
        for name in OUT:
            a, b = getattr(nat, name), getattr(ref, name)
            scale = max(float(np.abs(b).max()), 1.0)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale, err_msg=name)


def test_panda_on_its_satellite():
    """A real arm (example-robot-data's Panda on the shipped satellite wrapper)."""
    from spacearm.config.scenario import load_scenario

    robot = load_scenario(ROOT / "scenarios" / "panda-on-satellite.toml").build_robot()
    nat, ker = Workspace(robot), Workspace(robot, use_native="kernels")
    for s in _states(robot, 100, 3):
        nat.compute(s)
        ker.compute(s)
        for name in OUT:
            assert np.array_equal(getattr(nat, name), getattr(ker, name)), name


def test_bad_inputs_refused():
    robot = SpaceRobot.builtin("zhou2017")
    ws = Workspace(robot)
    with pytest.raises(ValueError, match="elements"):
        ws.pinfast.compute(np.zeros(5))
    with pytest.raises(TypeError):
        ws.pinfast.compute(np.zeros(13 + 2 * robot.n, dtype=np.float32))
    with pytest.raises(ValueError, match="use_native='fast'"):
        Workspace(robot, use_native="fast")
