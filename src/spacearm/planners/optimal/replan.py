"""Re-planning online: the global planner re-solves from the measured state over the remaining
horizon, warm-started from the path it follows (docs/optimal.md, "Re-planning").

The dynamic runs' central task (``runners/tasks.py``) asks for a re-plan every
``planner.replan_period_s`` (``P``) and when a new target is set through the monitor. All
times are on the run's clock and on its control-cycle grid, so every mode (``simulate
--dynamic``, ``rt``, ``rt --lockstep``) re-plans at the same instants from the same numbers:

* **request** at ``t_r = k P`` (k = 1, 2, ...): the state measured at ``t_r`` (base attitude
  and system CoM, through the sensors of ``[plant]``) and the joint command ``q_cmd(t_r)``;
* **latency**: the new path takes over at ``t_a = t_r + W``, ``W = P / 2`` rounded to whole
  control cycles (at least one): the time the solve is given. Its start is the state at
  ``t_a`` as the loop will hold it: the current path's motion over ``[t_r, t_a]`` from the
  departures measured at ``t_r``, which the drift feedback holds - the joint command's offset
  from the path (``q_cmd(t_r) + q*(t_a) - q*(t_r)``), the measured attitude's rotation from
  the path's (``R_meas R*(t_r)^T R*(t_a)``, world axes), the CoM moved at ``P / M``. The new
  path starts there with the current path's joint rate and acceleration
  (``.basis.start_values``), so the command is continuous, and ends at rest at the task's
  end ``T`` on the absolute targets;
* **budget, in iterations** (never a wall-clock stop): ``floor((W - REPLAN_FIXED_S) / c)``
  SLSQP iterations, at least one, with ``c = ITERATION_COST_S * n / 7`` the measured cost of
  one iteration of a warm re-solve of the shipped 7-joint robot (``benchmarks/replan.py``
  prints it against these constants); ``planner.replan_iterations`` sets it instead;
* **warm start**: the current path's remainder, which the new basis holds exactly when the
  start is the predicted one (a polynomial of the same degree with the same end conditions),
  refitted by least squares; one solver round;
* **constraints**: the task solve's own (:class:`.solve.OptimalProblem`): the rate and joint
  limits, the tube (around the task's straight segment to the target, or its timed reference
  on the run's clock with ``ee_path = "trajectory"``), the clearance margins of its collision
  model, its conditioning bound (relative to the task's start) and its torque limits; the
  objective's quadratic term measures the change from the current path (the ``time``
  objective's run re-plans to the end it solved, with the smooth cost);
* **outcome**, logged in the ``replan`` column at ``t_a``: ``1`` applied (the new path is
  followed from that row on), ``2`` the solve reached its iteration budget (it overran: the
  current path is kept), ``3`` it ended on a path that misses the solve's own tolerances (the
  current path is kept). The summary counts them (``replans_applied``, ``replans_overrun``,
  ``replans_rejected``). A path whose peak joint rate (relative to the limits) exceeds
  :data:`PEAK_RATE_GROWTH` times the task solve's is rejected too: a re-plan corrects the
  path, it does not fly a new, faster manoeuvre.

No re-plan is asked for once ``t_a`` would leave less than ``W`` of the motion (the last
corrections are the drift feedback's), nor during the hold after it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from spacearm.maths.attitude import quat_from_euler_zyx, quat_to_matrix

from .basis import start_values
from .reference import OptimalTrajectory, reference_intervals
from .solve import OptimalOptions, OptimalProblem, OptimalSolution, PathStart, solve_optimal

__all__ = ["APPLIED", "ITERATION_COST_S", "OVERRUN", "PEAK_RATE_GROWTH", "REJECTED",
           "REPLAN_FIXED_S", "REPLAN_INTERVALS", "Replan", "ReplanPolicy", "Replanner"]

#: the measured cost of one SLSQP iteration of a warm re-solve (s) for the shipped 7-joint
#: robot (its evaluations included; ``benchmarks/replan.py``); scaled by ``n / 7``
ITERATION_COST_S = 0.02
#: the measured fixed cost of a re-solve (s): its fine check and its reference
REPLAN_FIXED_S = 0.1
#: the most intervals of a re-planned path's reference grid (its accuracy: docs/optimal.md)
REPLAN_INTERVALS = 256
#: a re-planned path whose peak joint rate (relative to the limits) exceeds this many times
#: the task solve's is rejected (code 3): a re-plan corrects the path, it does not fly a
#: new, faster manoeuvre the drift feedback then has to follow on a plant that is not the model
PEAK_RATE_GROWTH = 2.0
#: the ``replan`` column's codes
APPLIED, OVERRUN, REJECTED = 1, 2, 3


@dataclass(frozen=True)
class ReplanPolicy:
    """When and with what budget the central task re-plans (module doc): ``period_s`` (0:
    only on a new target), the latency ``window_s`` and its ``window_cycles``, the
    ``iterations`` per re-solve (``derived``: from the window, else given)."""

    period_s: float
    period_cycles: int
    window_s: float
    window_cycles: int
    iterations: int
    derived: bool

    @classmethod
    def of(cls, period_s: float, dt_s: float, n: int,
           iterations: int | None = None) -> ReplanPolicy:
        """The policy of a run with control cycle ``dt_s`` and ``n`` joints; a period of 0
        re-plans only on a new target, with the latency of a 1 s period."""
        period_cycles = int(round(period_s / dt_s)) if period_s > 0 else 0
        w = 0.5 * (period_s if period_s > 0 else 1.0)
        window_cycles = max(1, int(round(w / dt_s)))
        window_s = window_cycles * dt_s
        derived = iterations is None
        if derived:
            cost = ITERATION_COST_S * n / 7.0
            iterations = max(1, int(math.floor((window_s - REPLAN_FIXED_S) / cost)))
        return cls(float(period_s), period_cycles, window_s, window_cycles, int(iterations),
                   derived)

    def to_dict(self) -> dict:
        return {"period_s": self.period_s, "window_s": self.window_s,
                "iterations": self.iterations, "iterations_derived": self.derived,
                "iteration_cost_s": ITERATION_COST_S, "fixed_cost_s": REPLAN_FIXED_S}


@dataclass
class Replan:
    """One re-plan: asked at ``t_request``, for the path from ``t_apply``; its ``code``
    (:data:`APPLIED`, :data:`OVERRUN`, :data:`REJECTED`) once solved."""

    t_request: float
    t_apply: float
    problem: OptimalProblem
    solution: OptimalSolution
    trajectory: OptimalTrajectory | None
    code: int

    def record(self) -> dict:
        s = self.solution
        return {"t_request_s": self.t_request, "t_apply_s": self.t_apply,
                "outcome": {APPLIED: "applied", OVERRUN: "overrun",
                            REJECTED: "rejected"}[self.code],
                "iterations": s.iterations, "stopped_by": s.stopped_by, "reason": s.reason,
                "final_attitude_error_deg": math.degrees(s.final_attitude_error_rad),
                "final_ee_error_mm": s.final_ee_error_m * 1e3}


class Handover:
    """The reference of a new path from its application time ``t_a``: the new path's, with
    the step between the old and the new references at ``t_a`` (``dp``: end-effector point,
    m; ``dphi``: attitude, world rotation vector, rad) added back and faded out by
    ``1 - h(u)``, ``u = (t - t_a) / tau`` (the quintic blend of :mod:`.basis`). The feedback
    on the errors from the reference is then continuous at the switch (a bumpless transfer);
    the rates (feed-forward) are the new path's, continuous already (its start motion is the
    command's). Everything else is the new path's (:class:`.reference.OptimalTrajectory`)."""

    def __init__(self, new: OptimalTrajectory, old, t_a: float, tau: float) -> None:
        from spacearm.maths.attitude import quat_conj, quat_log, quat_mul

        self.new = new
        self.t_a = float(t_a)
        self.tau = float(tau)
        self.dp = old.position(t_a) - new.position(t_a)
        qn = new.attitude(t_a)
        self.dphi = quat_log(quat_mul(old.attitude(t_a), quat_conj(qn)))
        # what the planner reads of a trajectory
        for name in ("T", "t0", "t_end", "C", "q0", "basis", "F", "wj", "w", "momentum",
                     "p_start"):
            setattr(self, name, getattr(new, name))

    def _fade(self, t: float) -> float:
        u = (t - self.t_a) / self.tau
        if u <= 0.0:
            return 1.0
        if u >= 1.0:
            return 0.0
        return 1.0 - u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)

    def position(self, t: float) -> np.ndarray:
        f = self._fade(t)
        p = self.new.position(t)
        return p + f * self.dp if f else p

    def attitude(self, t: float) -> np.ndarray:
        from spacearm.maths.attitude import quat_exp, quat_mul

        f = self._fade(t)
        q = self.new.attitude(t)
        return quat_mul(quat_exp(f * self.dphi), q) if f else q

    def __getattr__(self, name: str):  # velocity, omega, joint_rates, q, dq, ddq, ...
        return getattr(self.new, name)


class Replanner:
    """The re-plans of one run of the global planner (module doc). ``planner`` is the
    :class:`~.planner.OptimalPlanner` whose path is replaced; ``dt_s`` the control cycle."""

    def __init__(self, planner, policy: ReplanPolicy, *, dt_s: float, rate_limit,
                 options: OptimalOptions, ee_target_m: np.ndarray, attitude_target_wxyz,
                 reactionless: bool, momentum: tuple[np.ndarray, np.ndarray]) -> None:
        self.planner = planner
        self.policy = policy
        self.dt = float(dt_s)
        self.rate_limit = rate_limit
        # one round in the budget; a run of the "time" objective re-plans its remaining
        # horizon to the end it solved (its duration is fixed by then) with the smooth cost
        self.options = replace(options, max_iterations=policy.iterations, max_rounds=1,
                               time_limit_s=0.0, objective=("smooth" if options.objective
                                                            == "time" else options.objective))
        self.ee_target = np.asarray(ee_target_m, dtype=float).copy()
        self.att_target = np.asarray(attitude_target_wxyz, dtype=float).copy()
        self.reactionless = reactionless
        first = planner.problem
        #: the task's own solve: every re-plan keeps its constraints (the torque limits, the
        #: collision model and its margins, the conditioning bound relative to the task's
        #: start)
        self.first = first
        self.first_solution = planner.solution
        self.segment_start = first.p0.copy()  # the tube's straight line: the task's own
        self.t_end = planner.trajectory.t_end  # the path's end (a solved duration's too)
        P, L = momentum
        self.v_g = np.asarray(P, dtype=float) / planner.problem.robot.total_mass
        self.L = np.asarray(L, dtype=float).copy()
        self.pending: Replan | None = None
        self.done: list[Replan] = []

    # -- targets -----------------------------------------------------------------------------
    def set_target(self, ee_target_m, attitude_rpy_rad) -> None:
        """New absolute targets (end-effector point, world, m; base attitude ZYX, rad) for
        the re-plans from now on."""
        self.ee_target = np.asarray(ee_target_m, dtype=float).copy()
        self.att_target = quat_from_euler_zyx(*attitude_rpy_rad)

    # -- timing ------------------------------------------------------------------------------
    def due(self, cycle: int) -> bool:
        """A periodic re-plan is asked for at control cycle ``cycle`` (of the run's clock)."""
        pc = self.policy.period_cycles
        return (pc > 0 and cycle > 0 and cycle % pc == 0 and self.pending is None
                and self.room(cycle * self.dt))

    def room(self, t: float) -> bool:
        """A re-plan asked at ``t`` leaves the new path at least the latency of motion."""
        w = self.policy.window_s
        return t + w <= self.t_end - w + 1e-9 * self.t_end

    # -- a re-plan ---------------------------------------------------------------------------
    def request(self, t: float, quat_meas: np.ndarray, r_g_meas: np.ndarray,
                q_cmd: np.ndarray) -> Replan:
        """Solve the re-plan asked at ``t`` from the measured base attitude ``quat_meas``
        (scalar first), system CoM ``r_g_meas`` (m, world) and joint command ``q_cmd``
        (rad); it is :attr:`pending` until :meth:`take` at its application time."""
        pl = self.planner
        old = pl.trajectory
        w = self.policy.window_s
        t_a = t + w
        robot = pl.problem.robot
        # the state at t_a as the loop will hold it: the current path's motion over the
        # latency from the measured departures at t_r, which the drift feedback holds
        # (docs/optimal.md, "Re-planning": not the model's response, which is off by the
        # plant's mismatch, nor the feedback's rate extrapolated, which it removes in 1/k)
        q_s = np.asarray(q_cmd, dtype=float) + (old.q(t_a) - old.q(t))
        E = quat_to_matrix(quat_meas) @ quat_to_matrix(old.attitude(t)).T  # world axes
        R_s = E @ quat_to_matrix(old.attitude(t_a))
        # the new path starts with the current path's rate: the execution adds the feedback
        # on top, continuous through the handover (:class:`Handover`)
        start = PathStart(R=R_s, r_g=np.asarray(r_g_meas, dtype=float) + w * self.v_g,
                          v_g=self.v_g, L=self.L, dq=old.dq(t_a), ddq=old.ddq(t_a), t0=t_a)
        horizon = self.t_end - t_a
        first = self.first

        pr = OptimalProblem(robot, q_s, np.zeros(3), self.att_target, horizon,
                            self.rate_limit, self.options, reactionless=self.reactionless,
                            start=start, p_target=self.ee_target,
                            segment_start=self.segment_start,
                            torque_limit=first.tau_lim_full,
                            collision=None if first.clear is None else first.clear.cm,
                            conditioning_reference=first.sigma0)
        first_peak = self.first_solution.peak_rate_ratio
        warm = self.warm_start(pr, old)
        pr.cost_reference = warm.ravel().copy()  # the smallest smooth change of the path
        sol = solve_optimal(pr, warm)
        if sol.stopped_by == "iteration budget":
            code = OVERRUN
        elif not sol.success or not np.all(np.isfinite(sol.C)):
            code = REJECTED
        elif sol.peak_rate_ratio > PEAK_RATE_GROWTH * max(first_peak, 1e-3):
            code = REJECTED  # not a correction of the path: a new, faster manoeuvre
        else:
            code = APPLIED
        traj = None
        if code == APPLIED:
            n_ref = min(reference_intervals(horizon, 0.5 * self.dt), REPLAN_INTERVALS)
            traj = OptimalTrajectory(pr, sol.C, 0.5 * self.dt, intervals=n_ref)
        self.pending = Replan(t, t_a, pr, sol, traj, code)
        return self.pending

    def warm_start(self, pr: OptimalProblem, old: OptimalTrajectory) -> np.ndarray:
        """The current path's remainder in the new path's basis (least squares at 4 m
        points; exact when the new start is the current path's, module doc)."""
        m, n = pr.m, pr.n
        s = np.linspace(0.0, 1.0, 4 * m)
        ts = pr.t0 + s * pr.T
        q_a = old.q(pr.t0)
        target = np.array([old.q(t) - q_a for t in ts])
        if pr.start_motion is not None:
            target -= start_values(s) @ pr.start_motion
        C, *_ = np.linalg.lstsq(pr.basis.values(s), target, rcond=None)
        return C.reshape(m, n)

    def take(self, t: float) -> Replan | None:
        """The pending re-plan if its application time has come at ``t`` (then no longer
        pending); applied to the planner when its code is :data:`APPLIED`."""
        rp = self.pending
        if rp is None or t < rp.t_apply - 1e-9 * max(1.0, rp.t_apply):
            return None
        self.pending = None
        self.done.append(rp)
        if rp.code == APPLIED:  # handed over smoothly: over the latency
            traj = Handover(rp.trajectory, self.planner.trajectory, rp.t_apply,
                            self.policy.window_s)
            self.planner.attach(rp.problem, rp.solution, traj)
        return rp
