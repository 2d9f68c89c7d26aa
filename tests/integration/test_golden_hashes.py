"""The logs of ``make demo``, of ``simulate --dynamic`` (three examples x every algorithm) and
of ``rt --lockstep`` (Example 1) match the recorded manifest, value by value, within the
tolerance of ``tests/helpers/golden.py`` (far below any physical effect, far above the CPU's
last bits), so ``make test`` passes on any machine of this kind.

A change that alters results on purpose regenerates the manifest
(``.venv/bin/python tests/helpers/golden.py --update``) and says why in CHANGELOG.md.
``SPACEARM_GOLDEN=bytes`` compares byte for byte instead (a refactoring on the machine that
wrote the manifest).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import golden

ROOT = golden.ROOT


def test_logs_match_the_golden_manifest(tmp_path):
    if os.environ.get("SPACEARM_NATIVE", "auto") == "off":
        pytest.skip("the manifest holds the native path's logs (SPACEARM_NATIVE=off given)")
    m = golden.load_manifest()
    algs = golden.recorded_algorithms(m)
    assert golden.unrecorded(m)[1] == [], "the manifest holds unregistered algorithms"
    assert m["commands"] == golden.command_lines(tmp_path, algs), "regenerate the manifest"
    golden.generate(tmp_path, algs=algs)
    bad = golden.compare(m["files"], tmp_path,
                         exact=os.environ.get("SPACEARM_GOLDEN") == "bytes")
    assert not bad, f"outputs moved (of {len(m['files'])}):\n" + "\n".join(bad[:200])


def _plan(scenario: Path, out: Path) -> Path:
    subprocess.run([sys.executable, "-m", "spacearm", "plan", str(scenario), "--algorithm",
                    "tprns", "--out", str(out)], cwd=ROOT, check=False, capture_output=True)
    assert out.is_file()
    return out


def test_the_check_fails_on_a_real_change(tmp_path):
    """One planner parameter nudged (a 1e-3 1/s end-effector feedback gain instead of the open
    loop) moves Example 1's TP-RNS log beyond the tolerance, and the check names the columns;
    the same run unchanged passes (the reproduce log of ``results/example1/tprns.csv`` is
    the ``plan`` command's)."""
    if os.environ.get("SPACEARM_NATIVE", "auto") == "off":
        pytest.skip("the manifest holds the native path's logs (SPACEARM_NATIVE=off given)")
    entry = golden.load_manifest()["files"]["results/example1/tprns.csv"]
    src = ROOT / "scenarios" / "paper-example1.toml"
    same = _plan(src, tmp_path / "same.csv")
    assert golden.compare_csv("tprns.csv", entry, same) == []

    text = src.read_text()
    assert re.search(r"^k_ee = 0\.0$", text, flags=re.M)
    nudged = tmp_path / "nudged.toml"
    nudged.write_text(re.sub(r"^k_ee = 0\.0$", "k_ee = 0.001", text, flags=re.M))
    lines = golden.compare_csv("tprns.csv", entry, _plan(nudged, tmp_path / "nudged.csv"))
    assert lines, "a nudged planner parameter went unnoticed"
    assert lines[0].startswith("tprns.csv: ")
    for col in ("q1", "ee_x", "ee_err_mm"):
        assert col in lines[0]
    assert any(re.search(r"recorded", ln) for ln in lines[1:])


def test_tolerance_units():
    """The absolute tolerance is 1e-9 in SI units, converted for the mm and deg columns."""
    assert golden.atol_of("ee_err_mm") == pytest.approx(1e-9 * 1e3)
    assert golden.atol_of("att_err_deg") == pytest.approx(np.degrees(1e-9))
    assert golden.atol_of("q3") == golden.atol_of("mom_L_x") == golden.ATOL_SI


def _write(path: Path, A: np.ndarray) -> Path:
    np.savetxt(path, A, delimiter=",", header="t,q1,R1_x", comments="", fmt="%.17g")
    return path


def test_sensitive_columns_are_compared_up_to_their_stable_rows(tmp_path):
    """A column that another CPU's arithmetic makes diverge at row 6 is compared on rows 0-5
    only; the others on every row, and a change there is named with its row."""
    t = np.linspace(0.0, 1.0, 11)
    A = np.column_stack([t, np.sin(t), 1e-3 * np.cos(t)])
    ref = _write(tmp_path / "ref.csv", A)
    V = A.copy()
    V[6:, 2] += 1e-6  # R1_x diverges from row 6 in the variant
    entry = golden.csv_fingerprint(ref, golden.csv_stable_rows(ref, [_write(
        tmp_path / "var.csv", V)]))
    assert entry["stable_rows"] == [11, 11, 6]
    assert golden.compare_csv("r", entry, tmp_path / "var.csv") == []
    W = A.copy()
    W[9, 1] += 1e-4  # a real change in a stable column, between two sampled rows or on one
    lines = golden.compare_csv("r", entry, _write(tmp_path / "w.csv", W))
    assert lines and "q1" in lines[0] and "R1_x" not in lines[0]
    W = A.copy()
    W[3, 2] += 1e-6  # the sensitive column, within its stable rows
    lines = golden.compare_csv("r", entry, _write(tmp_path / "w2.csv", W))
    assert lines and "R1_x" in lines[0]
    short = golden.compare_csv("r", entry, _write(tmp_path / "short.csv", A[:8]))
    assert len(short) == 1 and short[0].startswith("r: 8 rows, recorded 11")
