"""A sweep's ``[monte_carlo]`` table (issue 22): seeded draws of ``[plant]`` and ``[task]``
keys, each row with its drawn values and re-runnable alone; the report's success rate, the
cumulative distribution of the final errors and the worst runs."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from spacearm.config.scenario import parse_scenario
from spacearm.errors import InputError
from spacearm.experiments.sweep.report import mc_figure, mc_markdown, wilson_interval
from spacearm.experiments.sweep.spec import MC_RUN, MonteCarlo, load_sweep

ROOT = Path(__file__).resolve().parents[2]
BASE = (ROOT / "scenarios" / "paper-example1.toml").as_posix()

HEAD = f"""
[sweep]
name = "mc"
base = "{BASE}"

[success]
attitude_tol_deg = 0.05
ee_tol_mm = 1.0

[axes]
planner = ["optimal"]
mode = ["dynamic"]
"""

MC = """
[monte_carlo]
runs = {runs}
seed = 22

[monte_carlo.plant]
base_inertia_scale = {{uniform = [0.8, 1.2]}}
arm_inertia_scale = {{normal = [1.0, 0.05]}}
attitude_noise_deg = 0.01

[monte_carlo.task]
base_rate_deg_s = [{{uniform = [-0.05, 0.05]}}, 0.0, {{normal = [0.0, 0.01]}}]
"""


def sweep(tmp_path: Path, text: str, name: str = "mc.toml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return load_sweep(p)


def test_draws_are_seeded_and_do_not_depend_on_the_number_of_runs(tmp_path):
    a = sweep(tmp_path, HEAD + MC.format(runs=6), "a.toml")
    b = sweep(tmp_path, HEAD + MC.format(runs=3), "b.toml")
    assert len(a.runs) == 6 and len(b.runs) == 3
    names = [c.name for c in a.columns]
    for c in (MC_RUN, "plant.base_inertia_scale", "plant.arm_inertia_scale",
              "plant.attitude_noise_deg", "task.base_rate_deg_s.x", "task.base_rate_deg_s.y",
              "task.base_rate_deg_s.z", "plant.seed"):
        assert c in names
    for ra, rb in zip(a.runs[:3], b.runs, strict=True):
        assert ra.inputs == rb.inputs and ra.key == rb.key
    assert [r.inputs[MC_RUN] for r in a.runs] == list(range(6))
    assert len({r.inputs["plant.base_inertia_scale"] for r in a.runs}) == 6
    assert len({r.inputs["plant.seed"] for r in a.runs}) == 6  # each draw its own noise
    for r in a.runs:
        assert 0.8 <= r.inputs["plant.base_inertia_scale"] <= 1.2
        assert r.inputs["plant.attitude_noise_deg"] == 0.01
        assert r.inputs["task.base_rate_deg_s.y"] == 0.0


def test_each_row_re_runs_alone_with_its_drawn_values(tmp_path):
    plan = sweep(tmp_path, HEAD + MC.format(runs=4))
    for r in plan.runs:
        doc = tomllib.loads(r.scenario_toml)
        scen = parse_scenario(doc, str(tmp_path / "row.toml"), tmp_path)
        i = r.inputs
        assert scen.plant.base_inertia_scale == i["plant.base_inertia_scale"]
        assert scen.plant.arm_inertia_scale == i["plant.arm_inertia_scale"]
        assert scen.plant.attitude_noise_deg == 0.01
        assert scen.plant.seed == i["plant.seed"]
        np.testing.assert_allclose(
            scen.task.base_rate_deg_s,
            [i["task.base_rate_deg_s.x"], i["task.base_rate_deg_s.y"],
             i["task.base_rate_deg_s.z"]], rtol=1e-12, atol=1e-15)
        assert scen.planner.algorithm == "optimal"


def test_the_distributions_are_the_ones_asked_for():
    mc = MonteCarlo(4000, 5, (("plant", "base_inertia_scale", "float", ("uniform", (0.8, 1.2))),
                              ("plant", "arm_inertia_scale", "float", ("normal", (1.0, 0.05)))))
    d = mc.draws()
    u = np.array([x["plant.base_inertia_scale"] for x in d])
    g = np.array([x["plant.arm_inertia_scale"] for x in d])
    assert u.min() >= 0.8 and u.max() <= 1.2
    assert abs(u.mean() - 1.0) < 0.01 and abs(u.std() - 0.4 / math.sqrt(12)) < 0.01
    assert abs(g.mean() - 1.0) < 0.005 and abs(g.std() - 0.05) < 0.005
    assert d == mc.draws()  # the same seed, the same draws


@pytest.mark.parametrize("extra, where", [
    ("[monte_carlo]\nseed = 1\n[monte_carlo.plant]\nbase_inertia_scale = 1.1\n",
     "monte_carlo.runs"),
    ("[monte_carlo]\nruns = 3\n", "monte_carlo"),
    ("[monte_carlo]\nruns = 3\n[monte_carlo.plant]\nbogus = 1.0\n", "bogus"),
    ("[monte_carlo]\nruns = 3\n[monte_carlo.plant]\nbase_inertia_scale = {uniform = [1.2, 0.8]}\n",
     "monte_carlo.plant.base_inertia_scale.uniform"),
    ("[monte_carlo]\nruns = 3\n[monte_carlo.plant]\narm_inertia_scale = {normal = [1.0, -0.1]}\n",
     "monte_carlo.plant.arm_inertia_scale.normal"),
    ("[monte_carlo]\nruns = 3\n[monte_carlo.plant]\nbase_inertia_scale = {uniform = [0.0, 1.2]}\n",
     "base_inertia_scale"),
    ("[monte_carlo]\nruns = 3\n[monte_carlo.plant]\nbase_inertia_scale = {triangle = [1, 2]}\n",
     "base_inertia_scale"),
    ("[monte_carlo]\nruns = 3\n[monte_carlo.task]\nbase_rate_deg_s = [0.0, 1.0]\n",
     "base_rate_deg_s"),
])
def test_bad_tables_stop_with_one_line(tmp_path, extra, where):
    with pytest.raises(InputError) as e:
        sweep(tmp_path, HEAD + extra)
    msg = str(e.value)
    assert "\n" not in msg and where in msg


def test_plant_draws_need_the_dynamic_mode(tmp_path):
    text = HEAD.replace('mode = ["dynamic"]', 'mode = ["kinematic"]') + MC.format(runs=2)
    with pytest.raises(InputError) as e:
        sweep(tmp_path, text)
    assert "dynamic" in str(e.value)


def _rows(plan, finals):
    rows = []
    for r, (a, e, status) in zip(plan.runs, finals, strict=True):
        rows.append({**r.inputs, "key": r.key, "status": status, "reason": "",
                     "success": status == "met" and a <= 0.05 and e <= 1.0,
                     "target_attitude_error_deg": a, "target_ee_error_mm": e})
    return rows


def _meta(plan):
    return {"name": plan.name, "columns": [{"name": c.name} for c in plan.columns],
            "tolerances": {"attitude_tol_deg": 0.05, "ee_tol_mm": 1.0,
                           "allow_rate_limit": False}}


def test_the_report_gives_the_success_rate_the_cdf_and_the_worst_runs(tmp_path):
    plan = sweep(tmp_path, HEAD + MC.format(runs=5))
    finals = [(0.01, 0.2, "met"), (0.02, 0.3, "met"), (0.30, 6.0, "failed"),
              (0.04, 0.9, "met"), (0.06, 0.5, "missed")]
    rows = _rows(plan, finals)
    fig = mc_figure(_meta(plan), rows, tmp_path / "maps" / "montecarlo.png")
    assert fig.is_file() and fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = mc_markdown(_meta(plan), rows, fig, tmp_path)
    lo, hi = wilson_interval(3, 5)
    assert f"| all runs | 5 | 3 | 60 % ({100 * lo:.0f}-{100 * hi:.0f} %) |" in text
    assert "maps/montecarlo.png" in text
    worst = text.split("### Worst runs")[1].splitlines()
    body = [ln for ln in worst if ln.startswith("| `")]
    # the worst first: the failed draw 2, then the missed draw 4 (0.06 / 0.05), then draw 3
    assert [ln.split("|")[2].strip() for ln in body[:3]] == ["2", "4", "3"]
    assert plan.runs[2].key in body[0]


def test_wilson_interval():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(19, 20)
    assert 0.763 < lo < 0.765 and 0.990 < hi < 0.992  # the textbook 76.4-99.1 %
    lo, hi = wilson_interval(20, 20)
    assert hi == 1.0 and 0.83 < lo < 0.84


def test_the_documented_table_loads(tmp_path):
    doc = (ROOT / "docs" / "sweep.md").read_text(encoding="utf-8")
    section = doc.split("## Monte Carlo (`[monte_carlo]`)")[1]
    block = section.split("```toml\n")[1].split("```")[0]
    plan = sweep(tmp_path, f'[sweep]\nname = "doc"\nbase = "{BASE}"\n' + block)
    assert len(plan.runs) == 2 * 20  # two re-planning periods x 20 draws
    assert {r.inputs["replan_period_s"] for r in plan.runs} == {0.0, 1.0}
    first = [r.inputs for r in plan.runs if r.inputs["replan_period_s"] == 0.0]
    second = [r.inputs for r in plan.runs if r.inputs["replan_period_s"] == 1.0]
    drawn = [c for c in first[0] if c.startswith(("plant.", "task."))]
    assert [[d[c] for c in drawn] for d in first] == [[d[c] for c in drawn] for d in second]


def test_the_shipped_campaign_loads():
    plan = load_sweep(ROOT / "sweeps" / "montecarlo-example1.toml")
    assert len(plan.runs) == 40 and plan.tolerances.attitude_tol_deg == 0.05
    assert {r.mode for r in plan.runs} == {"dynamic"}


def test_a_draw_outside_the_range_stops_the_sweep_naming_the_draw(tmp_path):
    text = HEAD + ("[monte_carlo]\nruns = 20\nseed = 1\n[monte_carlo.plant]\n"
                   "base_inertia_scale = {normal = [1.0, 2.0]}\n")
    with pytest.raises(InputError) as e:
        sweep(tmp_path, text)
    msg = str(e.value)
    assert "\n" not in msg and "mc_run=" in msg and "plant.base_inertia_scale" in msg
