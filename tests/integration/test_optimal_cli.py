"""The global planner from the command line (issue 20): a progress line per solver round on
stderr, --warm-start from a previous run's sidecar, and its bad input at the edge."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "scenarios" / "paper-example1.toml"
SPACEARM = [sys.executable, "-m", "spacearm"]


def run(*args):
    return subprocess.run([*SPACEARM, *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=ROOT)


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    d = tmp_path_factory.mktemp("warm")
    r = run("plan", EX1, "--algorithm", "optimal", "--out", d / "a.csv")
    assert r.returncode == 0, r.stderr
    return d, r


def test_a_progress_line_per_round(first):
    _, r = first
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("optimal: round ")]
    side = json.loads((first[0] / "a.json").read_text())
    assert len(lines) == side["optimal"]["rounds"] >= 1
    assert "acceptance" in lines[-1] and "(<= 1 meets)" in lines[-1]
    assert len(r.stdout.splitlines()) == 1  # stdout: the result line only


def test_warm_start_from_the_sidecar_converges_at_once(first):
    d, _ = first
    a = json.loads((d / "a.json").read_text())["optimal"]
    r = run("plan", EX1, "--algorithm", "optimal", "--out", d / "b.csv",
            "--warm-start", d / "a.json")
    assert r.returncode == 0, r.stderr
    b = json.loads((d / "b.json").read_text())["optimal"]
    assert b["success"] and b["iterations"] < a["iterations"]
    assert b["final_ee_error_mm"] <= 0.1


@pytest.mark.parametrize("what", ["missing", "not json", "other planner", "joints"])
def test_bad_warm_start_stops_at_the_edge(first, tmp_path, what):
    d, _ = first
    p = tmp_path / "w.json"
    if what == "not json":
        p.write_text("{")
    elif what == "other planner":
        r = run("plan", EX1, "--out", tmp_path / "t.csv")  # TP-RNS: no optimal record
        assert r.returncode in (0, 3), r.stderr
        p = tmp_path / "t.json"
    elif what == "joints":
        side = json.loads((d / "a.json").read_text())
        side["optimal"]["coefficients_rad"] = [row[:6] for row in
                                               side["optimal"]["coefficients_rad"]]
        p.write_text(json.dumps(side))
    r = run("plan", EX1, "--algorithm", "optimal", "--out", tmp_path / "x.csv",
            "--warm-start", p)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert "--warm-start" in r.stderr
    assert not (tmp_path / "x.csv").exists()


def test_warm_start_needs_the_global_planner(first, tmp_path):
    d, _ = first
    r = run("plan", EX1, "--out", tmp_path / "x.csv", "--warm-start", d / "a.json")
    assert r.returncode == 2 and "only for the global planner" in r.stderr
