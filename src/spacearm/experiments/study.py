"""Parameter study: does a robot consistent with the paper's stated facts make its claims hold?

Table 1 of Zhou et al. (IJAC 2017) is lost (docs/paper-notes.md, notes R1-R7).
What the text fixes is kept in every variant: 7 revolute joints, the geometry (TCP at
(985, 0, 1650) mm at q0 = (0, -90, 0, 0, 0, 0, 0) deg), the inertial origin at the base CoM.
The unknowns are varied: link masses (inertias scaled with them), base mass (inertia scaled
proportionally), the duration T, and the feedback gains k_ee = k_att = k.

Each variant URDF is generated from ``models/zhou2017_7dof.urdf`` (masses and inertias only;
every joint origin, axis and CoM position is untouched, so the kinematics are the shipped
robot's). For each variant and (T, k) the paper's example scenarios (``scenarios/
paper-example*.toml``: [task] and [planner] copied, T and k replaced, ramps 0.2 T) are written
next to the URDF and run kinematically with :func:`spacearm.runners.plan.plan_scenario`.

Claims (notes X5-X7) are evaluated per variant and reading with the fixed
criteria in :data:`CRITERIA` (chosen before any study result was seen, applied to every
variant alike; see :func:`evaluate_claims`).

``python -m spacearm.experiments.study --out DIR [--quick]`` writes ``DIR/study.json`` and
``DIR/study.md``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import time
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from spacearm.experiments.reproduce import default_scenario_dir, find_cases
from spacearm.planners.registry import COMPARED, PAPER

# ----------------------------------------------------------------------------- the grid

#: The shipped robot (kg): base 300, arm 66 (link masses 10, 8, 14, 12, 8, 6, 8).
SHIPPED_BASE_MASS = 300.0
#: Link-mass factors (link inertias scale with the same factor).
LINK_FACTORS = (1.0, 2.0, 3.0, 5.0)
#: Base masses (kg); the base inertia scales with base_mass / 300.
BASE_MASSES = (150.0, 300.0, 600.0)
#: Stage A: every robot at T = 10 s, open loop.
STAGE_A_CONFIGS = ((10.0, 0.0),)
#: Stage B: duration and gains, on two fixed robots (shipped, and link masses x3).
STAGE_B_ROBOTS = ((1.0, 300.0), (3.0, 300.0))
STAGE_B_CONFIGS = ((10.0, 1.0), (10.0, 5.0), (20.0, 0.0), (20.0, 1.0), (20.0, 5.0))
#: Quick grid (smoke runs): two robots, open loop and k = 1, T = 10 s.
QUICK_ROBOTS = ((1.0, 300.0), (3.0, 300.0))
QUICK_CONFIGS = ((10.0, 0.0), (10.0, 1.0))
#: Ramp time as a fraction of T (T = 10 s -> the scenarios' 2 s ramps).
RAMP_FRACTION = 0.2
ALGORITHMS = COMPARED
PAPER_ALGS = PAPER
JOINT_RATE_LIMIT = 2.0
Q0_DEG = (0, -90, 0, 0, 0, 0, 0)

# ----------------------------------------------------------------------------- criteria

#: Fixed criteria (written before the study was run; the same for every variant).
CRITERIA: dict[str, Any] = {
    "att_tol_deg": 0.1,   # a task is "performed" if its final error is within these ...
    "ee_tol_mm": 5.0,
    "order_gap_att_deg": 1e-6,  # ... an ordering a < b holds only if b - a exceeds these
    "order_gap_ee_mm": 1e-3,    # (smaller gaps are numerical noise: not an ordering)
    "text": {
        "performs": "status completed, final attitude error <= 0.1 deg, final EE error <= 5 mm "
                    "and the joint-rate limit never engaged",
        "fails": "not 'performs'",
        "tracks": "max attitude error <= 0.1 deg and max EE error <= 5 mm over the run "
                  "('real and desired curves almost coincide')",
        "stable": "status completed and the joint-rate limit never engaged",
        "achieves attitude": "final attitude error <= 0.1 deg",
        "sacrifices EE": "final EE error > 5 mm",
        "ordering a < b": "max error of a + gap < max error of b "
                          "(gap 1e-6 deg / 1e-3 mm); also reported on final errors",
        "feasible": "some planner (rns, ej, tprns or ctp) performs Example 1 (main reading)",
    },
}


def performs(r: dict[str, Any]) -> bool:
    return (r["status"] == "completed"
            and r["final_attitude_error_deg"] <= CRITERIA["att_tol_deg"]
            and r["final_ee_error_mm"] <= CRITERIA["ee_tol_mm"]
            and r["rate_limit_engaged_rows"] == 0)


def tracks(r: dict[str, Any]) -> bool:
    return (r["status"] == "completed"
            and r["max_attitude_error_deg"] <= CRITERIA["att_tol_deg"]
            and r["max_ee_error_mm"] <= CRITERIA["ee_tol_mm"])


def stable(r: dict[str, Any]) -> bool:
    return r["status"] == "completed" and r["rate_limit_engaged_rows"] == 0


def _ordered(vals: list[float], gap: float) -> bool:
    """vals[0] < vals[1] < ... with every step larger than ``gap`` (non-finite: False)."""
    if not all(math.isfinite(v) for v in vals):
        return False
    return all(b - a > gap for a, b in itertools.pairwise(vals))


def evaluate_claims(rows: list[dict[str, Any]]) -> dict[str, bool]:
    """The claims of one example and reading, from its rows (one per algorithm).

    Keys are prefixed ``exN_``; only the claims of the example present are returned.
    Claims needing an algorithm that was not run are omitted.
    """
    by = {r["algorithm"]: r for r in rows}
    exs = {r["example"] for r in rows}
    if len(exs) != 1:
        raise ValueError("evaluate_claims: rows of exactly one example and reading expected")
    ex = exs.pop()
    ga, ge = CRITERIA["order_gap_att_deg"], CRITERIA["order_gap_ee_mm"]
    out: dict[str, bool] = {}
    have = all(a in by for a in PAPER_ALGS)

    def att(a, k="max"):
        return by[a][f"{k}_attitude_error_deg"]

    def ee(a, k="max"):
        return by[a][f"{k}_ee_error_mm"]

    if ex == 1 and have:
        out["ex1_all_perform"] = all(performs(by[a]) for a in PAPER_ALGS)
        out["ex1_curves_coincide"] = all(tracks(by[a]) for a in PAPER_ALGS)
        out["ex1_att_order_tprns_rns_ej"] = _ordered([att("tprns"), att("rns"), att("ej")], ga)
        out["ex1_ee_order_tprns_ej_rns"] = _ordered([ee("tprns"), ee("ej"), ee("rns")], ge)
        out["ex1_att_order_final"] = _ordered(
            [att("tprns", "final"), att("rns", "final"), att("ej", "final")], ga)
        out["ex1_ee_order_final"] = _ordered(
            [ee("tprns", "final"), ee("ej", "final"), ee("rns", "final")], ge)
        out["ex1_all"] = (out["ex1_all_perform"] and out["ex1_att_order_tprns_rns_ej"]
                          and out["ex1_ee_order_tprns_ej_rns"])
    if ex == 2 and have:
        t = by["tprns"]
        out["ex2_rns_fails"] = not performs(by["rns"])
        out["ex2_ej_fails"] = not performs(by["ej"])
        out["ex2_tprns_stable"] = stable(t)
        out["ex2_tprns_attitude"] = t["status"] == "completed" and (
            t["final_attitude_error_deg"] <= CRITERIA["att_tol_deg"])
        out["ex2_tprns_sacrifices_ee"] = t["final_ee_error_mm"] > CRITERIA["ee_tol_mm"]
        out["ex2_all"] = (out["ex2_rns_fails"] and out["ex2_ej_fails"]
                          and out["ex2_tprns_stable"] and out["ex2_tprns_attitude"])
    if ex == 3 and have:
        out["ex3_all_reactionless"] = all(performs(by[a]) for a in PAPER_ALGS)
        out["ex3_tprns_smallest_att"] = (
            _ordered([att("tprns"), att("rns")], ga) and _ordered([att("tprns"), att("ej")], ga))
        out["ex3_all"] = out["ex3_all_reactionless"] and out["ex3_tprns_smallest_att"]
    if ex == 1 and "ctp" in by:
        out["ex1_ctp_performs"] = performs(by["ctp"])
    if ex == 2 and "ctp" in by:
        out["ex2_ctp_attitude"] = by["ctp"]["status"] == "completed" and (
            by["ctp"]["final_attitude_error_deg"] <= CRITERIA["att_tol_deg"])
    if ex == 3 and "ctp" in by:
        out["ex3_ctp_performs"] = performs(by["ctp"])
    if ex == 1:
        out["ex1_feasible"] = any(performs(r) for r in rows)
    return out


# ----------------------------------------------------------------------------- variants

def shipped_urdf() -> Path:
    return Path(__file__).resolve().parents[1] / "models" / "zhou2017_7dof.urdf"


def robot_id(link_factor: float, base_mass: float) -> str:
    return f"m{link_factor:g}x-b{base_mass:g}"


def variant_urdf_text(link_factor: float, base_mass: float, source: Path | None = None) -> str:
    """The shipped URDF with link masses/inertias x ``link_factor`` and the base mass set to
    ``base_mass`` kg (its inertia x base_mass / 300). Geometry is untouched."""
    src = Path(source or shipped_urdf())
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.fromstring(src.read_text(encoding="utf-8"), parser=parser)
    base_name = None
    children = {j.find("child").get("link") for j in root.iter("joint")}
    for link in root.iter("link"):
        if link.get("name") not in children:
            base_name = link.get("name")
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass = inertial.find("mass")
        m = float(mass.get("value"))
        f = (base_mass / m) if link.get("name") == base_name else link_factor
        mass.set("value", repr(m * f))
        inertia = inertial.find("inertia")
        for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            if inertia.get(key) is not None:
                inertia.set(key, repr(float(inertia.get(key)) * f))
    note = ET.Comment(
        f" spacearm.experiments.study variant {robot_id(link_factor, base_mass)}: generated from "
        f"{src.name}; link masses and inertias x {link_factor:g}, base mass {base_mass:g} kg "
        f"(inertia x {base_mass / SHIPPED_BASE_MASS:g}). Geometry unchanged. ")
    root.insert(0, note)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_variant(out_dir: Path, link_factor: float, base_mass: float) -> Path:
    d = Path(out_dir) / "variants" / robot_id(link_factor, base_mass)
    d.mkdir(parents=True, exist_ok=True)
    p = d / "variant.urdf"
    p.write_text(variant_urdf_text(link_factor, base_mass), encoding="utf-8")
    return p


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def _toml(doc: dict[str, dict[str, Any]], header: str) -> str:
    lines = [f"# {h}" for h in header.splitlines()]
    for table, keys in doc.items():
        lines += ["", f"[{table}]"] + [f"{k} = {_toml_value(v)}" for k, v in keys.items()]
    return "\n".join(lines) + "\n"


def write_scenario(variant_dir: Path, case_path: Path, duration: float, gain: float) -> Path:
    """A scenario for the variant in ``variant_dir``: [task] and [planner] of ``case_path``
    with T = ``duration`` (ramps RAMP_FRACTION * T) and k_ee = k_att = ``gain``."""
    src = tomllib.loads(case_path.read_text(encoding="utf-8"))
    task = dict(src["task"])
    task["duration_s"] = float(duration)
    task["ramp_s"] = float(RAMP_FRACTION * duration)
    planner = dict(src["planner"])
    planner["k_ee"] = float(gain)
    planner["k_att"] = float(gain)
    doc = {
        "robot": {"urdf": "../variant.urdf", "ee_link": "tcp", "q0_deg": list(Q0_DEG),
                  "joint_rate_limit_rad_s": JOINT_RATE_LIMIT},
        "task": task,
        "planner": planner,
    }
    d = Path(variant_dir) / f"T{duration:g}-k{gain:g}"
    d.mkdir(parents=True, exist_ok=True)
    p = d / case_path.name
    p.write_text(_toml(doc, f"spacearm.experiments.study: {case_path.name} ([task], [planner] "
                            f"copied) on "
                            f"{Path(variant_dir).name}, T = {duration:g} s, k = {gain:g} /s"),
                 encoding="utf-8")
    return p


def robot_properties(urdf: Path) -> dict[str, Any]:
    """Mass, EE position and the q0 quantities that decide the outcome (I_M, J_M P, and the
    eigenvalues of J_M P J_M^+, which set TP-RNS's end-effector residual, notes E12)."""
    from spacearm.model.robot import SpaceRobot

    robot = SpaceRobot.from_urdf(urdf, ee_link="tcp", q0=tuple(np.radians(Q0_DEG)))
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


# ----------------------------------------------------------------------------- running

_KEYS = ("status", "reason", "final_attitude_error_deg", "max_attitude_error_deg",
         "final_ee_error_mm", "max_ee_error_mm", "peak_joint_rate_rad_s", "singularity",
         "rate_limit_engaged_rows", "min_sv_J_M_P")


def _run_one(job: tuple[str, str]) -> dict[str, Any]:
    from spacearm.config.scenario import load_scenario
    from spacearm.runners.plan import plan_scenario

    path, alg = job
    res = plan_scenario(load_scenario(path), None, algorithm=alg)
    row = {k: res.summary[k] for k in _KEYS if k in res.summary}
    row["status"], row["reason"] = res.status, res.reason
    return row


def run_study(out_dir: str | Path, quick: bool = False, *, robots=None, configs=None,
              cases=None, algorithms=ALGORITHMS, jobs: int | None = None,
              progress: bool = True) -> list[dict[str, Any]]:
    """Run the grid; write ``out_dir/study.json`` and ``out_dir/study.md``; return the cells.

    A cell is one (robot, T, k, example, reading) with its per-algorithm summaries and the
    claims booleans. ``robots``/``configs`` (lists of (link_factor, base_mass) and (T, k))
    replace the default grid; ``cases`` is a list of (example, reading, scenario path)
    (default: every ``scenarios/paper-example*.toml``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases = cases if cases is not None else find_cases(default_scenario_dir())
    if robots is not None or configs is not None:
        grid = [(r, c) for r in (robots or [(1.0, 300.0)]) for c in (configs or [(10.0, 0.0)])]
    elif quick:
        grid = [(r, c) for r in QUICK_ROBOTS for c in QUICK_CONFIGS]
    else:
        grid = [(r, c) for r in itertools.product(LINK_FACTORS, BASE_MASSES)
                for c in STAGE_A_CONFIGS]
        grid += [(r, c) for r in STAGE_B_ROBOTS for c in STAGE_B_CONFIGS]
    props: dict[str, dict[str, Any]] = {}
    cells: list[dict[str, Any]] = []
    job_list: list[tuple[str, str]] = []
    for (lf, bm), (T, k) in grid:
        rid = robot_id(lf, bm)
        urdf = Path(out) / "variants" / rid / "variant.urdf"
        if rid not in props:
            urdf = write_variant(out, lf, bm)
            props[rid] = {"link_factor": lf, "base_mass_kg": bm, **robot_properties(urdf)}
        for ex, reading, path in cases:
            scen = write_scenario(urdf.parent, Path(path), T, k)
            cells.append({"robot": rid, "link_factor": lf, "base_mass_kg": bm,
                          "duration_s": T, "gain": k, "example": ex, "reading": reading,
                          "scenario": str(scen.relative_to(out)), "runs": {}})
            job_list += [(str(scen), a) for a in algorithms]
    t0 = time.time()
    jobs = jobs or min(2, os.cpu_count() or 1)
    if jobs > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(jobs) as pool:
            results = []
            for i, r in enumerate(pool.imap(_run_one, job_list, chunksize=4), 1):
                results.append(r)
                if progress and i % 28 == 0:
                    print(f"[study] {i}/{len(job_list)} runs ({time.time() - t0:.0f} s)",
                          file=sys.stderr)
    else:
        results = []
        for i, j in enumerate(job_list, 1):
            results.append(_run_one(j))
            if progress and i % 28 == 0:
                print(f"[study] {i}/{len(job_list)} runs ({time.time() - t0:.0f} s)",
                      file=sys.stderr)
    it = iter(results)
    for cell in cells:
        for a in algorithms:
            cell["runs"][a] = next(it)
        rows = [{"example": cell["example"], "algorithm": a, **r} for a, r in cell["runs"].items()]
        cell["claims"] = evaluate_claims(rows)
    variants = summarize(cells)
    doc = {"criteria": CRITERIA, "robots": props, "variants": variants, "cells": cells,
           "elapsed_s": time.time() - t0,
           "grid": {"ramp_fraction": RAMP_FRACTION, "joint_rate_limit_rad_s": JOINT_RATE_LIMIT,
                    "algorithms": list(algorithms)}}
    from spacearm.telemetry.outputs import write_text

    write_text(out / "study.json", json.dumps(doc, indent=1, default=_json_default), "the study")
    write_text(out / "study.md", format_markdown(variants, props), "the study")
    return cells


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m spacearm.experiments.study",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="output directory (study.json, study.md)")
    ap.add_argument("--quick", action="store_true", help="a small grid (2 robots x 2 configs)")
    ap.add_argument("--jobs", type=int, default=None, help="worker processes (default <= 2)")
    a = ap.parse_args(argv)
    run_study(a.out, quick=a.quick, jobs=a.jobs)
    print((Path(a.out) / "study.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
