"""Beyond the paper: the global planner beside the paper's planners and ours, on every example.

For every ``scenarios/paper-exampleN*.toml`` (each reading), each of RNS, EJ, TP-RNS, CTP and
the global planner (``optimal``) is run open loop (the kinematic simulation, as the scenario
says) and dynamically (forward dynamics, computed torque, joint servo). From each log:

* final attitude / end-effector error from the *targets* (deg, mm; the targets of the task,
  whatever the planner's references);
* max attitude / end-effector error from the run's own references over the run (the paper's
  straight line and SLERP for the local planners, the optimised trajectory for ``optimal``);
* max distance of the end-effector from the straight segment start -> target (mm);
* peak joint rate (rad/s) and, for ``optimal``, the solve time (s).

``python -m spacearm.experiments.beyond --out DIR`` writes ``DIR/beyond.json``,
``DIR/beyond.md`` and the logs; REPRODUCTION.md's section "Beyond the paper" is that
``beyond.md`` (``--tube``: the tube tolerances instead, ``DIR/tube.md``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from spacearm.config.scenario import Scenario, load_scenario
from spacearm.experiments.paths import default_scenario_dir
from spacearm.experiments.reproduce import find_cases
from spacearm.maths.attitude import attitude_error, quat_from_euler_zyx
from spacearm.runners.plan import plan_scenario
from spacearm.telemetry.outputs import write_text
from spacearm.telemetry.runlog import read_run_log

ALGORITHMS = ("rns", "ej", "tprns", "ctp", "optimal")
MODES = ("open loop", "dynamic")


def log_metrics(csv: Path, scenario: Scenario) -> dict[str, float]:
    """The figures of one run from its log (see the module doc)."""
    log = read_run_log(csv)
    ee = log.cols(["ee_x", "ee_y", "ee_z"])
    quat = log.cols(["base_qw", "base_qx", "base_qy", "base_qz"])
    task = scenario.task
    p0 = ee[0]
    d = np.array(task.ee_displacement_m)
    _, ang = attitude_error(quat_from_euler_zyx(*task.base_attitude_target_rad), quat[-1])
    u = np.clip((ee - p0) @ d / float(d @ d), 0.0, 1.0) if d @ d > 0 else np.zeros(len(ee))
    return {
        "final_attitude_error_deg": math.degrees(float(ang)),
        "final_ee_error_mm": float(np.linalg.norm(ee[-1] - p0 - d)) * 1e3,
        "max_attitude_error_deg": float(np.max(log.col("att_err_deg"))),
        "max_ee_error_mm": float(np.max(log.col("ee_err_mm"))),
        "max_line_distance_mm": float(np.max(np.linalg.norm(ee - p0 - u[:, None] * d,
                                                            axis=1))) * 1e3,
        "peak_joint_rate_rad_s": float(np.max(np.abs(log.dq))),
    }


#: The real arm beside the paper's robot: (label, reading, scenario file name).
REAL_ARM_CASES = (("Panda", "attitude", "panda-on-satellite.toml"),
                  ("Panda", "reactionless", "panda-on-satellite-reactionless.toml"))


def real_arm_cases(scen_dir: Path) -> list[tuple[str, str, Path]]:
    """The shipped real-arm scenarios found in ``scen_dir`` (the Panda on a 300 kg base)."""
    return [(label, reading, scen_dir / name) for label, reading, name in REAL_ARM_CASES
            if (scen_dir / name).is_file()]


def _case_name(ex: int | str, reading: str) -> str:
    if isinstance(ex, str):
        return f"{ex.lower()}-{reading}"
    return f"example{ex}" + ("" if reading == "main" else f"-{reading}")


def run_all(out: Path, scen_dir: Path | None = None, algorithms=ALGORITHMS,
            progress: bool = True) -> list[dict[str, Any]]:
    from spacearm.runners.dynamic import simulate_dynamic

    scen_dir = scen_dir or default_scenario_dir()
    cases: list[tuple[Any, str, Path]] = [*find_cases(scen_dir), *real_arm_cases(scen_dir)]
    rows: list[dict[str, Any]] = []
    t0 = time.time()
    for ex, reading, path in cases:
        base = load_scenario(path)
        for alg in algorithms:
            scen = replace(base, planner=replace(base.planner, algorithm=alg))
            for mode in MODES:
                d = out / _case_name(ex, reading)
                csv = d / f"{alg}{'-dynamic' if mode == 'dynamic' else ''}.csv"
                if mode == "dynamic":
                    res = simulate_dynamic(scen, csv)
                else:
                    res = plan_scenario(scen, csv)
                row = {"example": ex, "reading": reading, "algorithm": alg, "mode": mode,
                       "status": res.status, "reason": res.reason,
                       "solve_time_s": res.summary.get("solve_time_s"),
                       "log": str(csv.relative_to(out))}
                row.update(log_metrics(csv, scen))
                rows.append(row)
                if progress:
                    print(f"{_case_name(ex, reading):<20} {alg:<8} {mode:<9} {res.status:<9} "
                          f"att {row['final_attitude_error_deg']:.4f} deg ee "
                          f"{row['final_ee_error_mm']:.2f} mm ({time.time() - t0:.0f} s)",
                          file=sys.stderr)
    return rows


#: The tube tolerances tried by :func:`tube_sweep` (mm).
TUBES_MM = (5.0, 4.0, 3.0, 2.5, 2.0, 1.5, 1.2, 1.0, 0.8, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1)


#: what the tube is around (``planner.ee_path``): the straight segment, the timed reference
TUBE_PATHS = ("segment", "trajectory")


def tube_sweep(path: Path, tubes_mm=TUBES_MM, ee_path: str = "segment") -> dict[str, Any]:
    """Solve the scenario at ``path`` with the global planner for every tube tolerance around
    ``ee_path``; the smallest at which both tasks are met. The solver is local: success need
    not be monotone in the tolerance, so every value is tried (no bisection)."""
    from spacearm.runners.plan import build_controller

    tried = []
    for tol in tubes_mm:
        scen = load_scenario(path, overrides={"planner.algorithm": "optimal",
                                              "planner.ee_path": ee_path,
                                              "planner.ee_path_tolerance_mm": tol})
        ctrl = build_controller(scen, scen.build_robot(), drift_feedback=False)
        sol = ctrl.planner.solution
        tried.append({"tolerance_mm": tol, "success": sol.success,
                      "deviation_mm": sol.max_path_deviation_m * 1e3,
                      "solve_time_s": sol.solve_time_s, "reason": sol.reason})
    ok = [t["tolerance_mm"] for t in tried if t["success"]]
    return {"scenario": path.name, "ee_path": ee_path, "smallest_mm": min(ok) if ok else None,
            "tried": tried}


def format_tubes(results: list[dict[str, Any]]) -> str:
    lines = ["| scenario | around | " + " | ".join(f"{t:g}" for t in TUBES_MM)
             + " | smallest (mm) |", "|---|---|" + "---|" * len(TUBES_MM) + "---:|"]
    for r in results:
        cells = []
        for t in r["tried"]:
            cells.append(f"yes ({t['solve_time_s']:.1f} s)" if t["success"] else "no")
        lines.append(f"| `{r['scenario']}` | {r.get('ee_path', 'segment')} | "
                     + " | ".join(cells) + f" | {r['smallest_mm']} |")
    return "\n".join(lines)


def format_markdown(rows: list[dict[str, Any]]) -> str:
    """The tables of REPRODUCTION.md's "Beyond the paper", one per example and reading."""
    out = []
    keys = sorted({(r["example"], r["reading"]) for r in rows},
                  key=lambda k: (isinstance(k[0], str), str(k[0]), k[1] != "main", k[1]))
    for ex, reading in keys:
        title = f"{ex} on a 300 kg satellite" if isinstance(ex, str) else f"Example {ex}"
        out.append(f"#### {title} (`{reading}`)\n")
        out.append("| planner | run | status | att final (deg) | att max (deg) | ee final (mm) "
                   "| ee max (mm) | from line max (mm) | peak rate (rad/s) | solve (s) |")
        out.append("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
        for r in rows:
            if (r["example"], r["reading"]) != (ex, reading):
                continue
            solve = "" if r["solve_time_s"] is None else f"{r['solve_time_s']:.2f}"
            name = {"tprns": "TP-RNS", "ctp": "CTP", "rns": "RNS", "ej": "EJ",
                    "optimal": "**optimal**"}[r["algorithm"]]
            out.append(
                f"| {name} | {r['mode']} | {r['status']} | {r['final_attitude_error_deg']:.4f} "
                f"| {r['max_attitude_error_deg']:.4f} | {r['final_ee_error_mm']:.3f} "
                f"| {r['max_ee_error_mm']:.3f} | {r['max_line_distance_mm']:.1f} "
                f"| {r['peak_joint_rate_rad_s']:.3f} | {solve} |")
        fails = [r for r in rows if (r["example"], r["reading"]) == (ex, reading)
                 and r["status"] != "met"]
        for r in fails:
            out.append(f"\n{r['algorithm']} ({r['mode']}) {r['status']}: {r['reason']}")
        out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m spacearm.experiments.beyond", description=__doc__)
    ap.add_argument("--out", default="results-beyond", help="output directory")
    ap.add_argument("--scenarios", help="directory of paper-exampleN*.toml files")
    ap.add_argument("--tube", action="store_true",
                    help="instead: the tube tolerances met in examples 1 and 2, around the "
                         "segment and the timed reference (tube_sweep)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.tube:
        scen_dir = Path(args.scenarios) if args.scenarios else default_scenario_dir()
        res = [tube_sweep(scen_dir / f"paper-example{k}.toml", ee_path=mode)
               for mode in TUBE_PATHS for k in (1, 2)]
        write_text(out / "tube.json", json.dumps(res, indent=1), "the tube results")
        md = format_tubes(res)
        write_text(out / "tube.md", md, "the tube table")
        print(md)
        return 0
    rows = run_all(out, Path(args.scenarios) if args.scenarios else None)
    write_text(out / "beyond.json", json.dumps(rows, indent=1), "the results")
    md = format_markdown(rows)
    write_text(out / "beyond.md", md, "the table")
    print(md)
    return 0


if __name__ == "__main__":
    from spacearm.telemetry.outputs import closed_pipe_safe

    sys.exit(closed_pipe_safe(main))
