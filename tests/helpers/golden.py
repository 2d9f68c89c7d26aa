"""The golden run outputs: regenerate them and hash them (tests/integration/golden_hashes.json).

The redesign of issue 12 (and every refactoring after it) must leave the logs byte-identical.
This module runs the public commands below into a scratch directory and hashes what they
write, after removing only what legitimately differs between two runs or two machines:

* run-log sidecars (``*.json`` beside a ``*.csv``): the keys ``started_at`` and
  ``finished_at`` (wall clock) are dropped, and so are the global planner's solve times
  (``optimal.solve_time_s``, ``summary.solve_time_s``; its path is compared through the log
  and the rest of its record); in the real-time runs' ``summary.rt`` also
  ``policy``, ``policies``, ``warnings``, ``cpu_dma_latency_us`` (what the machine granted
  the processes) and ``machine`` (what it took from them: steal time, throttling). Absolute
  paths are written relative: the repository root becomes ``<repo>`` and the output
  directory ``<out>``. The rest is hashed as re-serialised JSON
  (``json.dumps(obj, indent=1, sort_keys=True)``), so the values are compared, not the layout;
* everything else (``*.csv``, ``*.urdf``, ``summary.json``, the figures' ``*.png``): the
  file's bytes as written.

The ``rt --stats`` file is not produced (it is timing only).

Regenerate the manifest deliberately, after a change that alters results on purpose, with
``.venv/bin/python tests/helpers/golden.py --update`` and say why in CHANGELOG.md.
``--check`` compares without writing (what ``tests/integration/test_golden_hashes.py`` does).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MANIFEST = ROOT / "tests" / "integration" / "golden_hashes.json"
EXAMPLES = ("paper-example1", "paper-example2", "paper-example3")
#: Simulated seconds of the lock-step real-time run (Example 1): 200 control cycles.
RT_DURATION_S = 2.0
_RT_MACHINE_KEYS = ("policy", "policies", "warnings", "cpu_dma_latency_us", "machine")


def algorithms() -> list[str]:
    """Every algorithm of the planner registry (the CLI's ``--algorithm`` choices)."""
    out = subprocess.run(
        [sys.executable, "-c", _ALGS], check=True, capture_output=True, text=True, cwd=ROOT)
    return out.stdout.split()


_ALGS = ("try:\n from spacearm.planners.registry import PLANNERS\n"
         "except ImportError:\n from spacearm.planners import PLANNERS\n"
         "print(' '.join(PLANNERS))")


def commands(out: Path) -> list[list[str]]:
    """The command lines (after ``python -m spacearm``) whose outputs are hashed, in groups
    that may run in parallel: the demo, the dynamic simulations, the lock-step rt run."""
    # what `make demo` runs: the reproduction, then the Panda on its satellite (issue 10)
    demo = [["reproduce", "--out", str(out / "results")]] + [
        ["simulate", f"scenarios/{sc}.toml", "--dynamic",
         "--out", str(out / "results" / sc / "dynamic.csv")]
        for sc in ("panda-on-satellite", "panda-on-satellite-reactionless")]
    sims = [["simulate", f"scenarios/{ex}.toml", "--dynamic", "--algorithm", alg,
             "--out", str(out / "simulate" / f"{ex}-{alg}.csv")]
            for ex in EXAMPLES for alg in algorithms()]
    rt = [["rt", "scenarios/paper-example1.toml", "--lockstep", "--duration",
           f"{RT_DURATION_S:g}", "--out", str(out / "rt" / "paper-example1-lockstep.csv")]]
    return [demo, sims + rt]


def generate(out: Path) -> None:
    """Run every command into ``out`` (two groups in parallel: CI has two cores)."""
    env = dict(os.environ, PYTHONHASHSEED="0")

    def run_group(group: list[list[str]]) -> None:
        for args in group:
            r = subprocess.run([sys.executable, "-m", "spacearm", *args], cwd=ROOT, env=env,
                               capture_output=True, text=True)
            # exit 1 is a run that failed with its reason and kept its log (e.g. RNS stopped at
            # a joint limit, issue 10): its log and sidecar are hashed like any other
            if r.returncode not in (0, 1):
                raise RuntimeError(f"spacearm {' '.join(args)}: exit {r.returncode}\n"
                                   f"{r.stderr[-2000:]}")

    with ThreadPoolExecutor(max_workers=2) as pool:
        for f in [pool.submit(run_group, g) for g in commands(out)]:
            f.result()


def _normalised_sidecar(path: Path, out: Path) -> bytes:
    meta = json.loads(path.read_text(encoding="utf-8"))
    meta.pop("started_at", None)
    meta.pop("finished_at", None)
    for block in (meta.get("optimal"), meta.get("summary")):
        if isinstance(block, dict):
            block.pop("solve_time_s", None)
    rt = meta.get("summary", {}).get("rt") if isinstance(meta.get("summary"), dict) else None
    if isinstance(rt, dict):
        for k in _RT_MACHINE_KEYS:
            rt.pop(k, None)
    text = json.dumps(meta, indent=1, sort_keys=True)
    text = text.replace(str(out.resolve()), "<out>").replace(str(ROOT), "<repo>")
    return text.encode("utf-8")


def hash_outputs(out: Path) -> dict[str, str]:
    """``{path relative to out: sha256}`` of every file under ``out`` (see the module doc)."""
    hashes = {}
    for p in sorted(out.rglob("*")):
        if not p.is_file():
            continue
        if p.suffix == ".json" and p.with_suffix(".csv").exists():
            data = _normalised_sidecar(p, out)
        else:
            data = p.read_bytes()
        hashes[p.relative_to(out).as_posix()] = hashlib.sha256(data).hexdigest()
    return hashes


def manifest(out: Path) -> dict:
    return {
        "what": "SHA-256 of the outputs of the commands below; see tests/helpers/golden.py "
                "for what is normalised before hashing",
        "commands": [["spacearm", *[a.replace(str(out), "<out>") for a in c]]
                     for g in commands(out) for c in g],
        "files": hash_outputs(out),
    }


def diff(expected: dict[str, str], got: dict[str, str]) -> list[str]:
    lines = []
    for k in sorted(set(expected) | set(got)):
        if k not in got:
            lines.append(f"missing   {k}")
        elif k not in expected:
            lines.append(f"new       {k}")
        elif expected[k] != got[k]:
            lines.append(f"differs   {k}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--update", action="store_true", help="rewrite golden_hashes.json")
    g.add_argument("--check", action="store_true", help="compare with golden_hashes.json")
    ap.add_argument("--out", help="scratch directory (default: a temporary one)")
    args = ap.parse_args(argv)
    import tempfile

    with tempfile.TemporaryDirectory(prefix="spacearm-golden-") as tmp:
        out = Path(args.out or tmp)
        generate(out)
        m = manifest(out)
    if args.update:
        MANIFEST.write_text(json.dumps(m, indent=1, sort_keys=True) + "\n")
        print(f"{MANIFEST.relative_to(ROOT)}: {len(m['files'])} files")
        return 0
    bad = diff(json.loads(MANIFEST.read_text())["files"], m["files"])
    print("\n".join(bad) or f"all {len(m['files'])} files identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
