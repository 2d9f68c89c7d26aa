"""The repository stands alone: no file names a path outside it (the paper material a
developer may have had beside it is rewritten in docs/paper-notes.md), and every citation of
the project's paper notes points at an item that exists."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
NOTES = ROOT / "docs" / "paper-notes.md"
SCOPES = ("src", "docs", "scenarios", "README.md", "REPRODUCTION.md", "CHANGELOG.md", "tests",
          "benchmarks", "build_pinfast.py", "Makefile", ".ci")
TEXT = (".py", ".md", ".toml", ".urdf", ".c", ".cpp", ".js", ".html", ".css", ".txt", "")


def files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard",
                          *SCOPES], cwd=ROOT, capture_output=True, text=True, check=True)
    paths = [ROOT / p for p in out.stdout.split()]
    return [p for p in paths if p.is_file() and p.suffix in TEXT and "vendor" not in p.parts]


def test_no_file_names_a_shared_path():
    this = Path(__file__).resolve()
    bad = []
    # spelled in pieces so that this file does not match itself
    pat = re.compile("shar" r"ed/|ERRATA\.md|EXPERIMENTS\.md|robot-reconstruction\.md"
                     r"|realtime-and-monitor\.md|/wo" "rk/")
    for p in files():
        if p.resolve() == this:
            continue
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if pat.search(line):
                bad.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()[:100]}")
    assert not bad, "paths outside the repository:\n" + "\n".join(bad)


def test_no_bare_errata_citations():
    """Citations are 'notes E12' (docs/paper-notes.md), not the old 'ERRATA 12'."""
    bad = [f"{p.relative_to(ROOT)}:{i}" for p in files() if p.resolve() != Path(__file__).resolve()
           for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1)
           if re.search(r"\bERRATA\b", line)]
    assert not bad, bad


def test_every_cited_note_exists():
    items = set(re.findall(r"\*\*([EXRT]\d+)\b", NOTES.read_text()))
    assert {"E1", "E19", "X1", "R1", "T1"} <= items
    cited: dict[str, list[str]] = {}
    for p in files():
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            for m in re.finditer(r"\bnotes ((?:[EXRT]\d+(?:[-,] ?)?)+)", line):
                for item in re.findall(r"[EXRT]\d+", m.group(1)):
                    cited.setdefault(item, []).append(f"{p.relative_to(ROOT)}:{i}")
    missing = {k: v for k, v in cited.items() if k not in items}
    assert cited, "no citation found: the pattern is wrong"
    assert not missing, missing
