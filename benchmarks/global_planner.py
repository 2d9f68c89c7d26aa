"""Benchmark: the global planner (algorithm "optimal") on paper examples 1 and 2, against the
finite-difference approach it replaces, in the same run.

* ours: :func:`spacearm.planners.optimal.solve_task`'s solve (polynomial path, 4 shape terms;
  attitude by 4th-order Magnus on 40 intervals with exact sensitivities; SLSQP), solved
  ``--repeats`` times per example: median wall time of the solve, zero-momentum integrations
  (attitude integrations along a whole path, with or without sensitivities) and SQP iterations;
* baseline (the prototype of the issue): joint path ``q0 +`` a degree-5 Bernstein polynomial
  per joint with zero rate at both ends (3 free coefficients per joint, 21 in all), the
  attitude integrated by the project's zero-momentum RK4 (``rk4_zero_momentum``) at
  ``--baseline-dt`` with the path's rate at each step's midpoint, scipy ``least_squares`` on
  the 6 final errors (attitude rad, end-effector m) with finite-difference Jacobians. It is
  stopped at ``--baseline-cap`` seconds per example (the prototype needed 187 s and 795 s);
  then its figures are a lower bound of its cost and the ratio a lower bound of the speed-up.

``--cases`` adds issue 20's cases, each solved as a scenario run solves it (collision model,
conditioning, torques; ``spacearm.runners.plan.build_controller``) and timed against the plain
Example 1 solve in the same run (the baseline: what the constraints cost): ``obstacle``
(``scenarios/example1-obstacle.toml``), ``trajectory1`` / ``trajectory2`` (Examples 1
and 2 within 5 mm of the timed path), ``slew20`` / ``slew45`` / ``slew90``
(``scenarios/slewNN.toml``: base slews about (1, 1, 0), end-effector held, T = 10 s; the 90 deg
one takes minutes), ``time`` (Example 1 in minimum time under the URDF's rate and torque
limits). Their lines: ``global_planner CASE solve_s=X
met=B baseline_s=Y ratio=Z``.

Both report the final errors from the targets by the same fine check (the project's RK4 at
0.01 s for the baseline; our own fine integration for ours, which the tests cross-check in
MuJoCo). Last lines: ``global_planner exampleN median_s=X integrations=I baseline_s=Y
baseline_integrations=J ratio>=Z``. ``--quick``: one solve, the baseline capped at 2 s.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.special import comb

from spacearm.config.scenario import load_scenario
from spacearm.maths.attitude import attitude_error, quat_from_euler_zyx
from spacearm.planners.optimal import OptimalOptions, OptimalProblem, solve_optimal
from spacearm.runners.kinematic import rk4_zero_momentum

ROOT = Path(__file__).resolve().parents[1]


class Budget(Exception):
    pass


def bernstein_path(q0, X, s, order=0):
    """q(s) of the baseline: control points (q0, q0, P2, P3, qT, qT), X = [P2, P3, qT] (3, n)."""
    P = np.vstack([q0, q0, X[0], X[1], X[2], X[2]])
    d = 5
    if order == 1:
        P = d * np.diff(P, axis=0)
        d = 4
    i = np.arange(d + 1)
    B = comb(d, i) * s**i * (1 - s) ** (d - i)
    return B @ P


def baseline(scen, robot, dt: float, cap_s: float):
    """The finite-difference least-squares solve; returns (seconds, integrations, errors)."""
    task = scen.task
    q0 = np.array(robot.q0)
    T = task.duration_s
    steps = int(round(T / dt))
    ws = robot.workspace()
    s0 = robot.state()
    ws.compute(s0)
    p_target = ws.p_ee_world + np.array(task.ee_displacement_m)
    q_target = quat_from_euler_zyx(*task.base_attitude_target_rad)
    count = [0]
    t0 = time.perf_counter()
    best = [None, math.inf]

    def final_state(x, h=dt, n_steps=steps):
        X = x.reshape(3, robot.n)
        st = robot.state()
        for k in range(n_steps):
            dq = bernstein_path(q0, X, (k + 0.5) / n_steps, 1) / T
            rk4_zero_momentum(ws, st, dq, h)
        return st

    def residual(x):
        if time.perf_counter() - t0 > cap_s:
            raise Budget
        count[0] += 1
        st = final_state(x)
        e_att, _ = attitude_error(q_target, st.base_quat_wxyz)
        ws.compute(st)
        r = np.concatenate([e_att, ws.p_ee_world - p_target])
        if np.linalg.norm(r) < best[1]:
            best[0], best[1] = x.copy(), float(np.linalg.norm(r))
        return r

    x0 = np.tile(q0, 3)
    try:
        least_squares(residual, x0, jac="2-point", xtol=1e-12, ftol=1e-12, gtol=1e-12)
        capped = False
    except Budget:
        capped = True
    elapsed = time.perf_counter() - t0
    st = final_state(best[0], 0.01, int(round(T / 0.01)))
    _, ang = attitude_error(q_target, st.base_quat_wxyz)
    ws.compute(st)
    return elapsed, count[0], math.degrees(float(ang)), float(
        np.linalg.norm(ws.p_ee_world - p_target)) * 1e3, capped


def ours(scen, robot, repeats: int):
    task = scen.task
    times, integ, iters, last = [], [], [], None
    for _ in range(repeats):
        pr = OptimalProblem(robot, robot.q0, task.ee_displacement_m,
                            quat_from_euler_zyx(*task.base_attitude_target_rad),
                            task.duration_s, scen.robot.joint_rate_limit_rad_s,
                            OptimalOptions())
        sol = solve_optimal(pr)
        assert sol.success, sol.reason
        times.append(sol.solve_time_s)
        integ.append(sol.integrations)
        iters.append(sol.iterations)
        last = sol
    return times, integ, iters, last


#: issue 20's cases: (scenario, overrides)
def _case(name: str):
    ex1 = ROOT / "scenarios" / "paper-example1.toml"
    opt = {"planner.algorithm": "optimal"}
    if name == "obstacle":
        return ROOT / "scenarios" / "example1-obstacle.toml", {}
    if name.startswith("trajectory"):
        ex = ROOT / "scenarios" / f"paper-example{name[-1]}.toml"
        return ex, {**opt, "planner.ee_path": "trajectory", "planner.ee_path_tolerance_mm": 5.0}
    if name.startswith("slew"):
        return ROOT / "scenarios" / f"{name}.toml", {}
    if name == "time":  # Example 1 in minimum time (the URDF's torques)
        return ex1, {**opt, "planner.objective": "time"}
    if name == "plain":
        return ex1, opt
    raise SystemExit(f"unknown case {name!r}")


def solve_case(name: str) -> tuple[float, bool, str]:
    """(solve seconds, met, a summary) of a case solved as its scenario run solves it."""
    from spacearm.runners.plan import build_controller

    path, over = _case(name)
    scen = load_scenario(path, over)
    robot = scen.build_robot()
    t0 = time.perf_counter()
    from spacearm.runners.plan import timed

    ctrl = build_controller(timed(scen, robot), robot, drift_feedback=False)
    elapsed = time.perf_counter() - t0
    sol = ctrl.planner.solution
    chk = sol.check
    info = (f"{math.degrees(sol.final_attitude_error_rad):.2e} deg, "
            f"{sol.final_ee_error_m * 1e3:.2e} mm, min sigma(G) {chk.get('sigma_min', 0):.3g} "
            f"m/rad, min clearance {chk.get('clear_d', math.nan) * 1e3:.3g} mm "
            f"({chk.get('clear_pair')}), {sol.iterations} iterations, T = {sol.duration_s:g} s")
    return elapsed, bool(sol.success), info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--baseline-dt", type=float, default=0.01)
    ap.add_argument("--baseline-cap", type=float, default=60.0)
    ap.add_argument("--cases", nargs="*", default=[],
                    help="issue 20's cases: obstacle trajectory1 trajectory2 slew20 slew45 slew90 "
                         "time")
    ap.add_argument("--no-examples", action="store_true",
                    help="skip the examples' comparison with the finite-difference baseline")
    ap.add_argument("--quick", action="store_true",
                    help="1 solve, the baseline capped at 2 s: check that it runs")
    args = ap.parse_args()
    if args.quick:
        args.repeats, args.baseline_cap = 1, 2.0
    lines = []
    if args.cases:
        base_s, _, _ = solve_case("plain")
        for name in args.cases:
            s_, met, info = solve_case(name)
            print(f"{name}: solved in {s_:.2f} s, met {met}: {info}", flush=True)
            lines.append(f"global_planner {name} solve_s={s_:.2f} met={met} "
                         f"baseline_s={base_s:.2f} ratio={s_ / base_s:.1f}")
    for ex in () if args.no_examples else ("1", "2"):
        scen = load_scenario(ROOT / "scenarios" / f"paper-example{ex}.toml")
        robot = scen.build_robot()
        times, integ, iters, sol = ours(scen, robot, args.repeats)
        med = statistics.median(times)
        print(f"example {ex}: optimal  median {med:.3f} s (min {min(times):.3f}, max "
              f"{max(times):.3f}, {len(times)} solves), {statistics.median(integ):.0f} "
              f"zero-momentum integrations, {statistics.median(iters):.0f} SQP iterations; "
              f"final errors {math.degrees(sol.final_attitude_error_rad):.2e} deg, "
              f"{sol.final_ee_error_m * 1e3:.2e} mm", flush=True)
        b_s, b_n, b_att, b_ee, capped = baseline(scen, robot, args.baseline_dt,
                                                 args.baseline_cap)
        cap = f" (stopped at the {args.baseline_cap:g} s cap)" if capped else ""
        print(f"example {ex}: baseline {b_s:.1f} s{cap}, {b_n} zero-momentum integrations "
              f"(RK4 dt {args.baseline_dt:g} s, finite differences); best final errors "
              f"{b_att:.2e} deg, {b_ee:.2e} mm", flush=True)
        rel = ">=" if capped else "="
        lines.append(f"global_planner example{ex} median_s={med:.3f} "
                     f"integrations={statistics.median(integ):.0f} baseline_s={b_s:.1f} "
                     f"baseline_integrations={b_n} ratio{rel}{b_s / med:.0f}")
    for line in lines:
        print(line)


if __name__ == "__main__":
    main()
