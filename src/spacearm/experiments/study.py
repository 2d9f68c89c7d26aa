"""Parameter study: does a robot consistent with the paper's stated facts make its claims hold?

Table 1 of Zhou et al. (IJAC 2017) is lost (docs/paper-notes.md, notes R1-R7).
What the text fixes is kept in every variant: 7 revolute joints, the geometry (TCP at
(985, 0, 1650) mm at q0 = (0, -90, 0, 0, 0, 0, 0) deg), the inertial origin at the base CoM.
The unknowns are varied: link masses (inertias scaled with them), base mass (inertia scaled
proportionally), the duration T, and the feedback gains k_ee = k_att = k.

The study is the sweep ``sweeps/paper-study.toml`` (variants: link-mass and base-mass
factors applied to ``models/zhou2017_7dof.urdf``, masses and inertias only, so every joint
origin, axis and CoM position and hence the kinematics are the shipped robot's; the paper's
example scenarios; T with ramps 0.2 T; gains k_ee = k_att = k), run by ``spacearm sweep``.

Claims (notes X5-X7) are evaluated per variant and
reading from the sweep's Parquet rows with the fixed criteria in :data:`CRITERIA` (chosen
before any study result was seen, applied to every variant alike; see :func:`evaluate_claims`):
:func:`claims_step` is the sweep's post-processing step ``zhou2017``
(:mod:`spacearm.experiments.sweep.post`), which writes ``claims.md`` and ``claims.json``.

``python -m spacearm.experiments.study --out DIR`` is an alias of
``spacearm sweep sweeps/paper-study.toml --out DIR``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from spacearm.experiments.paths import default_scenario_dir
from spacearm.experiments.sweep.metrics import METRICS
from spacearm.experiments.sweep.post import PostResult
from spacearm.planners.registry import COMPARED, PAPER

#: The planners the claims compare (the paper's three and ours).
ALGORITHMS = COMPARED
PAPER_ALGS = PAPER

# ----------------------------------------------------------------------------- criteria

#: the outcomes of a run that ran to its end (spacearm.runners.outcome)
RAN = ("met", "missed")
#: Fixed criteria (written before the study was run; the same for every variant).
CRITERIA: dict[str, Any] = {
    "att_tol_deg": 0.1,   # a task is "performed" if its final error is within these ...
    "ee_tol_mm": 5.0,
    "order_gap_att_deg": 1e-6,  # ... an ordering a < b holds only if b - a exceeds these
    "order_gap_ee_mm": 1e-3,    # (smaller gaps are numerical noise: not an ordering)
    "text": {
        "performs": "ran to the end (met or missed), final attitude error <= 0.1 deg, final "
                    "EE error <= 5 mm and the joint-rate limit never engaged",
        "fails": "not 'performs'",
        "tracks": "max attitude error <= 0.1 deg and max EE error <= 5 mm over the run "
                  "('real and desired curves almost coincide')",
        "stable": "ran to the end (met or missed) and the joint-rate limit never engaged",
        "achieves attitude": "final attitude error <= 0.1 deg",
        "sacrifices EE": "final EE error > 5 mm",
        "ordering a < b": "max error of a + gap < max error of b "
                          "(gap 1e-6 deg / 1e-3 mm); also reported on final errors",
        "feasible": "some planner (rns, ej, tprns or ctp) performs Example 1 (main reading)",
    },
}


#: The end errors a claim judges, as the prefix of the run summary's keys
#: (docs/log-format.md, "The summary"): ``"target"``, the last state's errors from the targets
#: (what the verdict judges; a sweep row's columns, :mod:`spacearm.experiments.sweep.metrics`),
#: or ``"final"``, the last row's tracking errors from the references (``reproduce``'s rows;
#: its open-loop kinematic references end at the targets).
ENDS = ("target", "final")


def performs(r: dict[str, Any], *, end: str) -> bool:
    """``r`` ran to its end within the criteria, judged on its ``end`` errors (:data:`ENDS`)."""
    return (r["status"] in RAN
            and r[f"{end}_attitude_error_deg"] <= CRITERIA["att_tol_deg"]
            and r[f"{end}_ee_error_mm"] <= CRITERIA["ee_tol_mm"]
            and r["rate_limit_engaged_rows"] == 0)


def tracks(r: dict[str, Any]) -> bool:
    return (r["status"] in RAN
            and r["max_attitude_error_deg"] <= CRITERIA["att_tol_deg"]
            and r["max_ee_error_mm"] <= CRITERIA["ee_tol_mm"])


def stable(r: dict[str, Any]) -> bool:
    return r["status"] in RAN and r["rate_limit_engaged_rows"] == 0


def _ordered(vals: list[float], gap: float) -> bool:
    """vals[0] < vals[1] < ... with every step larger than ``gap`` (non-finite: False)."""
    if not all(v is not None and math.isfinite(v) for v in vals):
        return False
    return all(b - a > gap for a, b in itertools.pairwise(vals))


def evaluate_claims(rows: list[dict[str, Any]], *, end: str) -> dict[str, bool]:
    """The claims of one example and reading, from its rows (one per algorithm), the final
    errors being the rows' ``end`` errors (:data:`ENDS`).

    Keys are prefixed ``exN_``; only the claims of the example present are returned.
    Claims needing an algorithm that was not run are omitted.
    """
    by = {r["algorithm"]: r for r in rows}
    exs = {r["example"] for r in rows}
    if len(exs) != 1:
        raise ValueError("evaluate_claims: rows of exactly one example and reading expected")
    if end not in ENDS:
        raise ValueError(f"evaluate_claims: end {end!r}: expected one of {ENDS}")
    ex = exs.pop()
    ga, ge = CRITERIA["order_gap_att_deg"], CRITERIA["order_gap_ee_mm"]
    out: dict[str, bool] = {}
    have = all(a in by for a in PAPER_ALGS)

    def att(a, k="max"):
        return by[a][f"{k}_attitude_error_deg"]

    def ee(a, k="max"):
        return by[a][f"{k}_ee_error_mm"]

    if ex == 1 and have:
        out["ex1_all_perform"] = all(performs(by[a], end=end) for a in PAPER_ALGS)
        out["ex1_curves_coincide"] = all(tracks(by[a]) for a in PAPER_ALGS)
        out["ex1_att_order_tprns_rns_ej"] = _ordered([att("tprns"), att("rns"), att("ej")], ga)
        out["ex1_ee_order_tprns_ej_rns"] = _ordered([ee("tprns"), ee("ej"), ee("rns")], ge)
        out["ex1_att_order_final"] = _ordered(
            [att("tprns", end), att("rns", end), att("ej", end)], ga)
        out["ex1_ee_order_final"] = _ordered(
            [ee("tprns", end), ee("ej", end), ee("rns", end)], ge)
        out["ex1_all"] = (out["ex1_all_perform"] and out["ex1_att_order_tprns_rns_ej"]
                          and out["ex1_ee_order_tprns_ej_rns"])
    if ex == 2 and have:
        t = by["tprns"]
        out["ex2_rns_fails"] = not performs(by["rns"], end=end)
        out["ex2_ej_fails"] = not performs(by["ej"], end=end)
        out["ex2_tprns_stable"] = stable(t)
        out["ex2_tprns_attitude"] = t["status"] in RAN and (
            t[f"{end}_attitude_error_deg"] <= CRITERIA["att_tol_deg"])
        out["ex2_tprns_sacrifices_ee"] = t[f"{end}_ee_error_mm"] > CRITERIA["ee_tol_mm"]
        out["ex2_all"] = (out["ex2_rns_fails"] and out["ex2_ej_fails"]
                          and out["ex2_tprns_stable"] and out["ex2_tprns_attitude"])
    if ex == 3 and have:
        out["ex3_all_reactionless"] = all(performs(by[a], end=end) for a in PAPER_ALGS)
        out["ex3_tprns_smallest_att"] = (
            _ordered([att("tprns"), att("rns")], ga) and _ordered([att("tprns"), att("ej")], ga))
        out["ex3_all"] = out["ex3_all_reactionless"] and out["ex3_tprns_smallest_att"]
    if ex == 1 and "ctp" in by:
        out["ex1_ctp_performs"] = performs(by["ctp"], end=end)
    if ex == 2 and "ctp" in by:
        out["ex2_ctp_attitude"] = by["ctp"]["status"] in RAN and (
            by["ctp"][f"{end}_attitude_error_deg"] <= CRITERIA["att_tol_deg"])
    if ex == 3 and "ctp" in by:
        out["ex3_ctp_performs"] = performs(by["ctp"], end=end)
    if ex == 1:
        out["ex1_feasible"] = any(performs(r, end=end) for r in rows)
    return out


# ----------------------------------------------------------------------------- robots

#: The fixed start pose of every study run (deg).
Q0_DEG = (0, -90, 0, 0, 0, 0, 0)


def robot_id(link_factor: float, base_mass: float) -> str:
    return f"m{link_factor:g}x-b{base_mass:g}"


def robot_properties(robot) -> dict[str, Any]:
    """Mass, EE position and the q0 quantities that decide the outcome (I_M, J_M P, and the
    eigenvalues of J_M P J_M^+, which set TP-RNS's end-effector residual, notes E12), for a
    :class:`~spacearm.model.robot.SpaceRobot` at its ``q0``."""
    ws = robot.workspace()
    ws.compute(robot.state())
    I_M, J_M = ws.I_M.copy(), ws.J_M.copy()
    P = np.eye(robot.n) - np.linalg.pinv(I_M) @ I_M
    ev = np.sort(np.linalg.eigvals(J_M @ P @ np.linalg.pinv(J_M)).real)
    sv = lambda A: [float(v) for v in np.linalg.svd(A, compute_uv=False)]  # noqa: E731
    return {
        "total_mass_kg": robot.total_mass,
        "ee_q0_mm": [float(v) * 1e3 for v in ws.p_ee_world],
        "sv_I_M": sv(I_M),
        "sv_J_M_P": sv(J_M @ P),
        "eig_J_M_P_J_M_pinv": [float(v) for v in ev],
    }


def _json_default(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.bool_):
        return bool(v)
    raise TypeError(type(v))


def summarize(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per variant (robot, T, k): for every claim, the readings where it holds; and whether
    every claim holds on the main readings / for some choice of readings."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for c in cells:
        groups.setdefault((c["robot"], c["duration_s"], c["gain"]), []).append(c)
    out = []
    for (rid, T, k), cs in groups.items():
        claims: dict[str, dict[str, bool]] = {}
        for c in cs:
            for name, ok in c["claims"].items():
                claims.setdefault(name, {})[c["reading"]] = bool(ok)
        v = {"robot": rid, "link_factor": cs[0]["link_factor"],
             "base_mass_kg": cs[0]["base_mass_kg"], "duration_s": T, "gain": k,
             "claims": claims}
        per_ex = {}
        for ex in sorted({c["example"] for c in cs}):
            key = f"ex{ex}_all"
            readings = claims.get(key, {})
            per_ex[ex] = {"main": readings.get("main", False), "any": any(readings.values())}
        v["every_claim_main_readings"] = bool(per_ex) and all(p["main"] for p in per_ex.values())
        v["every_claim_some_reading"] = bool(per_ex) and all(p["any"] for p in per_ex.values())
        out.append(v)
    return out


#: Columns of the markdown table (claim key, header).
TABLE_CLAIMS = (
    ("ex1_feasible", "Ex1 feasible"),
    ("ex1_all_perform", "Ex1 all perform"),
    ("ex1_att_order_tprns_rns_ej", "Ex1 att TP<RNS<EJ"),
    ("ex1_ee_order_tprns_ej_rns", "Ex1 EE TP<EJ<RNS"),
    ("ex2_rns_fails", "Ex2 RNS fails"),
    ("ex2_ej_fails", "Ex2 EJ fails"),
    ("ex2_tprns_stable", "Ex2 TP stable"),
    ("ex2_tprns_attitude", "Ex2 TP att"),
    ("ex3_all_reactionless", "Ex3 all perform"),
    ("ex3_tprns_smallest_att", "Ex3 TP att smallest"),
    ("ex1_ctp_performs", "Ex1 CTP performs"),
    ("ex3_ctp_performs", "Ex3 CTP performs"),
)


def format_markdown(variants: list[dict[str, Any]], props: dict[str, dict[str, Any]]) -> str:
    lines = ["# spacearm parameter study", "",
             "Criteria (fixed in advance, same for every variant):", ""]
    lines += [f"- **{k}**: {v}" for k, v in CRITERIA["text"].items()]
    lines += ["", "Cells: readings where the claim holds / readings run "
              "(Ex1: main, minus105; Ex2: main, att330; Ex3: main, x210y70, x210z70).", ""]
    head = ["robot", "T s", "k /s"] + [h for _, h in TABLE_CLAIMS] + ["all (main)", "all (some)"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v in variants:
        cells = [v["robot"], f"{v['duration_s']:g}", f"{v['gain']:g}"]
        for key, _ in TABLE_CLAIMS:
            r = v["claims"].get(key)
            cells.append("-" if r is None else f"{sum(r.values())}/{len(r)}")
        cells += ["yes" if v["every_claim_main_readings"] else "no",
                  "yes" if v["every_claim_some_reading"] else "no"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Robots at q0 (eigenvalues of J_M P J_M^+ set TP-RNS's EE residual, notes E12):",
              "", "| robot | total mass kg | sv(I_M) | sv(J_M P) | eig(J_M P J_M^+) |",
              "|---|---|---|---|---|"]
    for rid, p in props.items():
        f = lambda xs: ", ".join(f"{x:.3g}" for x in xs)  # noqa: E731
        lines.append(f"| {rid} | {p['total_mass_kg']:.0f} | {f(p['sv_I_M'])} | "
                     f"{f(p['sv_J_M_P'])} | {f(p['eig_J_M_P_J_M_pinv'])} |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- the sweep's rows

#: the study's scenarios: ``paper-exampleN[-READING]`` (reading "main" when absent)
_SCENARIO = re.compile(r"^paper-example(\d)(?:-(.+))?$")
#: the run summary's keys a claim row keeps (docs/log-format.md, "The summary"): sweep
#: columns of the same names (:data:`~spacearm.experiments.sweep.metrics.METRICS`)
ROW_KEYS = tuple(m.name for m in METRICS if m.name != "peak_joint_torque_Nm")


def claim_row(r: dict[str, Any]) -> dict[str, Any]:
    """A sweep row's outcome and metrics, what :func:`evaluate_claims` reads (``end``
    ``"target"``)."""
    return {"algorithm": r["planner"], "status": r["status"], "reason": r["reason"],
            **{k: r[k] for k in ROW_KEYS}}


def _robot_of(r: dict[str, Any], out: Path):
    from spacearm.config.scenario import parse_scenario

    return parse_scenario(tomllib.loads(r["scenario_toml"]), "claims.toml", out).build_robot()


def evaluate(rows: list[dict[str, Any]], out: Path) -> dict[str, Any]:
    """Cells, variants and robot properties of the study, from the sweep rows: one cell per
    (robot variant, T, k, example, reading), its rows (one per planner) through
    :func:`evaluate_claims`, the variants through :func:`summarize`. Example and reading come
    from the scenario's file name (``paper-exampleN[-READING].toml``)."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        m = _SCENARIO.match(str(r.get("scenario")))
        if not m or r["mode"] != "kinematic":
            continue
        lf = float(r.get("link_mass_factor") or 1.0)
        bf = float(r.get("base_mass_factor") or 1.0)
        scen = tomllib.loads(r["scenario_toml"])
        T = float(scen["task"]["duration_s"])
        k = float(scen["planner"].get("k_ee", 0.0))
        groups.setdefault((lf, bf, T, k, int(m.group(1)), m.group(2) or "main"), []).append(r)
    props: dict[str, dict[str, Any]] = {}
    base_kg: dict[tuple[float, float], float] = {}
    cells = []
    for (lf, bf, T, k, ex, reading), rs in groups.items():
        if (lf, bf) not in base_kg:
            robot = _robot_of(rs[0], out)
            base_kg[(lf, bf)] = robot.link_masses[robot.base_link]
            rid = robot_id(lf, base_kg[(lf, bf)])
            props[rid] = {"link_factor": lf, "base_mass_kg": base_kg[(lf, bf)],
                          **robot_properties(robot)}
        bm = base_kg[(lf, bf)]
        runs = {r["planner"]: claim_row(r) for r in rs}
        cell = {"robot": robot_id(lf, bm), "link_factor": lf, "base_mass_kg": bm,
                "duration_s": T, "gain": k, "example": ex, "reading": reading,
                "keys": {r["planner"]: r["key"] for r in rs}, "runs": runs}
        cell["claims"] = evaluate_claims([{"example": ex, **row} for row in runs.values()],
                                         end="target")
        cells.append(cell)
    order = {(c["link_factor"], c["base_mass_kg"], c["duration_s"], c["gain"]): i
             for i, c in enumerate(sorted(cells, key=lambda c: (
                 c["duration_s"] != 10.0 or c["gain"] != 0.0, c["link_factor"],
                 c["base_mass_kg"], c["duration_s"], c["gain"])))}
    cells.sort(key=lambda c: (order[(c["link_factor"], c["base_mass_kg"], c["duration_s"],
                                     c["gain"])], c["example"], c["reading"] != "main",
                              c["reading"]))
    props = dict(sorted(props.items(), key=lambda kv: (kv[1]["link_factor"],
                                                       kv[1]["base_mass_kg"])))
    return {"criteria": CRITERIA, "robots": props, "variants": summarize(cells),
            "cells": cells}


def claims_step(rows: list[dict[str, Any]], out: Path) -> PostResult:
    """The sweep's post-processing step ``zhou2017`` (``[sweep] claims = "zhou2017"``): writes
    ``claims.json`` and ``claims.md`` for the rows of a sweep directory."""
    from spacearm.telemetry.outputs import write_text

    doc = evaluate(rows, out)
    write_text(out / "claims.json", json.dumps(doc, indent=1, default=_json_default),
               "the claims")
    write_text(out / "claims.md", format_markdown(doc["variants"], doc["robots"]), "the claims")
    return PostResult([out / "claims.md"],
                      "The paper's claims, evaluated on these rows: [claims.md](claims.md)")


def main(argv: list[str] | None = None) -> int:
    """``python -m spacearm.experiments.study --out DIR``: an alias of
    ``spacearm sweep sweeps/paper-study.toml --out DIR`` (then prints DIR/claims.md)."""
    import sys

    from spacearm.errors import InputError, RunFailure
    from spacearm.experiments.sweep.commands import sweep_command

    ap = argparse.ArgumentParser(prog="python -m spacearm.experiments.study",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="output directory (the sweep's DIR)")
    ap.add_argument("--resume", action="store_true", help="continue into DIR")
    ap.add_argument("--workers", type=int, help="LocalCluster worker processes")
    a = ap.parse_args(argv)
    sweep = default_scenario_dir().parent / "sweeps" / "paper-study.toml"
    args = argparse.Namespace(sweep=str(sweep), out=a.out, scheduler=None, workers=a.workers,
                              limit=None, resume=a.resume, no_report=False)
    try:
        rc = sweep_command(args)
    except InputError as exc:
        print(f"spacearm: error: {exc}", file=sys.stderr)
        return 2
    except RunFailure as exc:
        print(f"spacearm: run failed: {exc}", file=sys.stderr)
        return 1
    claims = Path(a.out) / "claims.md"
    if rc == 0 and claims.is_file():
        print(claims.read_text())
    return rc


if __name__ == "__main__":
    from spacearm.telemetry.outputs import closed_pipe_safe

    raise SystemExit(closed_pipe_safe(main))
