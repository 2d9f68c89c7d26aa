"""Kinematic simulation under momentum conservation (paper sec. 2.1; notes E1, E15): zero
momentum for a start at rest, else the initial momentum (docs/paper-notes.md, "Nonzero
momentum").

The planners are continuous-time laws (``dq = planner(pose, t)``); the kinematic simulation
integrates that closed loop with RK4 at the control cycle ``dt``: every stage re-plans at the
stage's pose and time and takes the base twist from momentum conservation there (eq. 6). The
attitude increments go through the exponential map in world axes (a Runge-Kutta-Munthe-Kaas
step) and the quaternion is renormalised (notes E15). One log row per cycle, with the rates
planned at that row's instant. With ``mode="sampled"`` the rates planned at each cycle are
held over it instead (zero-order hold; the base twist still from momentum conservation at every
RK4 stage), as a sampled controller commands them; the dynamic simulation is sampled too.

Where the planning law is discontinuous (RNS and EJ crossing an algorithmic singularity, where
the planned rates flip sign within a cycle), the continuous integration slides along the
singular surface (the joints barely move while each row logs one side of the flip); the
sampled integration jumps across it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from spacearm.config.scenario import DEFAULT_MAX_JOINT_RATE
from spacearm.control.central import CentralController
from spacearm.errors import RunFailure
from spacearm.maths.attitude import quat_integrate
from spacearm.model.robot import State
from spacearm.runners.watch import HOLD_TOLERANCE_RAD, POSITION_TOLERANCE_RAD

#: The blow-up bound (rad/s) without a scenario: a joint rate beyond
#: ``simulation.max_joint_rate_rad_s`` stops the run with the reason.
MAX_JOINT_RATE = DEFAULT_MAX_JOINT_RATE


def limit_policy(stop: bool) -> str:
    """How a joint-limit failure came about, for the run's reason."""
    if stop:
        return (f'robot.on_joint_limit = "stop", tolerance {POSITION_TOLERANCE_RAD:g} rad')
    return (f'robot.on_joint_limit = "hold": a held joint may overshoot by at most '
            f"{HOLD_TOLERANCE_RAD:g} rad")


def rk4_zero_momentum(ws, state: State, dq: np.ndarray, dt: float,
                      P: np.ndarray | None = None, L: np.ndarray | None = None) -> None:
    """Advance ``state``'s pose by ``dt`` with the joint rates ``dq`` held (zero-order hold),
    the base twist from momentum conservation at every RK4 stage (eq. 6; world frame): the
    linear momentum ``P`` (kg m/s) and the angular momentum ``L`` about the CoM (kg m^2/s),
    world; None: zero (a start at rest)."""
    n = state.n
    x0 = state.pose.copy()
    stage = State(n)
    stage.x[: 7 + n] = x0

    def f() -> tuple[np.ndarray, np.ndarray]:
        ws.compute(stage)
        return ws.base_velocity(dq, P, L)

    def set_stage(h: float, v: np.ndarray, w: np.ndarray) -> None:
        stage.x[0:3] = x0[0:3] + h * v
        stage.x[3:7] = quat_integrate(x0[3:7], w, h)
        stage.x[7 : 7 + n] = x0[7 : 7 + n] + h * dq

    v1, w1 = f()
    set_stage(0.5 * dt, v1, w1)
    v2, w2 = f()
    set_stage(0.5 * dt, v2, w2)
    v3, w3 = f()
    set_stage(dt, v3, w3)
    v4, w4 = f()
    state.x[0:3] = x0[0:3] + dt * (v1 + 2.0 * v2 + 2.0 * v3 + v4) / 6.0
    state.x[3:7] = quat_integrate(x0[3:7], (w1 + 2.0 * w2 + 2.0 * w3 + w4) / 6.0, dt)
    state.x[7 : 7 + n] = x0[7 : 7 + n] + dt * dq


def rk4_closed_loop(
    ctrl: CentralController, state: State, t: float, dt: float, k1: tuple
) -> None:
    """Advance ``state``'s pose from ``t`` to ``t + dt`` by RK4 of the closed planning loop:
    each stage re-plans ``dq`` at the stage's pose and time and takes the base twist from zero
    momentum (world frame). ``k1`` = (v, w, dq) already planned at ``t``."""
    n = state.n
    x0 = state.pose.copy()
    stage = State(n)
    stage.x[: 7 + n] = x0

    def f(tt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        dq = ctrl.step(tt, stage, record=False).copy()
        return ctrl.v_b.copy(), ctrl.w_b.copy(), dq

    def set_stage(h: float, k: tuple) -> None:
        stage.x[0:3] = x0[0:3] + h * k[0]
        stage.x[3:7] = quat_integrate(x0[3:7], k[1], h)
        stage.x[7 : 7 + n] = x0[7 : 7 + n] + h * k[2]

    set_stage(0.5 * dt, k1)
    k2 = f(t + 0.5 * dt)
    set_stage(0.5 * dt, k2)
    k3 = f(t + 0.5 * dt)
    set_stage(dt, k3)
    k4 = f(t + dt)
    avg = tuple(
        (a + 2.0 * b + 2.0 * c + d) / 6.0 for a, b, c, d in zip(k1, k2, k3, k4, strict=True)
    )
    state.x[0:3] = x0[0:3] + dt * avg[0]
    state.x[3:7] = quat_integrate(x0[3:7], avg[1], dt)
    state.x[7 : 7 + n] = x0[7 : 7 + n] + dt * avg[2]


def run_kinematic(
    ctrl: CentralController,
    state: State,
    dt: float,
    total_time: float,
    on_row: Callable[[float, State, CentralController], None],
    mode: str = "continuous",
    max_rate: float = MAX_JOINT_RATE,
    stop_at_limit: bool = True,
) -> tuple[str, str]:
    """Run the closed planning loop from ``state`` (modified in place) for ``total_time``.

    ``on_row(t, state, ctrl)`` is called once per cycle with the state at ``t`` whose
    velocities are those of that instant (planned ``dq`` and its zero-momentum base twist).
    A joint rate beyond ``max_rate`` (rad/s) stops the run; so does a joint beyond its URDF
    position limit by more than ``POSITION_TOLERANCE_RAD`` (``stop_at_limit``,
    robot.on_joint_limit = "stop"; with "hold" the controller holds it and only a joint beyond
    by more than ``HOLD_TOLERANCE_RAD`` stops it; :mod:`spacearm.runners.watch`). Returns
    ``("completed", "")`` (it ran to the end; the verdict is :mod:`.outcome`'s) or
    ``("failed", why)`` (stopped).
    """
    robot = ctrl.robot
    names = robot.joint_names
    tol = POSITION_TOLERANCE_RAD if stop_at_limit else HOLD_TOLERANCE_RAD
    policy = limit_policy(stop_at_limit)
    ctrl.reset(state)
    steps = int(round(total_time / dt))
    for k in range(steps + 1):
        t = k * dt
        try:
            dq = ctrl.step(t, state)
        except (np.linalg.LinAlgError, FloatingPointError, RunFailure) as exc:
            return "failed", f"t={t:.3f} s: planner failed ({exc})"
        state.dq[:] = dq
        state.base_vel_world[:] = ctrl.v_b
        state.base_omega_world[:] = ctrl.w_b
        if not np.all(np.isfinite(state.x)):
            on_row(t, state, ctrl)
            return "failed", f"t={t:.3f} s: non-finite state (NaN or inf)"
        on_row(t, state, ctrl)
        j = int(np.argmax(np.abs(dq)))
        peak = abs(float(dq[j]))
        if peak > max_rate:
            return "failed", (
                f"t={t:.3f} s: joint {j + 1} '{names[j]}' rate {peak:.3g} rad/s beyond the "
                f"bound simulation.max_joint_rate_rad_s = {max_rate:g}"
            )
        outside = robot.limit_violation(state.q, tol)
        if outside:
            return "failed", f"t={t:.3f} s: joint limit: {outside} ({policy})"
        if k == steps:
            break
        k1 = (state.base_vel_world.copy(), state.base_omega_world.copy(), dq.copy())
        try:
            if mode == "sampled":
                P, L = (ctrl.P0, ctrl.L0) if ctrl.moving else (None, None)
                rk4_zero_momentum(ctrl.ws, state, k1[2], dt, P, L)
            else:
                rk4_closed_loop(ctrl, state, t, dt, k1)
        except (np.linalg.LinAlgError, FloatingPointError) as exc:
            return "failed", f"t={t:.3f} s: planner failed inside a step ({exc})"
        if not np.all(np.isfinite(state.pose)):
            return "failed", f"t={t + dt:.3f} s: integration diverged (non-finite pose)"
    return "completed", ""
