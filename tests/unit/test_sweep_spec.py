"""Sweep files (docs/sweep.md): expansion, keys, deduplication, sampling; bad files refused
with one line and exit 2, nothing written."""

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from spacearm.cli import main  # noqa: E402
from spacearm.experiments.sweep.spec import load_sweep, run_key  # noqa: E402
from spacearm.experiments.sweep.worker import run_payload  # noqa: E402
from spacearm.maths.attitude import quat_from_euler_zyx, quat_log  # noqa: E402
from spacearm.model.robot import SpaceRobot  # noqa: E402
from spacearm.planners.registry import PLANNERS  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "scenarios" / "paper-example1.toml"


def _write(tmp_path, body: str, name="s.toml") -> Path:
    p = tmp_path / name
    p.write_text(f'[sweep]\nbase = "{EX1}"\n' + body)
    return p


def test_product_keys_dedup_and_order(tmp_path):
    p = _write(tmp_path, """
map = ["attitude_angle_deg", "ee_distance_mm"]
[axes]
planner = ["tprns", "ctp"]
[axes.attitude]
axis = ["x", "z"]
angle_deg = [0, 5]
[axes.ee]
direction = [[1, 0, 0]]
distance_mm = {start = 0, stop = 100, num = 3}
""")
    plan = load_sweep(p)
    # 2 planners x (2 axes x 2 angles) x 3 distances; angle 0 about x == about z
    assert plan.product_size == 24 and plan.duplicates == 6 and len(plan.runs) == 18
    keys = [r.key for r in plan.runs]
    assert len(set(keys)) == 18
    assert keys == [r.key for r in load_sweep(p).runs]  # reproducible
    for r in plan.runs:
        assert r.key == run_key(r.mode, r.scenario_toml)
        doc = tomllib.loads(r.scenario_toml)
        assert doc["planner"]["algorithm"] == r.planner == r.inputs["planner"]
    assert [r.index for r in plan.runs] == list(range(18))
    assert plan.runs[0].inputs["planner"] == "tprns" and plan.runs[-1].inputs["planner"] == "ctp"
    assert plan.map_axes == ("attitude_angle_deg", "ee_distance_mm")
    # the removed duplicates are kept as aliases (for faceted maps): angle 0 about z
    assert len(plan.aliases) == 6 and {a[1]["attitude_axis"] for a in plan.aliases} == {"z"}
    assert {a[0] for a in plan.aliases} <= set(keys)


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 2, -2]])
def test_attitude_axis_angle_is_the_rotation_asked_for(tmp_path, axis):
    p = _write(tmp_path, f"""
[axes.attitude]
axis = [{axis}]
angle_deg = [7.5]
""")
    (run,) = load_sweep(p).runs
    rpy = tomllib.loads(run.scenario_toml)["task"]["base_attitude_deg"]
    rotvec = quat_log(quat_from_euler_zyx(*np.radians(rpy)))
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    np.testing.assert_allclose(rotvec, math.radians(7.5) * u, atol=1e-12)


def test_ee_grid_and_duration_scale_the_ramps(tmp_path):
    p = _write(tmp_path, """
[axes]
duration_s = [5, 20]
[axes.ee]
x_mm = [0, 10]
z_mm = {start = -20, stop = 20, step = 20}
""")
    runs = load_sweep(p).runs
    assert len(runs) == 2 * 2 * 3
    doc = tomllib.loads(runs[-1].scenario_toml)
    assert doc["task"]["duration_s"] == 20.0 and doc["task"]["ramp_s"] == 4.0  # 2 s of 10 s
    assert doc["task"]["ee_displacement_mm"] == [10.0, 105.0, 20.0]  # y kept from the base


def test_random_q0_within_limits_and_seeded(tmp_path):
    p = _write(tmp_path, "[axes.q0]\nrandom = 5\nseed = 3\n")
    runs = load_sweep(p).runs
    assert [r.key for r in runs] == [r.key for r in load_sweep(p).runs]
    robot = SpaceRobot.builtin("zhou2017")
    for r in runs:
        q = np.radians(tomllib.loads(r.scenario_toml)["robot"]["q0_deg"])
        assert np.all(q >= np.array(robot.lower_limits)) and np.all(
            q <= np.array(robot.upper_limits))
    other = _write(tmp_path, "[axes.q0]\nrandom = 5\nseed = 4\n", "o.toml")
    assert {r.key for r in runs}.isdisjoint(r.key for r in load_sweep(other).runs)


def test_mass_factors_write_variant_robots(tmp_path):
    p = _write(tmp_path, "[axes]\nlink_mass_factor = [1, 3]\nbase_mass_factor = [0.5]\n")
    plan = load_sweep(p)
    assert len(plan.runs) == 2 and len(plan.robot_texts) == 2
    r = plan.runs[1]
    (rel,) = r.robot_files
    f = tmp_path / rel
    f.parent.mkdir(parents=True)
    f.write_text(plan.robot_texts[rel])
    robot = SpaceRobot.from_urdf(f, ee_link="tcp")
    assert robot.total_mass == pytest.approx(150.0 + 3 * 66.0, rel=1e-12)


def test_all_planners_and_sampling(tmp_path):
    p = _write(tmp_path, '[axes]\nplanner = "all"\nduration_s = [4, 5, 6]\n')
    plan = load_sweep(p)
    assert {r.planner for r in plan.runs} == set(PLANNERS)
    n = len(plan.runs)
    q = _write(tmp_path, '[axes]\nplanner = "all"\nduration_s = [4, 5, 6]\n', "q.toml")
    q.write_text(q.read_text().replace("[sweep]\n", "[sweep]\nsample = 4\nseed = 1\n"))
    sub = load_sweep(q).runs
    assert len(sub) == 4 and {r.key for r in sub} <= {r.key for r in plan.runs}
    pos = [[r.key for r in plan.runs].index(s.key) for s in sub]
    assert pos == sorted(pos) and n > 4  # a subset, in the fixed order


def test_stages_union_deduplicated(tmp_path):
    p = _write(tmp_path, """
[axes]
planner = ["tprns"]
[[stage]]
name = "A"
duration_s = [10]
gain = [0]
[[stage]]
name = "B"
duration_s = [10, 20]
gain = [0, 1]
""")
    plan = load_sweep(p)
    assert plan.product_size == 5 and len(plan.runs) == 4  # (10, 0) is in both stages
    assert [r.stage for r in plan.runs] == ["A", "B", "B", "B"]


def test_worker_error_is_a_row_not_an_exception():
    res = run_payload({"key": "k", "mode": "kinematic", "scenario_toml": "[robot]\n",
                       "robots": {}})
    assert res["status"] == "error" and "InputError" in res["reason"]


BAD = [
    ("[axes]\nplaner = ['rns']\n", "axes.planer: unknown key (did you mean 'planner'?)"),
    ("[axes]\nduration_s = []\n", "empty axis"),
    ("[axes]\nduration_s = [10, nan]\n", "axes.duration_s[1]: expected a finite number"),
    ("[axes]\nduration_s = {start = 1, stop = 0, num = 3}\n", "expected stop >= start"),
    ("[axes]\nduration_s = [-1]\n", "expected values > 0"),
    ("[axes]\nplanner = ['rns', 'nope']\n", "unknown value 'nope'"),
    ("[axes.attitude]\naxis = ['w']\nangle_deg = [1]\n", "axes.attitude.axis[0]"),
    ("[axes.attitude]\naxis = [[0, 0, 0]]\nangle_deg = [1]\n", "non-zero direction"),
    ("[axes.ee]\ndirection = 'x'\n", "direction = [...] and distance_mm"),
    ("[axes.q0]\ndeg = [[0, 1]]\n", "expected 7 joint angles"),
    ("[sweepy]\n", "sweepy: unknown key (did you mean 'sweep'?)"),
    ("[success]\nee_tol_mm = inf\n", "success.ee_tol_mm: expected a finite number"),
    ("[axes]\ngain = [1, 2]\nk_ee = [1]\n[sweep.facet]\n", "sweep.facet: expected an axis"),
    ("[axes]\nduration_s = [1]\n[sweep.x]\n", ""),  # TOML error (table defined twice)
    ("[axes]\ngain = [1]\n", ""),  # map needs two axes: no map, valid -> checked below
]


@pytest.mark.parametrize("body,needle", BAD[:-1])
def test_bad_sweep_files_one_line_exit_2(tmp_path, capsys, body, needle):
    p = _write(tmp_path, body)
    out = tmp_path / "out"
    rc = main(["sweep", str(p), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("spacearm: error: ") and str(p) in err
    assert needle in err
    assert not out.exists()


def test_bad_map_and_out_and_missing_file(tmp_path, capsys):
    p = _write(tmp_path, '[axes]\ngain = [1, 2]\nduration_s = [5]\n')
    p.write_text(p.read_text().replace("[sweep]\n", '[sweep]\nmap = ["gain", "k_ee"]\n'))
    assert main(["sweep", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "'k_ee' is not an axis column" in capsys.readouterr().err
    assert main(["sweep", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read sweep file" in capsys.readouterr().err
    bad_ramp = _write(tmp_path, "[axes]\nduration_s = [0.001]\n", "r.toml")
    assert main(["sweep", str(bad_ramp), "--out", str(tmp_path / "o")]) == 2
    assert "run 0 (duration_s=0.001)" in capsys.readouterr().err
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--limit", "0"]) == 2
    assert not (tmp_path / "o").exists()


def test_cli_bad_file_has_no_traceback(tmp_path):
    p = _write(tmp_path, "[axes]\nduration_s = [nan]\n")
    r = subprocess.run([sys.executable, "-m", "spacearm", "sweep", str(p), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0


def test_progress_plain_lines_and_terminal_bar():
    import io

    from spacearm.experiments.sweep.engine import Progress

    s = io.StringIO()
    p = Progress(40, s, label="t", tty=False)
    for i in range(40):
        p.update(failed=i % 10 == 0, succeeded=i % 2 == 0)
    lines = s.getvalue().splitlines()
    assert 2 <= len(lines) <= 21  # every 5 %, not every run
    assert lines[-1].startswith("[t] [########################] 40/40 runs, 20 succeed, "
                                "4 failed, ")
    assert "runs/s" in lines[-1] and "ETA 0:00" in lines[-1]
    t = io.StringIO()
    p = Progress(3, t, label="t", tty=True)
    for _ in range(3):
        p.update(failed=False)
    p.close()
    assert t.getvalue().startswith("\r[t] [") and t.getvalue().endswith("\n")
    assert "3/3 runs" in t.getvalue()


def test_report_from_rows_counts_cells_and_facets(tmp_path):
    """Maps and summary from a directory's rows (no cluster): per-cell successes, faceted maps
    showing a deduplicated run under every combination it stands for."""
    from spacearm.experiments.sweep.engine import prepare_out, row_of
    from spacearm.experiments.sweep.report import write_report
    from spacearm.experiments.sweep.store import ResultStore, schema

    p = _write(tmp_path, """
map = ["attitude_angle_deg", "ee_distance_mm"]
facet = "attitude_axis"
[axes]
planner = ["ctp"]
[axes.attitude]
axis = ["x", "y"]
angle_deg = [0, 2]
[axes.ee]
direction = "x"
distance_mm = [0, 50]
""")
    plan = load_sweep(p)
    assert len(plan.runs) == 6 and len(plan.aliases) == 2
    out = tmp_path / "out"
    prepare_out(plan, out, resume=False)
    store = ResultStore(out, schema(plan.columns))
    for r in plan.runs:  # made-up results: success iff the angle is 0
        ok = r.inputs["attitude_angle_deg"] == 0
        store.write(row_of(plan, r, {
            "status": "met" if ok else "missed", "reason": "",
            "target_attitude_error_deg": 0.0 if ok else 1.0,
            "target_ee_error_mm": 1.0, "max_attitude_error_deg": 1.0, "max_ee_error_mm": 1.0,
            "peak_joint_rate_rad_s": 0.1, "peak_joint_torque_Nm": None, "singularity": "none",
            "rate_limit_engaged_rows": 0, "min_sv_J_M_P": 0.1, "wall_time_s": 0.1}))
    paths = write_report(out)
    assert (out / "maps" / "ctp.png") in paths and (out / "maps" / "ctp.png").stat().st_size
    text = (out / "summary.md").read_text()
    assert "| ctp | 6 | 2 | 2 | 4 | 0 |" in text  # 6 runs, 2 succeed (angle 0): met, 4 missed
    assert "| 0 | 1/1 (0, 1) | 0/2 (1, 1) |" in text  # angle 0: one run; angle 2: x and y
