"""The logs of ``make demo``, of ``simulate --dynamic`` (three examples x every algorithm) and
of ``rt --lockstep`` (Example 1) are byte-identical to the recorded manifest.

A refactoring must not change a single bit of them. A change that alters results on purpose
regenerates the manifest (``.venv/bin/python tests/helpers/golden.py --update``) and says why
in CHANGELOG.md. What is hashed, and what is normalised first: ``tests/helpers/golden.py``.
"""

from __future__ import annotations

import json
import os

import pytest
from helpers import golden


def test_logs_match_the_golden_manifest(tmp_path):
    if os.environ.get("SPACEARM_NATIVE", "auto") == "off":
        pytest.skip("the manifest hashes the native path's logs (SPACEARM_NATIVE=off given)")
    expected = json.loads(golden.MANIFEST.read_text())
    assert expected["commands"] == golden.manifest(tmp_path)["commands"]
    golden.generate(tmp_path)
    got = golden.hash_outputs(tmp_path)
    bad = golden.diff(expected["files"], got)
    assert not bad, f"{len(bad)} of {len(expected['files'])} outputs changed:\n" + "\n".join(
        bad[:40])
