"""A sweep's post-processing steps (``[sweep] claims``, experiments/sweep/post.py) and its
metric columns (experiments/sweep/metrics.py): the generic report runs a step by its name
without importing the paper study, refuses a name it does not know, and the row's columns,
the store's types and the study's reading of a row all derive from one table, in the run
summary's names."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pinocchio")

from spacearm.errors import InputError  # noqa: E402
from spacearm.experiments import study  # noqa: E402
from spacearm.experiments.sweep import post  # noqa: E402
from spacearm.experiments.sweep.metrics import METRICS  # noqa: E402
from spacearm.experiments.sweep.worker import RESULT_FIELDS, summary_fields  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "scenarios" / "paper-example1.toml"


def fake_step(rows, out: Path) -> post.PostResult:
    """A step for the test: one file with the number of rows."""
    f = out / "fake.txt"
    f.write_text(f"{len(rows)} rows\n")
    return post.PostResult([f], "Fake step: [fake.txt](fake.txt)")


def test_every_step_loads_to_a_function():
    assert "zhou2017" in post.STEPS and post.STEPS["zhou2017"].load() is study.claims_step
    for step in post.STEPS.values():
        assert callable(step.load()), step


def _sweep_dir(tmp_path, claims: str) -> Path:
    from spacearm.experiments.sweep.engine import prepare_out, row_of
    from spacearm.experiments.sweep.spec import load_sweep
    from spacearm.experiments.sweep.store import ResultStore, schema

    p = tmp_path / "s.toml"
    p.write_text(f'[sweep]\nbase = "{EX1}"\n[axes]\nplanner = ["ctp", "rns"]\n')
    plan = load_sweep(p)
    out = tmp_path / "out"
    prepare_out(plan, out, resume=False)
    store = ResultStore(out, schema(plan.columns))
    for r in plan.runs:
        store.write(row_of(plan, r, {"status": "met", "reason": "", "wall_time_s": 0.1,
                                     **{m.name: {"float": 1.0, "int": 0, "str": "none"}[m.kind]
                                        for m in METRICS}}))
    meta = json.loads((out / "sweep.json").read_text())
    (out / "sweep.json").write_text(json.dumps({**meta, "claims": claims}))
    return out


def test_report_runs_the_step_named_in_the_sweep(tmp_path, monkeypatch):
    from spacearm.experiments.sweep.report import write_report

    monkeypatch.setitem(post.STEPS, "fake", post.PostStep("fake", "a test step",
                                                          f"{__name__}:fake_step"))
    out = _sweep_dir(tmp_path, "fake")
    paths = write_report(out)
    assert out / "fake.txt" in paths and (out / "fake.txt").read_text() == "2 rows\n"
    assert "Fake step: [fake.txt](fake.txt)" in (out / "summary.md").read_text()


def test_report_refuses_a_step_it_does_not_know(tmp_path):
    from spacearm.experiments.sweep.report import write_report

    out = _sweep_dir(tmp_path, "nope")
    with pytest.raises(InputError, match=r"sweep\.json: claims 'nope': expected \"zhou2017\""):
        write_report(out)


def test_the_generic_sweep_does_not_import_the_paper_study():
    code = ("import sys\nimport spacearm.experiments.sweep.commands\n"
            "import spacearm.experiments.sweep.report\nimport spacearm.experiments.sweep.engine\n"
            "assert 'spacearm.experiments.study' not in sys.modules, 'study imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_metric_columns_come_from_one_table():
    from spacearm.experiments.sweep.store import TAIL

    cols = [m.name for m in METRICS]
    assert list(RESULT_FIELDS) == ["status", "reason", *cols, "wall_time_s"]
    assert [c for c, _ in TAIL][-len(cols) - 1:-1] == cols
    # a kinematic run's summary: each column holds the summary's key of its name, no other
    summary = {"final_attitude_error_deg": 1.0, "target_attitude_error_deg": 2.0,
               "final_ee_error_mm": 3.5, "target_ee_error_mm": 3.0,
               "max_attitude_error_deg": 4.0, "max_ee_error_mm": 5.0,
               "peak_joint_rate_rad_s": 6.0, "singularity": "none",
               "rate_limit_engaged_rows": 7, "rate_limit_engaged_cycles": 7,
               "min_sv_J_M_P": 8.0}
    row = summary_fields(summary)
    assert row == {"target_attitude_error_deg": 2.0, "target_ee_error_mm": 3.0,
                   "max_attitude_error_deg": 4.0, "max_ee_error_mm": 5.0,
                   "peak_joint_rate_rad_s": 6.0, "peak_joint_torque_Nm": None,
                   "singularity": "none", "rate_limit_engaged_rows": 7, "min_sv_J_M_P": 8.0}
    # the study reads the row as it is (the claims judge the errors from the targets)
    back = study.claim_row({**row, "planner": "rns", "status": "met", "reason": ""})
    assert back == {"algorithm": "rns", "status": "met", "reason": "",
                    **{k: v for k, v in row.items() if k != "peak_joint_torque_Nm"}}


def test_metric_columns_are_keys_of_a_real_run_summary():
    """Every metric column is a key the run summary of a real run has, under that name (a
    kinematic run: all but the servo's torque; a dynamic run: all)."""
    from spacearm.config.scenario import load_scenario
    from spacearm.runners.dynamic import simulate_dynamic
    from spacearm.runners.plan import plan_scenario

    short = load_scenario(EX1, {"task.duration_s": 0.2, "task.ramp_s": 0.05})
    kin = plan_scenario(short, None).summary
    assert {m.name for m in METRICS} - set(kin) == {"peak_joint_torque_Nm"}
    dyn = simulate_dynamic(short, None).summary
    assert {m.name for m in METRICS} <= set(dyn)
    assert summary_fields(dyn) == {m.name: dyn[m.name] for m in METRICS}
