"""Every benchmark can run quickly and says what it compares: a ``--quick`` option (CI runs
``make bench-quick``: each of them, so none can rot), a baseline in the same run and the
ratio line its docstring announces. (No timing is asserted anywhere: they only print.)"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BENCHES = sorted((ROOT / "benchmarks").glob("*.py"))


def test_there_are_benchmarks():
    assert len(BENCHES) >= 8


@pytest.mark.parametrize("path", BENCHES, ids=lambda p: p.name)
def test_benchmark_has_quick_mode_and_a_ratio_line(path):
    text = path.read_text()
    tree = ast.parse(text)
    doc = ast.get_docstring(tree) or ""
    assert "--quick" in doc, f"{path.name}: the docstring does not describe --quick"
    assert "Last line" in doc, f"{path.name}: the docstring does not name its last line"
    flags = {a.value for node in ast.walk(tree) if isinstance(node, ast.Call)
             and getattr(node.func, "attr", "") == "add_argument"
             for a in node.args if isinstance(a, ast.Constant)}
    assert "--quick" in flags, f"{path.name}: no --quick option"
    assert "ratio" in text or "speedup" in text, f"{path.name}: no ratio printed"
    assert "tests\" / \"helpers\"" in text or "mjharness" not in text, \
        f"{path.name}: imports the MuJoCo harness from outside tests/helpers"


def test_make_bench_and_ci_run_every_benchmark():
    make = (ROOT / "Makefile").read_text()
    assert "for f in benchmarks/*.py" in make and "--quick" in make
    assert "make bench-quick" in (ROOT / ".ci" / "run").read_text()
