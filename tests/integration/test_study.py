"""The parameter study as a sweep (sweeps/paper-study.toml; the criteria of
spacearm.experiments.study): variant URDFs keep the kinematics and scale the masses as
intended; the shipped study file expands to the 616 runs; a tiny study runs and its claims
come from the Parquet rows."""

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from spacearm.cli import main  # noqa: E402
from spacearm.experiments import study  # noqa: E402
from spacearm.experiments.sweep.spec import load_sweep, variant_urdf_text  # noqa: E402
from spacearm.model.robot import SpaceRobot  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ARM_MASS = 66.0  # shipped link masses 10 + 8 + 14 + 12 + 8 + 6 + 8 kg
Q0 = tuple(math.radians(a) for a in (0, -90, 0, 0, 0, 0, 0))


def _ee_at_q0(robot: SpaceRobot) -> np.ndarray:
    ws = robot.workspace()
    ws.compute(robot.state())
    return ws.p_ee_world.copy()


@pytest.mark.parametrize("link_factor,base_factor", [(3.0, 1.0), (5.0, 0.5), (2.0, 2.0)])
def test_variant_keeps_kinematics_and_scales_mass(tmp_path, link_factor, base_factor):
    shipped = SpaceRobot.builtin("zhou2017")
    f = tmp_path / "v.urdf"
    f.write_text(variant_urdf_text(shipped.urdf_text, "base_link", link_factor, base_factor))
    robot = SpaceRobot.from_urdf(f, ee_link="tcp", q0=Q0)
    assert robot.n == 7
    np.testing.assert_allclose(_ee_at_q0(robot), [0.985, 0.0, 1.65], atol=1e-6)
    assert robot.total_mass == pytest.approx(300 * base_factor + link_factor * ARM_MASS,
                                             rel=1e-12)
    for k in range(1, shipped.model.njoints):  # inertias scale with the masses, CoMs unchanged
        a, b = shipped.model.inertias[k], robot.model.inertias[k]
        fac = base_factor if k == 1 else link_factor
        assert b.mass == pytest.approx(fac * a.mass)
        np.testing.assert_allclose(b.lever, a.lever, atol=1e-12)
        np.testing.assert_allclose(b.inertia, fac * a.inertia, rtol=1e-12, atol=1e-12)


def test_paper_study_file_is_the_616_run_grid():
    plan = load_sweep(ROOT / "sweeps" / "paper-study.toml")
    assert len(plan.runs) == 616 and plan.duplicates == 56 and plan.claims == "zhou2017"
    robots = {(r.inputs["link_mass_factor"], r.inputs["base_mass_factor"]) for r in plan.runs}
    assert len(robots) == 12
    for r in plan.runs:  # ramps 0.2 T, k_ee = k_att, the shipped rate limit and start pose
        doc = tomllib.loads(r.scenario_toml)
        assert doc["task"]["ramp_s"] == pytest.approx(0.2 * doc["task"]["duration_s"])
        assert doc["planner"]["k_ee"] == doc["planner"]["k_att"] == r.inputs["gain"]
        assert doc["robot"]["q0_deg"] == [0.0, -90.0, 0.0, 0.0, 0.0, 0.0, 0.0]


def test_tiny_study_claims_from_parquet(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(f"""
[sweep]
name = "tiny-study"
map = ["link_mass_factor", "gain"]
claims = "zhou2017"
[axes]
scenario = ["{ROOT / 'scenarios' / 'paper-example2.toml'}"]
planner = ["rns", "ej", "tprns"]
link_mass_factor = [3]
duration_s = [4]
gain = [1]
""")
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--workers", "1"]) == 0
    doc = json.loads((out / "claims.json").read_text())
    (cell,) = doc["cells"]
    claims = cell["claims"]
    for key in ("ex2_rns_fails", "ex2_ej_fails", "ex2_tprns_stable", "ex2_tprns_attitude",
                "ex2_all"):
        assert isinstance(claims[key], bool)
    assert claims["ex2_all"] == (claims["ex2_rns_fails"] and claims["ex2_ej_fails"]
                                 and claims["ex2_tprns_stable"] and claims["ex2_tprns_attitude"])
    assert claims["ex2_rns_fails"] == (not study.performs(cell["runs"]["rns"], end="target"))
    assert doc["variants"][0]["robot"] == "m3x-b300" and cell["duration_s"] == 4.0
    assert (out / "claims.md").read_text().startswith("# spacearm parameter study")
    assert "claims.md" in (out / "summary.md").read_text()


def test_criteria_are_applied_as_stated():
    ok = {"status": "met", "final_attitude_error_deg": 0.05, "final_ee_error_mm": 4.9,
          "max_attitude_error_deg": 0.05, "max_ee_error_mm": 4.9, "rate_limit_engaged_rows": 0}
    assert study.performs(ok, end="final") and study.tracks(ok)
    assert not study.performs({**ok, "rate_limit_engaged_rows": 1}, end="final")
    assert not study.performs({**ok, "final_ee_error_mm": 5.1}, end="final")
    # judged on the errors named: a sweep row's from the targets
    tg = {**ok, "target_attitude_error_deg": 0.2, "target_ee_error_mm": 1.0}
    assert study.performs(ok, end="final") and not study.performs(tg, end="target")
    with pytest.raises(ValueError, match="end 'last'"):
        study.evaluate_claims([{**ok, "example": 1, "algorithm": "rns"}], end="last")
    assert study._ordered([1.0, 2.0, 3.0], 1e-3) and not study._ordered([1.0, 1.0 + 1e-9], 1e-6)
