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

* casadi + IPOPT (issue 21; where casadi is installed, a benchmark dependency: ``pip install -e
  '.[bench]'``, which ``make bench`` does): the same problem as ours written with casadi by
  ``tests/helpers/casadi_planner.py`` - the same path basis and coefficients, the same
  zero-momentum attitude integration (4th-order Magnus, 40 intervals), the same final equalities
  and rate / joint limits on the same grid, the robot's momentum quantities as casadi
  expressions built from its Pinocchio model (equal to the project's to 2.3e-15 of their size,
  tests/unit/test_casadi_model.py), cost the smoothness term alone (ours adds a 1e-3
  conditioning term) - solved by IPOPT from rest with casadi's exact Hessian, ``--repeats``
  times: the median wall time of the solve call (formulating, building the solver and compiling
  are printed apart, not timed), IPOPT's iterations, and the final errors by the project's own
  fine check (:meth:`OptimalProblem.check`, 200 intervals). Variants (``--casadi``): ``sx`` (the
  NLP expanded into casadi's SX virtual machine), ``mx`` (casadi's MX virtual machine over one
  function per Magnus interval), ``codegen`` (that MX NLP as C by casadi, compiled here by gcc
  at -O2, about 80 s per example; skipped without a C compiler). Its lines: ``global_planner
  exampleN casadi_s=X casadi_iterations=I ours_s=Y ratio=Y/X casadi_variant=V casadi_met=B``
  (``ratio`` below 1: ours is faster); without casadi ``global_planner casadi: not installed
  (pip install casadi)``.

``--random K`` solves the random 7-DOF task of tests/integration/test_optimal.py on K random
robots (tests/helpers/robotgen.py, seeds 1..K; default 30, 3 with ``--quick``): its line
``global_planner random7 tasks=K met=M median_s=X p90_s=Y max_s=Z``.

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
baseline_integrations=J ratio>=Z``. ``--quick``: one solve, the baseline capped at 2 s, casadi's
``mx`` variant only.
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.special import comb

from spacearm.config.scenario import load_scenario
from spacearm.maths.attitude import attitude_error, quat_from_euler_zyx
from spacearm.planners.optimal import OptimalOptions, OptimalProblem, solve_optimal
from spacearm.planners.optimal.basis import PathBasis
from spacearm.planners.optimal.solve import problems_of
from spacearm.runners.kinematic import rk4_zero_momentum

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "helpers"))
try:  # the casadi + IPOPT baseline (a benchmark dependency: pip install -e '.[bench]')
    import casadi_planner
except ModuleNotFoundError as exc:
    if exc.name != "casadi":
        raise
    casadi_planner = None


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


def problem_args(scen, robot) -> tuple:
    """The arguments of :class:`OptimalProblem` (and of the casadi planner) for a scenario."""
    task = scen.task
    return (robot, robot.q0, task.ee_displacement_m,
            quat_from_euler_zyx(*task.base_attitude_target_rad), task.duration_s,
            scen.robot.joint_rate_limit_rad_s)


def ours(scen, robot, repeats: int):
    times, integ, iters, last = [], [], [], None
    for _ in range(repeats):
        pr = OptimalProblem(*problem_args(scen, robot), OptimalOptions())
        sol = solve_optimal(pr)
        assert sol.success, sol.reason
        times.append(sol.solve_time_s)
        integ.append(sol.integrations)
        iters.append(sol.iterations)
        last = sol
    return times, integ, iters, last


def casadi_baseline(scen, robot, variant: str, repeats: int) -> dict:
    """The casadi + IPOPT formulation of the same problem (tests/helpers/casadi_planner.py),
    solved ``repeats`` times from rest: the solve's median wall time, apart from the
    formulation, the solver's construction and the C compiler; the final errors by the
    project's own fine check (:meth:`OptimalProblem.check`, 200 intervals)."""
    args = problem_args(scen, robot)
    cp = casadi_planner.CasadiPlanner(*args)
    try:
        cp.build(variant)
        runs = [cp.solve() for _ in range(repeats)]
    finally:
        cp.close()
    last = runs[-1]
    pr = OptimalProblem(*args, OptimalOptions())
    chk = pr.check(last.C)
    return {"s": statistics.median(r.solve_s for r in runs), "min": min(r.solve_s for r in runs),
            "iterations": last.iterations, "status": last.status, "cost": last.cost,
            "formulate_s": cp.formulate_s, "build_s": cp.build_s, "compile_s": cp.compile_s,
            "att_deg": math.degrees(chk["e_att"]), "ee_mm": chk["e_ee"] * 1e3,
            "rate_ratio": chk["rate_ratio"], "met": last.success and not problems_of(pr, chk),
            "solves": len(runs),
            "hessian_pct": 100.0 * statistics.median(r.hessian_s / r.solve_s for r in runs)}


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


def random_tasks(count: int) -> dict:
    """Solve the random 7-DOF task (issue 21; ``helpers/robotgen.random_scenario``, the task of
    tests/integration/test_optimal.py) on the random robots of seeds 1..``count``: solve times
    (s), how many met."""
    import tempfile

    from robotgen import random_scenario

    times, met, worst = [], 0, (0.0, 0)
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, count + 1):
            scen = load_scenario(random_scenario(Path(tmp), seed))
            robot = scen.build_robot()
            pr = OptimalProblem(*problem_args(scen, robot), OptimalOptions())
            sol = solve_optimal(pr)
            times.append(sol.solve_time_s)
            met += bool(sol.success)
            worst = max(worst, (sol.solve_time_s, seed))
    times.sort()
    return {"median": statistics.median(times), "p90": times[max(0, math.ceil(0.9 * count) - 1)],
            "max": times[-1], "worst_seed": worst[1], "met": met, "count": count}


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
    ap.add_argument("--casadi", nargs="*", default=None, choices=("sx", "mx", "codegen"),
                    help="the casadi + IPOPT variants to time (default: sx and codegen; "
                         "--quick: mx; none: skip them)")
    ap.add_argument("--random", type=int, default=None, metavar="K",
                    help="solve the random 7-DOF task on K random robots (default 30; "
                         "--quick: 3; 0: skip)")
    ap.add_argument("--quick", action="store_true",
                    help="1 solve, the baseline capped at 2 s, casadi's mx variant: check "
                         "that it runs")
    args = ap.parse_args()
    if args.quick:
        args.repeats, args.baseline_cap = 1, 2.0
    if args.casadi is None:
        args.casadi = ["mx"] if args.quick else ["sx", "codegen"]
    if args.random is None:
        args.random = 3 if args.quick else 30
    if casadi_planner is not None and "codegen" in args.casadi \
            and not casadi_planner.codegen_available():
        print("global_planner casadi codegen: no C compiler (gcc/cc) found, skipped")
        args.casadi = [v for v in args.casadi if v != "codegen"]
    lines = []
    if casadi_planner is None and not args.no_examples and args.casadi:
        lines.append("global_planner casadi: not installed (pip install casadi)")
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
        x = sol.C.ravel()
        smooth = float(x @ np.kron(PathBasis(4).smoothness_hessian(), np.eye(robot.n)) @ x)
        for variant in args.casadi if casadi_planner is not None else ():
            try:
                cb = casadi_baseline(scen, robot, variant, args.repeats)
            except subprocess.CalledProcessError as exc:  # the generated C did not compile
                err = (exc.stderr or b"").decode(errors="replace").strip().splitlines()
                print(f"global_planner example{ex} casadi {variant}: the generated C did not "
                      f"compile ({err[-1] if err else exc})", flush=True)
                continue
            print(f"example {ex}: casadi + IPOPT ({variant}) median {cb['s']:.3f} s (min "
                  f"{cb['min']:.3f}, {cb['solves']} solves), {cb['iterations']} iterations "
                  f"({cb['status']}), {cb['hessian_pct']:.0f} % of it the Hessian; "
                  f"formulated in {cb['formulate_s']:.2f} s, solver built in "
                  f"{cb['build_s']:.2f} s, compiled in {cb['compile_s']:.1f} s (not timed); "
                  f"fine-check errors {cb['att_deg']:.2e} deg, {cb['ee_mm']:.2e} mm, peak "
                  f"rate {cb['rate_ratio']:.3f} x its limit, met {cb['met']}; smoothness "
                  f"{cb['cost']:.6f} rad^2 (ours {smooth:.6f}, plus its conditioning term)",
                  flush=True)
            lines.append(f"global_planner example{ex} casadi_s={cb['s']:.3f} "
                         f"casadi_iterations={cb['iterations']} ours_s={med:.3f} "
                         f"ratio={med / cb['s']:.2f} casadi_variant={variant} "
                         f"casadi_met={cb['met']}")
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
    if args.random > 0:
        rt = random_tasks(args.random)
        print(f"random 7-DOF tasks: {rt['met']}/{rt['count']} met; solve median "
              f"{rt['median']:.3f} s, p90 {rt['p90']:.3f} s, max {rt['max']:.3f} s (seed "
              f"{rt['worst_seed']})", flush=True)
        lines.append(f"global_planner random7 tasks={rt['count']} met={rt['met']} "
                     f"median_s={rt['median']:.3f} p90_s={rt['p90']:.3f} max_s={rt['max']:.3f}")
    for line in lines:
        print(line)


if __name__ == "__main__":
    main()
