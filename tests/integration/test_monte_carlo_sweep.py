"""A Monte Carlo sweep run on Dask (issue 22): its rows carry their draws (the Parquet columns
are the plan's inputs), each re-runs alone to its numbers, and the report has the Monte Carlo
section and the cumulative-distribution figure."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from spacearm.cli import main  # noqa: E402
from spacearm.experiments.sweep.spec import load_sweep  # noqa: E402
from spacearm.experiments.sweep.store import read_results  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EX1 = (ROOT / "scenarios" / "paper-example1.toml").as_posix()

#: 3 short dynamic runs (2 s, a smaller move) of a dispersed plant
MC = f"""
[sweep]
name = "mc-small"
base = "{EX1}"

[success]
attitude_tol_deg = 0.05
ee_tol_mm = 1.0

[axes]
planner = ["ctp"]
mode = ["dynamic"]
duration_s = 2

[axes.ee]
x_mm = [-5]
y_mm = [10]
z_mm = [5]

[monte_carlo]
runs = 3
seed = 4

[monte_carlo.plant]
base_inertia_scale = {{uniform = [0.9, 1.1]}}
arm_inertia_scale = {{uniform = [0.9, 1.1]}}
attitude_noise_deg = 0.005

[monte_carlo.task]
base_rate_deg_s = [{{normal = [0.0, 0.01]}}, 0.0, 0.0]
"""


def test_a_monte_carlo_sweep_keeps_its_draws_and_each_row_re_runs_alone(tmp_path):
    f = tmp_path / "mc.toml"
    f.write_text(MC, encoding="utf-8")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "spacearm", "sweep", str(f), "--out", str(out),
                        "--workers", "1"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    plan = load_sweep(f)
    rows = {x["key"]: x for x in read_results(out).to_pylist()}
    assert set(rows) == {run.key for run in plan.runs} and len(rows) == 3
    for run in plan.runs:
        row = rows[run.key]
        for col, v in run.inputs.items():  # the drawn values, as drawn
            assert row[col] == v, (col, row[col], v)
    text = (out / "summary.md").read_text()
    assert "## Monte Carlo" in text and "### Worst runs" in text
    assert (out / "maps" / "montecarlo.png").stat().st_size > 10_000
    for row in rows.values():
        scen = tmp_path / f"{row['key']}.toml"
        scen.write_text(row["scenario_toml"])
        csv = tmp_path / f"{row['key']}.csv"
        main(["simulate", "--dynamic", str(scen), "--out", str(csv)])
        meta = json.loads(csv.with_suffix(".json").read_text())
        s = meta["summary"]
        assert s["target_attitude_error_deg"] == row["target_attitude_error_deg"]
        assert s["target_ee_error_mm"] == row["target_ee_error_mm"]
        assert s["status"] == row["status"]
        assert meta["plant"]["base_inertia_scale"] == row["plant.base_inertia_scale"]
        assert meta["plant"]["seed"] == row["plant.seed"]


def test_the_issue_s_monte_carlo_meets_in_at_least_19_of_20(tmp_path):
    """Issue 22's last criterion, on the shipped sweep (sweeps/montecarlo-example1.toml): 20
    dispersed Example 1 runs (base and arm inertias uniform +-20 %, attitude noise 0.01 deg)
    meet 0.05 deg / 1 mm in at least 19, without re-planning and with it every second (20 /
    20 each measured; before the chatter check's noise floor 12 and 2 did, the others failed
    as 'chatter' on 0.1-0.3 N m of star-tracker dither)."""
    out = tmp_path / "mc"
    r = subprocess.run([sys.executable, "-m", "spacearm", "sweep",
                        str(ROOT / "sweeps" / "montecarlo-example1.toml"), "--out", str(out)],
                       capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr
    rows = read_results(out).to_pylist()
    assert len(rows) == 40
    for period in (0.0, 1.0):
        sel = [x for x in rows if x["replan_period_s"] == period]
        assert len(sel) == 20
        ok = [x for x in sel if x["success"]]
        assert len(ok) >= 19, [(x["mc_run"], x["status"], x["reason"]) for x in sel
                               if not x["success"]]
        assert all(x["target_attitude_error_deg"] <= 0.05 and x["target_ee_error_mm"] <= 1.0
                   for x in ok)
