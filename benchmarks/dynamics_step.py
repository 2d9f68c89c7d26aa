"""Benchmark: one 1 ms forward-dynamics step of the free-floating robot, ours against MuJoCo.

Ours: :class:`spacearm.plant.dynamics.FreeFloatingDynamics` (4 ABA + 5 exponentials, CF4), in
Pinocchio coordinates (``advance``), with a world base wrench, and on a ``State`` in place
(``step``: converts both ways). MuJoCo: ``mj_step`` with the RK4 integrator at 1 ms on the same
URDF (``tests/helpers/mjharness.py``). Also the computed-torque law and the joint servo. Median over
``--steps`` (>= 5000) timed calls each; the machine is shared, so ratios matter more than
absolute numbers. Last line: ``dynamics_step median_us=X mujoco_median_us=Y ratio=Y/X`` (ours
the C++ step when built). ``--quick``: 1000 calls each.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "helpers"))

import mujoco  # noqa: E402
from mjharness import mujoco_model_from_urdf, set_state  # noqa: E402

from spacearm.control.computed_torque import ComputedTorque  # noqa: E402
from spacearm.control.servo import JointServo  # noqa: E402
from spacearm.model.robot import SpaceRobot  # noqa: E402
from spacearm.plant.dynamics import FreeFloatingDynamics  # noqa: E402


def _median_us(fn, args: tuple, steps: int) -> float:
    times = np.empty(steps)
    clock = time.perf_counter_ns
    for _ in range(min(500, steps)):  # warm up
        fn(*args)
    for i in range(steps):
        t0 = clock()
        fn(*args)
        times[i] = clock() - t0
    return float(np.median(times)) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--robot", default="zhou2017")
    ap.add_argument("--quick", action="store_true", help="1000 calls: check that it runs")
    args = ap.parse_args()
    steps = 1000 if args.quick else max(5000, args.steps)
    robot = SpaceRobot.builtin(args.robot)
    n = robot.n
    rng = np.random.default_rng(0)
    state = robot.state(dq=rng.normal(0.0, 0.05, n))
    robot.workspace().zero_momentum_state(state)
    tau = 0.01 * np.array(robot.effort_limits) * rng.uniform(-1.0, 1.0, n)
    F_b = np.array([1.0, -2.0, 0.5, 0.1, 0.2, -0.1])

    dyn = FreeFloatingDynamics(robot, dt=1e-3)
    dyn.set_state(state)
    ours = _median_us(dyn.advance, (tau,), steps)
    ours_fb = _median_us(dyn.advance, (tau, F_b), steps)
    s = state.copy()
    ours_state = _median_us(dyn.step, (s, tau), steps)

    from spacearm.plant import dynamics_native

    fast = None
    if dynamics_native.AVAILABLE:  # the C++ path the simulators use when it is built
        fdyn = dynamics_native.FastFreeFloatingDynamics(robot, dt=1e-3)
        fdyn.set_state(state)
        fast = _median_us(fdyn.advance, (tau,), steps)

    model = mujoco_model_from_urdf(robot.urdf_text)
    model.opt.timestep = 1e-3
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    data = mujoco.MjData(model)
    set_state(
        model,
        data,
        {
            "base_pos_world": state.base_pos_world,
            "base_quat_wxyz": state.base_quat_wxyz,
            "base_vel_world": state.base_vel_world,
            "base_omega_world": state.base_omega_world,
            "q": state.q,
            "dq": state.dq,
        },
    )
    data.qfrc_applied[6:] = tau
    mj = _median_us(mujoco.mj_step, (model, data), steps)

    ct = ComputedTorque(robot, kp=100.0, kd=20.0)
    q_ref = np.array(robot.q0)
    z = np.zeros(n)
    ct_pin = _median_us(ct.torque_pin, (dyn.q_pin, dyn.v_pin, q_ref, z, z), steps)
    ct_state = _median_us(ct.torque, (state, q_ref, z, z), steps)
    servo = JointServo.for_robot(robot)
    sv = _median_us(servo.step, (state.q, state.dq, q_ref, z, z), steps)

    print(f"robot {robot.name} (n={n}), dt = 1 ms, median of {steps} calls")
    print(f"ours  advance (Pinocchio q, v)     median_us={ours:.2f}")
    print(f"ours  advance with base wrench     median_us={ours_fb:.2f}")
    print(f"ours  step (State in place)        median_us={ours_state:.2f}")
    print(f"mujoco mj_step RK4                 median_us={mj:.2f}  ours/mujoco={ours / mj:.2f}")
    if fast is not None:
        print(f"ours  advance, C++ path (_pinfast) median_us={fast:.2f}  ours/mujoco="
              f"{fast / mj:.2f}")
    print(f"computed torque (Pinocchio q, v)   median_us={ct_pin:.2f}")
    print(f"computed torque (State)            median_us={ct_state:.2f}")
    print(f"joint servo step                   median_us={sv:.2f}")
    best = ours if fast is None else fast
    print(f"dynamics_step median_us={best:.2f} mujoco_median_us={mj:.2f} "
          f"ratio={mj / best:.2f}")


if __name__ == "__main__":
    main()
