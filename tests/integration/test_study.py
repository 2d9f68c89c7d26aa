"""Smoke test of the parameter study (src/spacearm/study.py): variant URDFs keep the
kinematics and scale the masses as intended; one tiny study cell runs and evaluates claims."""

import json
import math
import tomllib

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from spacearm.experiments import study  # noqa: E402
from spacearm.model.robot import SpaceRobot  # noqa: E402

ARM_MASS = 66.0  # shipped link masses 10 + 8 + 14 + 12 + 8 + 6 + 8 kg
Q0 = tuple(math.radians(a) for a in (0, -90, 0, 0, 0, 0, 0))


def _ee_at_q0(robot: SpaceRobot) -> np.ndarray:
    ws = robot.workspace()
    ws.compute(robot.state())
    return ws.p_ee_world.copy()


@pytest.mark.parametrize("link_factor,base_mass", [(3.0, 300.0), (5.0, 150.0), (2.0, 600.0)])
def test_variant_keeps_kinematics_and_scales_mass(tmp_path, link_factor, base_mass):
    urdf = study.write_variant(tmp_path, link_factor, base_mass)
    robot = SpaceRobot.from_urdf(urdf, ee_link="tcp", q0=Q0)
    assert robot.n == 7
    np.testing.assert_allclose(_ee_at_q0(robot), [0.985, 0.0, 1.65], atol=1e-6)
    assert robot.total_mass == pytest.approx(base_mass + link_factor * ARM_MASS, rel=1e-12)
    shipped = SpaceRobot.builtin("zhou2017")
    for k in range(1, shipped.model.njoints):  # inertias scale with the masses, CoMs unchanged
        a, b = shipped.model.inertias[k], robot.model.inertias[k]
        f = (base_mass / 300.0) if k == 1 else link_factor
        assert b.mass == pytest.approx(f * a.mass)
        np.testing.assert_allclose(b.lever, a.lever, atol=1e-12)
        np.testing.assert_allclose(b.inertia, f * a.inertia, rtol=1e-12, atol=1e-12)


def test_scenario_file_references_variant(tmp_path):
    urdf = study.write_variant(tmp_path, 2.0, 300.0)
    case = next(p for e, r, p in study.find_cases(study.default_scenario_dir()) if e == 2)
    p = study.write_scenario(urdf.parent, case, 20.0, 5.0)
    doc = tomllib.loads(p.read_text())
    src = tomllib.loads(case.read_text())
    assert doc["robot"]["urdf"] == "../variant.urdf" and doc["robot"]["ee_link"] == "tcp"
    assert doc["robot"]["joint_rate_limit_rad_s"] == 2.0
    assert doc["task"]["ee_displacement_mm"] == src["task"]["ee_displacement_mm"]
    assert doc["task"]["duration_s"] == 20.0 and doc["task"]["ramp_s"] == 4.0
    assert doc["planner"]["k_ee"] == doc["planner"]["k_att"] == 5.0
    assert doc["planner"]["sigma0"] == src["planner"]["sigma0"]


def test_tiny_cell_runs_and_evaluates_claims(tmp_path):
    scen = study.default_scenario_dir() / "paper-example2.toml"
    cells = study.run_study(tmp_path, robots=[(3.0, 300.0)], configs=[(4.0, 1.0)],
                            cases=[(2, "main", scen)], algorithms=("rns", "ej", "tprns"),
                            jobs=1, progress=False)
    assert len(cells) == 1
    claims = cells[0]["claims"]
    for key in ("ex2_rns_fails", "ex2_ej_fails", "ex2_tprns_stable", "ex2_tprns_attitude",
                "ex2_all"):
        assert isinstance(claims[key], bool)
    assert claims["ex2_all"] == (claims["ex2_rns_fails"] and claims["ex2_ej_fails"]
                                 and claims["ex2_tprns_stable"] and claims["ex2_tprns_attitude"])
    doc = json.loads((tmp_path / "study.json").read_text())
    assert doc["variants"][0]["robot"] == "m3x-b300" and doc["cells"][0]["claims"] == claims
    assert (tmp_path / "study.md").read_text().startswith("# spacearm parameter study")


def test_criteria_are_applied_as_stated():
    ok = {"status": "completed", "final_attitude_error_deg": 0.05, "final_ee_error_mm": 4.9,
          "max_attitude_error_deg": 0.05, "max_ee_error_mm": 4.9, "rate_limit_engaged_rows": 0}
    assert study.performs(ok) and study.tracks(ok)
    assert not study.performs({**ok, "rate_limit_engaged_rows": 1})
    assert not study.performs({**ok, "final_ee_error_mm": 5.1})
    assert study._ordered([1.0, 2.0, 3.0], 1e-3) and not study._ordered([1.0, 1.0 + 1e-9], 1e-6)
