"""One summary key set for every runner (docs/log-format.md, "The summary")."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from spacearm.telemetry import schema
from spacearm.telemetry.summary import ALIASES, RunSummary

DOC = Path(__file__).resolve().parents[2] / "docs" / "log-format.md"


def _rows(n: int, dynamic: bool) -> np.ndarray:
    L = schema.layout(n, dynamic)
    rng = np.random.default_rng(3)
    rows = rng.normal(size=(5, L.width))
    rows[:, L["rate_scale"]] = [[1.0], [0.5], [1.0], [0.9], [1.0]]
    rows[:, L["singularity"]] = [[0], [2], [2], [1], [0]]
    rows[:, L["t"]] = np.arange(5)[:, None] * 0.1
    return rows


def test_kinematic_and_dynamic_share_one_key_set():
    out = {}
    for kind in ("kinematic", "dynamic"):
        s = RunSummary(3, kind)
        s.update(_rows(3, kind == "dynamic"))
        out[kind] = s.to_dict()
    assert set(out["dynamic"]) - set(out["kinematic"]) == {"peak_joint_torque_Nm"}
    assert set(out["kinematic"]) <= set(out["dynamic"])
    for d in out.values():
        assert d["rate_limit_engaged_rows"] == 2
        assert d["singular_rows"] == {"dynamic": 1, "algorithmic": 2}
        assert d["first_singularity_s"] == {"algorithmic": 0.1, "dynamic": 0.30000000000000004}
        for old, new in ALIASES.items():      # the deprecated names repeat the value
            assert d[old] == d[new]


def test_the_docs_table_lists_every_key():
    text = DOC.read_text()
    section = text[text.index("### The summary"):text.index("### How a failed run")]
    documented = set(re.findall(r"`([a-z_A-Z0-9]+)`", section))
    s = RunSummary(2, "dynamic")
    s.update(_rows(2, True))
    missing = set(s.to_dict()) - documented
    assert not missing, f"docs/log-format.md's summary table lacks {sorted(missing)}"
