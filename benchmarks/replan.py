"""Benchmark: a warm re-solve of the global planner (``planner.replan_period_s``, issue 22)
against the cold solve it repeats, in the same run.

On paper Example 1 (and 2) the path is solved once (the baseline: the cold solve of every run,
:func:`spacearm.runners.plan.attach_optimal`), then the run's re-planner
(:class:`spacearm.planners.optimal.replan.Replanner`, built as a dynamic run builds it) is
asked to re-plan at every ``--period`` along the path from the path's own state (the state a
nominal run measures), ``--repeats`` times each. Printed per example: the latency of a warm
re-solve (median and p99 over all requests, s) against the period and the window ``W`` the
re-solve is given, its SLSQP iterations (median, max) against the budget derived from ``W``,
the measured cost of one iteration (the code's ``ITERATION_COST_S`` assumes 0.02 s for 7
joints) and the ratio of the cold solve's time to the warm re-solve's median. Last lines:
``replan exampleN median_s=X p99_s=Y window_s=W period_s=P iterations=I budget=B
cold_s=C ratio=R``. ``--quick``: Example 1 alone, one re-solve (at the first period; CI's
``make bench-quick``). Timings are of this machine (2 shared vCPUs); they are not asserted.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from spacearm.config.scenario import load_scenario
from spacearm.planners.optimal.replan import ITERATION_COST_S, REPLAN_FIXED_S
from spacearm.runners.plan import attach_optimal, build_controller, forget_solves
from spacearm.runners.tasks import make_replanner

ROOT = Path(__file__).resolve().parents[1]


def bench(example: str, period: float, repeats: int, requests: int | None = None) -> dict:
    """``requests``: at most this many request times (None: every one the path has room
    for)."""
    scen = load_scenario(ROOT / "scenarios" / f"{example}.toml")
    scen = replace(scen, planner=replace(scen.planner, algorithm="optimal",
                                         replan_period_s=period))
    robot = scen.build_robot()
    ctrl = build_controller(scen, robot, drift_feedback=True)
    forget_solves()  # build_controller's solve is remembered: solve again, cold
    t0 = time.perf_counter()
    attach_optimal(ctrl, scen, robot)  # the cold solve (what build_controller already did)
    cold = time.perf_counter() - t0
    state = scen.initial_state(robot)
    ctrl.reset(state)
    rp = make_replanner(ctrl, scen)
    traj = ctrl.planner.trajectory
    r_g = ctrl.ws.r_com_world.copy()  # zero momentum: the CoM stays put
    times, iters = [], []
    k = 1
    while rp.room(k * period) and (requests is None or k <= requests):
        t = k * period
        for _ in range(repeats):
            rp.pending = None
            s = time.perf_counter()
            r = rp.request(t, traj.attitude(t), r_g, traj.q(t))
            times.append(time.perf_counter() - s)
            iters.append(r.solution.iterations)
        k += 1
    rp.pending = None
    per_iter = [t_ / max(i, 1) for t_, i in zip(times, iters, strict=True)]
    times.sort()
    p99 = times[min(len(times) - 1, int(np.ceil(0.99 * len(times))) - 1)]
    med = statistics.median(times)
    it_med = statistics.median(iters)
    return {"example": example, "median_s": med, "p99_s": p99, "window_s": rp.policy.window_s,
            "period_s": period, "iterations": it_med, "max_iterations": max(iters),
            "budget": rp.policy.iterations, "cold_s": cold, "requests": len(times),
            "per_iteration_s": statistics.median(per_iter)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", nargs="+", default=["paper-example1", "paper-example2"])
    ap.add_argument("--period", type=float, default=1.0, help="re-planning period (s)")
    ap.add_argument("--repeats", type=int, default=1, help="re-solves per request time")
    ap.add_argument("--quick", action="store_true",
                    help="Example 1 alone, one re-solve (a smoke run)")
    a = ap.parse_args()
    if a.quick:
        a.examples, a.repeats = ["paper-example1"], 1
    print(f"assumed by the code: ITERATION_COST_S = {ITERATION_COST_S} s per iteration (7 "
          f"joints), REPLAN_FIXED_S = {REPLAN_FIXED_S} s")
    results = []
    for ex in a.examples:
        r = bench(ex, a.period, a.repeats, 1 if a.quick else None)
        results.append(r)
        print(f"{ex}: {r['requests']} warm re-solves: median {r['median_s']:.3f} s, p99 "
              f"{r['p99_s']:.3f} s, against a window of {r['window_s']:.2f} s (period "
              f"{r['period_s']:.2f} s); iterations median {r['iterations']:g}, max "
              f"{r['max_iterations']} (budget {r['budget']}); about "
              f"{r['per_iteration_s']:.4f} s per iteration; the cold solve {r['cold_s']:.3f} s")
    for r in results:  # the machine-readable lines last
        name = r["example"].replace("paper-", "")
        print(f"replan {name} median_s={r['median_s']:.4f} p99_s={r['p99_s']:.4f} "
              f"window_s={r['window_s']:.3f} period_s={r['period_s']:.3f} "
              f"iterations={r['iterations']:g} budget={r['budget']} cold_s={r['cold_s']:.4f} "
              f"ratio={r['cold_s'] / r['median_s']:.2f}")


if __name__ == "__main__":
    main()
