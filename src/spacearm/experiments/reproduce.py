"""Reproduce the paper's three experiments (sec. 4.2): every reading x algorithm, open and
closed loop; run logs, figures in the manner of Figs. 7-11, ``summary.json`` and a table."""

from __future__ import annotations

import json
import re
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from spacearm.config.scenario import load_scenario
from spacearm.errors import InputError
from spacearm.experiments.paths import default_scenario_dir
from spacearm.planners import COMPARED
from spacearm.runners.plan import plan_scenario

#: Feedback gains (1/s) of the closed-loop variant (the paper's Fig. 1 feeds kinematics back).
CLOSED_LOOP_GAINS = 1.0
_NAME = re.compile(r"^paper-example(\d)(?:-(.+))?\.toml$")


def find_cases(scen_dir: Path) -> list[tuple[int, str, Path]]:
    """(example, reading, path) for every ``paper-exampleN[-READING].toml``."""
    cases = []
    for p in sorted(scen_dir.glob("paper-example*.toml")):
        m = _NAME.match(p.name)
        if m:
            cases.append((int(m.group(1)), m.group(2) or "main", p))
    if not cases:
        raise InputError(f"{scen_dir}: no paper-exampleN*.toml scenario files found")
    return sorted(cases, key=lambda c: (c[0], c[1] != "main", c[1]))


#: The variants run for every reading: open loop, closed loop, and open loop with the
#: sampled (zero-order-hold) kinematic integration.
LOOPS = ("open", "closed", "sampled")


def case_dir(out: Path, example: int, reading: str, loop: str) -> Path:
    name = f"example{example}" + ("" if reading == "main" else f"-{reading}")
    return out / (name if loop == "open" else f"{name}-{loop}")


def reproduce(out: Path, scen_dir: Path | None = None, algorithms=COMPARED,
              progress: bool = True, figures: bool = True) -> list[dict[str, Any]]:
    scen_dir = scen_dir or default_scenario_dir()
    cases = find_cases(scen_dir)
    scenarios = [(e, r, load_scenario(p)) for e, r, p in cases]
    jobs = [(e, r, s, loop, a) for e, r, s in scenarios for loop in LOOPS for a in algorithms]
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    t0 = time.time()
    for k, (ex, reading, scen, loop, alg) in enumerate(jobs, 1):
        if loop == "closed":
            scen = replace(scen, planner=replace(scen.planner, k_ee=CLOSED_LOOP_GAINS,
                                                 k_att=CLOSED_LOOP_GAINS))
        elif loop == "sampled":
            scen = replace(scen, simulation=replace(scen.simulation, kinematic="sampled"))
        d = case_dir(out, ex, reading, loop)
        res = plan_scenario(scen, d / f"{alg}.csv", algorithm=alg)
        s = res.summary
        row = {"example": ex, "reading": reading, "loop": loop, "algorithm": alg,
               "scenario": scen.path.name, "status": res.status, "reason": res.reason,
               "k_ee": scen.planner.k_ee, "k_att": scen.planner.k_att,
               "kinematic": scen.simulation.kinematic,
               "log": str((d / f"{alg}.csv").relative_to(out))}
        row.update({key: s[key] for key in (
            "final_attitude_error_deg", "max_attitude_error_deg", "final_ee_error_mm",
            "max_ee_error_mm", "peak_joint_rate_rad_s", "singularity",
            "rate_limit_engaged_rows", "rate_limit_engaged_cycles", "min_rate_scale",
            "max_R1_norm", "min_sv_J_M_P")})
        rows.append(row)
        if progress:
            el = time.time() - t0
            print(f"[{k:3d}/{len(jobs)}] example{ex} {reading:<10} {loop:<6} {alg:<6} "
                  f"{res.status:<9} att {row['final_attitude_error_deg']:.4f} deg  "
                  f"ee {row['final_ee_error_mm']:.1f} mm  ({el:.0f} s)", file=sys.stderr)
    from spacearm.telemetry.outputs import write_text

    write_text(out / "summary.json", json.dumps(rows, indent=1), "the summary")
    write_text(out / "reproduce.md", format_markdown(rows), "the tables")
    if figures:
        from spacearm.experiments.figures import case_figures

        for ex, reading, _ in scenarios:
            for loop in LOOPS:
                d = case_dir(out, ex, reading, loop)
                label = "open loop, sampled" if loop == "sampled" else f"{loop} loop"
                case_figures(d, algorithms, title=f"Example {ex} ({reading}, {label})")
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'example':<8} {'reading':<10} {'loop':<6} {'alg':<6} {'status':<9} "
            f"{'att fin':>8} {'att max':>8} {'ee fin':>8} {'ee max':>8} {'peak':>7} "
            f"{'limit':>5}  singularity")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['example']:<8} {r['reading']:<10} {r['loop']:<6} {r['algorithm']:<6} "
            f"{r['status']:<9} {r['final_attitude_error_deg']:8.4f} "
            f"{r['max_attitude_error_deg']:8.4f} {r['final_ee_error_mm']:8.1f} "
            f"{r['max_ee_error_mm']:8.1f} {r['peak_joint_rate_rad_s']:7.3f} "
            f"{r['rate_limit_engaged_rows']:5d}  {r['singularity']}"
        )
    lines.append("att: deg, ee: mm, peak: rad/s; limit = rows with the joint-rate limit engaged")
    return "\n".join(lines)


def _g(v: float) -> str:
    return f"{v:.3g}"


def _claim_mark(v: bool | None) -> str:
    return "-" if v is None else ("yes" if v else "**no**")


def format_markdown(rows: list[dict[str, Any]]) -> str:
    """The tables REPRODUCTION.md quotes (``reproduce.md``): per example and reading, every
    loop variant and algorithm (status as the run ended: met, missed or failed), then the
    paper's claims evaluated on them (:func:`spacearm.experiments.study.evaluate_claims`)."""
    from spacearm.experiments.study import evaluate_claims

    out: list[str] = []
    cases = sorted({(r["example"], r["reading"]) for r in rows},
                   key=lambda c: (c[0], c[1] != "main", c[1]))
    for ex, reading in cases:
        mine = [r for r in rows if (r["example"], r["reading"]) == (ex, reading)]
        out.append(f"#### Example {ex} (`{reading}`, `{mine[0]['scenario']}`)\n")
        out.append("| loop | alg | status | att final / max (deg) | EE final / max (mm) "
                   "| peak rate (rad/s) | rate-limited cycles | singularity |")
        out.append("|---|---|---|---|---|---|---|---|")
        for r in mine:
            out.append(
                f"| {r['loop']} | {r['algorithm']} | {r['status']} "
                f"| {_g(r['final_attitude_error_deg'])} / {_g(r['max_attitude_error_deg'])} "
                f"| {_g(r['final_ee_error_mm'])} / {_g(r['max_ee_error_mm'])} "
                f"| {_g(r['peak_joint_rate_rad_s'])} | {r['rate_limit_engaged_cycles']} "
                f"| {r['singularity']} |")
        loops = [lp for lp in LOOPS if any(r["loop"] == lp for r in mine)]
        claims = {lp: evaluate_claims([r for r in mine if r["loop"] == lp],
                                          end="final") for lp in loops}
        names = list(dict.fromkeys(k for c in claims.values() for k in c))
        if names:
            out.append("\n| claim | " + " | ".join(loops) + " |")
            out.append("|---|" + "---|" * len(loops))
            for k in names:
                out.append(f"| `{k}` | "
                           + " | ".join(_claim_mark(claims[lp].get(k)) for lp in loops) + " |")
        for r in mine:
            if r["status"] == "failed":
                out.append(f"\n{r['loop']} {r['algorithm']} failed: {r['reason']}")
        out.append("")
    out.append("att: deg, EE: mm, final / max, from the references (which end at the targets); "
               "claims as in the criteria above (`evaluate_claims`).")
    return "\n".join(out) + "\n"


def reproduce_dynamic(out: Path, scen_dir: Path | None = None,
                      algorithms=COMPARED) -> list[dict[str, Any]]:
    """``simulate --dynamic`` of every example's main reading x ``algorithms`` (logs in
    ``out/exampleN/ALGORITHM.csv``): the rows of REPRODUCTION.md's dynamic table."""
    from spacearm.runners.dynamic import simulate_dynamic

    rows = []
    for ex, reading, path in find_cases(scen_dir or default_scenario_dir()):
        if reading != "main":
            continue
        scen = load_scenario(path)
        for alg in algorithms:
            res = simulate_dynamic(scen, out / f"example{ex}" / f"{alg}.csv", algorithm=alg)
            s = res.summary
            rows.append({"example": ex, "reading": reading, "loop": "dynamic",
                         "algorithm": alg, "scenario": path.name, "status": res.status,
                         "reason": res.reason, **{k: s[k] for k in (
                             "final_attitude_error_deg", "max_attitude_error_deg",
                             "final_ee_error_mm", "max_ee_error_mm", "peak_joint_rate_rad_s",
                             "peak_joint_torque_Nm", "servo_saturated_rows",
                             "rate_limit_engaged_rows", "rate_limit_engaged_cycles",
                             "singularity")}})
    return rows


def format_dynamic_markdown(rows: list[dict[str, Any]]) -> str:
    """REPRODUCTION.md's dynamic table (:func:`reproduce_dynamic`'s rows) and the claims
    evaluated on them."""
    from spacearm.experiments.study import evaluate_claims

    out = ["| ex | alg | status | att final / max (deg) | EE final / max (mm) "
           "| peak rate (rad/s) | peak torque (N m) | servo-saturated rows "
           "| rate-limited cycles |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['example']} | {r['algorithm']} | {r['status']} "
                   f"| {_g(r['final_attitude_error_deg'])} / {_g(r['max_attitude_error_deg'])} "
                   f"| {_g(r['final_ee_error_mm'])} / {_g(r['max_ee_error_mm'])} "
                   f"| {_g(r['peak_joint_rate_rad_s'])} | {_g(r['peak_joint_torque_Nm'])} "
                   f"| {r['servo_saturated_rows']} | {r['rate_limit_engaged_cycles']} |")
    out.append("\n| claim | dynamic |\n|---|---|")
    for ex in sorted({r["example"] for r in rows}):
        for k, v in evaluate_claims([r for r in rows if r["example"] == ex], end="final").items():
            out.append(f"| `{k}` | {_claim_mark(v)} |")
    for r in rows:
        if r["status"] != "met":
            out.append(f"\nEx{r['example']} {r['algorithm']} {r['status']}: {r['reason']}")
    return "\n".join(out) + "\n"


__all__ = ["reproduce", "reproduce_dynamic", "format_table", "format_markdown",
           "format_dynamic_markdown", "find_cases", "default_scenario_dir"]
