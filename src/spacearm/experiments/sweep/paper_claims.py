"""The paper's claims evaluated on a sweep's rows (``[sweep] claims = "zhou2017"``).

Rows are grouped into the study's cells, one per (robot variant, T, k, example, reading); each
cell's rows (one per planner) go through
:func:`~spacearm.experiments.study.evaluate_claims`, the variants through
:func:`~spacearm.experiments.study.summarize`, and the tables are
:func:`~spacearm.experiments.study.format_markdown`'s. Example and reading come from the
scenario's file name (``paper-exampleN[-READING].toml``). Writes ``claims.json`` beside
``claims.md``.
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path
from typing import Any

_NAME = re.compile(r"^paper-example(\d)(?:-(.+))?$")


def claim_row(r: dict[str, Any]) -> dict[str, Any]:
    """A sweep row in the study's vocabulary (``evaluate_claims`` keys)."""
    return {
        "algorithm": r["planner"], "status": r["status"], "reason": r["reason"],
        "final_attitude_error_deg": r["final_att_err_deg"],
        "max_attitude_error_deg": r["max_att_err_deg"],
        "final_ee_error_mm": r["final_ee_err_mm"], "max_ee_error_mm": r["max_ee_err_mm"],
        "peak_joint_rate_rad_s": r["peak_joint_rate_rad_s"], "singularity": r["singularity"],
        "rate_limit_engaged_rows": r["rate_limit_cycles"], "min_sv_J_M_P": r["min_sv_J_M_P"],
    }


def _robot_of(r: dict[str, Any], out: Path):
    from spacearm.config.scenario import parse_scenario

    return parse_scenario(tomllib.loads(r["scenario_toml"]), "claims.toml", out).build_robot()


def evaluate(rows: list[dict[str, Any]], out: Path) -> dict[str, Any]:
    """Cells, variants and robot properties of the study, from the sweep rows."""
    from spacearm.experiments import study

    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        m = _NAME.match(str(r.get("scenario")))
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
            rid = study.robot_id(lf, base_kg[(lf, bf)])
            props[rid] = {"link_factor": lf, "base_mass_kg": base_kg[(lf, bf)],
                          **study.robot_properties(robot)}
        bm = base_kg[(lf, bf)]
        runs = {r["planner"]: claim_row(r) for r in rs}
        cell = {"robot": study.robot_id(lf, bm), "link_factor": lf, "base_mass_kg": bm,
                "duration_s": T, "gain": k, "example": ex, "reading": reading,
                "keys": {r["planner"]: r["key"] for r in rs}, "runs": runs}
        cell["claims"] = study.evaluate_claims(
            [{"example": ex, **row} for row in runs.values()])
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
    return {"criteria": study.CRITERIA, "robots": props, "variants": study.summarize(cells),
            "cells": cells}


def claims_markdown(rows: list[dict[str, Any]], out: Path) -> str:
    """``claims.md`` text (and ``claims.json`` written) for the rows of a sweep directory."""
    from spacearm.experiments import study

    doc = evaluate(rows, out)
    from spacearm.telemetry.outputs import write_text

    write_text(out / "claims.json", json.dumps(doc, indent=1, default=study._json_default),
               "the claims")
    return study.format_markdown(doc["variants"], doc["robots"])


__all__ = ["claim_row", "claims_markdown", "evaluate"]
