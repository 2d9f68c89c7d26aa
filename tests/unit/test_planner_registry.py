"""Adding a per-step planner touches three files: its module, its registry entry and its test
(issue 23). A planner written outside the package (a module in a temporary folder) and
registered the way a new entry in ``planners/registry.py`` would be, is driven by the CLI's
kinematic and dynamic runs with no other edit, and none of the project's checks that list
planners (the scenario docs' table, the golden manifest, the published feasibility sweep)
asks for it."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from helpers import golden

import spacearm.planners as planners_pkg
from spacearm.config.ranges import choices, documented_choices
from spacearm.experiments.sweep.spec import load_sweep
from spacearm.planners import registry as R

ROOT = Path(__file__).resolve().parents[2]
NAME = "dls_stacked"

#: the new planner's module: one stacked, damped inverse of both tasks (zero momentum)
MODULE = '''
"""Damped least squares on the stacked tasks: dq = [I_M; J_M]^# [b_base; b_ee]."""
import numpy as np

from spacearm.maths.inverse import RobustInverse
from spacearm.planners.base import Planner


class DLSStacked(Planner):
    name = "dls_stacked"

    def __init__(self, n, params=None, **kw):
        super().__init__(n, params, **kw)
        self.inv = RobustInverse(self.params.spec_J(), 6, n)

    def solve(self, ws, w_b, x_dot, L0, x0_dot):
        A = np.vstack([ws.I_M, ws.J_M])
        b = np.concatenate([L0 - ws.I_S @ w_b, x_dot - x0_dot - ws.J_S @ w_b])
        X, engaged = self.inv(A)
        return X @ b, engaged
'''

#: what a registry entry does: the entry, then the names the registry derives from its list
REGISTER = '''
import sys
sys.path.insert(0, {folder!r})
from dls_stacked import DLSStacked
import spacearm.planners as P
from spacearm.planners import registry as R

R.REGISTRY = R.REGISTRY[:-1] + (R.PlannerEntry(
    "dls_stacked", DLSStacked, "stacked damped least squares", "DLS stacked", "tab:gray",
    ":", compared=False, paper=False),) + R.REGISTRY[-1:]
R.ENTRIES = {{e.name: e for e in R.REGISTRY}}
R.PLANNERS = R._Classes(R.REGISTRY)
R.ALGORITHMS = tuple(R.PLANNERS)
R.COMPARED = tuple(e.name for e in R.REGISTRY if e.compared)
R.PAPER = tuple(e.name for e in R.REGISTRY if e.paper)
R.PER_STEP = tuple(e.name for e in R.REGISTRY if not e.whole_horizon)
R.DOCUMENTED = tuple(e.name for e in R.REGISTRY
                     if e.paper or e.compared or e.whole_horizon)
P.ALGORITHMS, P.PLANNERS, P.COMPARED = R.ALGORITHMS, R.PLANNERS, R.COMPARED
'''


def _register(folder: Path) -> str:
    (folder / "dls_stacked.py").write_text(MODULE, encoding="utf-8")
    return REGISTER.format(folder=str(folder))


def _run(folder: Path, *args: str) -> subprocess.CompletedProcess:
    code = _register(folder) + textwrap.dedent("""
        from spacearm.cli import main
        sys.exit(main(sys.argv[1:]))
        """)
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("dynamic", [False, True], ids=["plan", "simulate-dynamic"])
def test_a_new_planner_runs_with_no_other_edit(tmp_path, dynamic):
    out = tmp_path / "run.csv"
    args = (["simulate", "scenarios/paper-example1.toml", "--dynamic"] if dynamic
            else ["plan", "scenarios/paper-example1.toml"])
    r = _run(tmp_path, *args, "--algorithm", NAME, "--out", str(out))
    assert r.returncode in (0, 1), r.stderr[-2000:]  # a verdict, not "unknown algorithm"
    assert NAME in r.stdout
    meta = json.loads(out.with_suffix(".json").read_text(encoding="utf-8"))
    assert meta["scenario"]["planner"]["algorithm"] == NAME
    assert meta["status"] in ("met", "missed", "failed")


def test_an_unregistered_name_is_still_refused(tmp_path):
    r = subprocess.run([sys.executable, "-m", "spacearm", "plan", "scenarios/paper-example1.toml",
                        "--algorithm", NAME, "--out", str(tmp_path / "x.csv")], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and NAME in r.stderr and not (tmp_path / "x.csv").exists()


def test_no_list_of_planners_asks_for_it(tmp_path):
    """With the entry registered in this process: the scenario accepts the name, the docs'
    table need not name it, the golden check runs what its manifest recorded (and says the
    new one is not in it), and the published feasibility sweep keeps its runs."""
    sweep = ROOT / "sweeps" / "zhou2017-feasibility.toml"
    runs_before = len(load_sweep(sweep).runs)
    names = dict(vars(R))
    ns: dict = {}
    exec(_register(tmp_path), ns)  # noqa: S102 - the registration above, in this process
    choices.cache_clear()
    try:
        assert NAME in choices("planner.algorithm")
        assert NAME not in documented_choices("planner.algorithm")
        assert NAME in R.PER_STEP
        m = golden.load_manifest()
        assert NAME not in golden.recorded_algorithms(m)
        new, gone = golden.unrecorded(m, list(R.ALGORITHMS))
        assert new == [NAME] and gone == []
        assert len(load_sweep(sweep).runs) == runs_before
    finally:
        for key in ("REGISTRY", "ENTRIES", "PLANNERS", "ALGORITHMS", "COMPARED", "PAPER",
                    "PER_STEP", "DOCUMENTED"):
            setattr(R, key, names[key])
        planners_pkg.ALGORITHMS, planners_pkg.PLANNERS = R.ALGORITHMS, R.PLANNERS
        planners_pkg.COMPARED = R.COMPARED
        sys.modules.pop("dls_stacked", None)
        sys.path.remove(str(tmp_path))
        choices.cache_clear()


def test_the_documented_planners_are_all_recorded_in_the_golden_manifest():
    assert set(R.DOCUMENTED) <= set(golden.recorded_algorithms(golden.load_manifest()))
