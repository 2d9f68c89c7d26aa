"""Benchmark: the closed loop of example 1 (planner at 100 Hz, servo and CF4 dynamics at 1 kHz)
against MuJoCo stepping the same model with RK4 at 1 ms in the same run (the reference for one
bare dynamics step).

Ours is the offline dynamic simulation (``spacearm simulate --dynamic`` without writing a log):
the three tasks in order on the in-process bus, a log row assembled every control cycle, the
run's summary. With the C++ extension the whole loop runs in C++ (``Loop.run``: dynamics,
central task, servo, rows), Python only between batches of rows. Two figures per step:

* steady state (the ratio that counts): the cost of 10 more simulated seconds, i.e. the wall
  time of the run with ``task.hold_s = 10`` minus that of the run without, over the 10,000
  extra steps (the set-up - loading the robot, building the controllers - cancels out);
* whole run: the wall time of the 10 s run, set-up included, over its 10,000 steps.

MuJoCo: ``mj_step`` with the RK4 integrator, constraints and contacts off (there are none)
and no energy computation, called from Python in a loop (``tests/helpers/mjharness.py``
builds the model from the same URDF), after 200 warm-up steps. Times are this thread's CPU
time (``time.thread_time``: the machine is shared, and time spent running other programs is
not ours; both sides run in this one thread), each measurement repeated ``--repeat`` times,
alternating ours and MuJoCo, the best of each kept; the wall-clock figures are printed too.
Last line: ``simulation_speed ours_us_per_step=X mujoco_us_per_step=Y ratio=Z``
(``ratio`` = MuJoCo's time over ours, steady state: above 1 means ours is faster). ``--quick``:
1 s runs, once, only to show that it runs.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "helpers"))

import mujoco  # noqa: E402
from mjharness import mujoco_model_from_urdf, set_state  # noqa: E402

from spacearm.config.scenario import load_scenario  # noqa: E402
from spacearm.runners.dynamic import TaskSet, simulate_dynamic  # noqa: E402

clock = time.thread_time  # CPU time of this thread (see the module doc)


def run_ours(scen, robot) -> tuple[float, float]:
    """(CPU, wall) seconds of one offline run."""
    w0, t0 = time.perf_counter(), clock()
    res = simulate_dynamic(scen, None, robot=robot)
    t, w = clock() - t0, time.perf_counter() - w0
    assert res.status in ("met", "missed"), res.reason  # ran to its end
    return t, w


def mujoco_stepper(urdf: str, robot):
    m = mujoco_model_from_urdf(urdf)
    m.opt.timestep = 1e-3
    m.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_ENERGY)  # the bare step
    d = mujoco.MjData(m)
    s = robot.state()
    set_state(m, d, {k: getattr(s, k).copy() for k in (
        "base_pos_world", "base_quat_wxyz", "base_vel_world", "base_omega_world", "q", "dq")})
    hinge = [m.jnt_dofadr[m.joint(name).id] for name in robot.joint_names]
    d.qfrc_applied[hinge] = 0.1
    step = mujoco.mj_step
    for _ in range(200):
        step(m, d)

    def run(steps: int) -> float:
        t0 = clock()
        for _ in range(steps):
            step(m, d)
        return clock() - t0

    return run


def bare_cf4(robot, dt: float, steps: int) -> float | None:
    """Our dynamics alone (the C++ CF4 step, ``steps`` of them in one call): the floor of the
    closed loop, which adds the controllers, the servo and the rows to it. None without
    the extension."""
    import numpy as np

    from spacearm.plant import dynamics_native

    if not dynamics_native.AVAILABLE:
        return None
    dyn = dynamics_native.FastFreeFloatingDynamics(robot, dt=dt)
    dyn.set_state(robot.state())
    tau = np.full(robot.n, 0.1)
    t0 = clock()
    dyn._eng.advance(dyn._q, dyn._v, tau, dt, steps, None)
    return (clock() - t0) / steps


def native_loop_used(scen, robot) -> bool:
    seen = []
    orig = TaskSet.start

    def start(self, state0):
        r = orig(self, state0)
        seen.append(self.native_loop)
        return r

    TaskSet.start = start
    try:
        short = replace(scen, task=replace(scen.task, duration_s=0.2, ramp_s=0.05, hold_s=0.0))
        simulate_dynamic(short, None, robot=robot)
    finally:
        TaskSet.start = orig
    return bool(seen and seen[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper-example1.toml"))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="1 s runs, once: check that it runs")
    args = ap.parse_args()
    scen = load_scenario(args.scenario)
    if args.quick:
        args.repeat = 1
        scen = replace(scen, task=replace(scen.task, duration_s=1.0, ramp_s=0.25))
    robot = scen.build_robot()
    extra_s = scen.task.total_s
    longer = replace(scen, task=replace(scen.task, hold_s=scen.task.hold_s + extra_s))
    dt = scen.simulation.dynamics_dt_s
    steps = int(round(scen.task.total_s / dt))
    extra = int(round(extra_s / dt))
    mj = mujoco_stepper(robot.urdf_text, robot)
    print(f"ours: {'the C++ loop (Loop.run)' if native_loop_used(scen, robot) else 'Python tasks'}"
          f"; {steps} steps of {dt * 1e3:g} ms, then {extra} more (hold)")
    base, more, theirs, cf4, walls = [], [], [], [], []
    for _ in range(args.repeat):
        t, w = run_ours(scen, robot)
        base.append(t)
        theirs.append(mj(steps) / steps)
        t2, w2 = run_ours(longer, robot)
        more.append(t2)
        walls.append((w, w2))
        theirs.append(mj(steps) / steps)
        c = bare_cf4(robot, dt, steps)
        if c is not None:
            cf4.append(c)
        print(f"ours {t:.3f} s CPU ({w:.3f} s wall) for {scen.task.total_s:g} s simulated, "
              f"{t2:.3f} s ({w2:.3f} s) for {longer.task.total_s:g} s; mujoco "
              f"{theirs[-1] * steps:.3f} s for {steps} bare RK4 steps", flush=True)
    whole = min(base) / steps
    steady = max(min(more) - min(base), 1e-9) / extra
    m = min(theirs)
    print(f"per step: ours {steady * 1e6:.2f} us steady state ({whole * 1e6:.2f} us whole run, "
          f"set-up included), mujoco {m * 1e6:.2f} us (bare RK4 step)")
    if cf4:
        print(f"ours without the controllers (the bare C++ CF4 step, 4 ABA): "
              f"{min(cf4) * 1e6:.2f} us; the loop adds {(steady - min(cf4)) * 1e6:.2f} us per "
              f"step (the central cycle every {scen.planner.dt_s / dt:g} steps, servo, rows)")
    print(f"simulation realtime_factor={scen.task.total_s / min(w for w, _ in walls):.1f} "
          f"(wall) whole_run_ratio={m / whole:.2f}")
    print(f"simulation_speed ours_us_per_step={steady * 1e6:.2f} "
          f"mujoco_us_per_step={m * 1e6:.2f} ratio={m / steady:.2f}")


if __name__ == "__main__":
    main()
