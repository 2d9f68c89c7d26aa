"""The golden run outputs: regenerate them, fingerprint them, compare them with a tolerance.

The logs of ``make demo``, of ``simulate --dynamic`` (three examples x every algorithm the
manifest recorded: :func:`recorded_algorithms`) and of
``rt --lockstep`` (Example 1) are recorded in ``tests/integration/golden_manifest.json.gz``.
A refactoring must not move them; a change that alters results on purpose regenerates the
manifest (``.venv/bin/python tests/helpers/golden.py --update``) and says why in CHANGELOG.md.

**Values, not bytes.** The last bits of a log depend on the CPU (numpy's SIMD dispatch and
OpenBLAS pick their kernels from the processor), so two machines of one kind write different
bytes for one run. The check compares *values*, column by column, with the tolerance

    |new - recorded| <= ATOL[unit] + RTOL * scale(column)

``scale`` being the column's largest magnitude in the recorded run, ``RTOL = 1e-6`` and
``ATOL`` 1e-9 in SI units (1e-6 mm, 5.7e-8 deg): far below any physical effect (a micrometre
on a metre-sized arm, a microradian) and far above the last bits (rounding differences between
kernels are ~1e-15 relative; the measured differences between CPU variants in the stable
rows are below 1 % of the tolerance, see below). A failure names every file and column that
moved, with the row and both values.

**What a CSV keeps** (the logs are 140 MB, too large to store): the column names, the row
count, each column's scale, 17 rows sampled evenly (the first and the last included), and the
mean and root-mean-square of each column over the compared rows; a change anywhere in those
rows moves a mean or an rms by more than the tolerance unless it cancels exactly.

**Runs that amplify rounding.** A planner crossing a discontinuity of its law (RNS and EJ at
an algorithmic singularity, where the planned rates flip sign within a cycle) turns a last-bit
difference into a physical one: the same run on another CPU takes another path from that row
on. An optimiser's answer is determined only to its tolerance: the global planner's Example 3
(reactionless, a flat valley of its cost) converges on every CPU, to coefficients that differ
by 4e-7 relative, above the stable fraction of the tolerance below. ``--update`` therefore
runs every command three times: with the machine's arithmetic and with two other CPUs'
arithmetic (numpy's SIMD features disabled level by level with ``NPY_DISABLE_CPU_FEATURES``,
OpenBLAS's kernel set with ``OPENBLAS_CORETYPE`` unless the machine's environment sets it
already). A file's *stable rows* are the rows before the first one where a variant differs
from the reference by more than 1 % of the tolerance; only they are compared (and the row
count only when every row is stable). The manifest lists each sensitive file with its stable
rows and the first column that diverged (``--report`` prints them); its sidecar's diverging
numbers and strings (a failure time, a peak) are listed by key and only their presence is
checked.

* run-log sidecars (``*.json`` beside a ``*.csv``) are compared after dropping ``started_at``,
  ``finished_at`` and the global planner's solve times (``optimal.solve_time_s``,
  ``summary.solve_time_s``), and in the real-time runs' ``summary.rt`` ``policy``,
  ``policies``, ``warnings``, ``cpu_dma_latency_us`` and ``machine`` (what the machine granted
  or took); absolute paths become ``<repo>`` / ``<out>``. Numbers with the tolerance above
  (relative to the number itself), everything else exactly;
* ``summary.json`` and other JSON the same way; figures (``*.png``) by their size and a
  grey-level thumbnail (mean absolute difference at most :data:`PNG_TOLERANCE` grey levels,
  or the variants' own difference times 3 for figures of sensitive runs);
* Markdown tables (``reproduce.md``, made from ``summary.json``): their text with every number
  masked (the numbers are ``summary.json``'s);
* anything else (``*.urdf``): its bytes.

``--check --bytes`` (or ``SPACEARM_GOLDEN=bytes`` for the test) compares the SHA-256 of every
output instead (the files' bytes, sidecars normalised as above): for a refactoring on the
machine that wrote the manifest, where not one bit may move. The ``rt --stats`` file is not
produced (it is timing only).
"""

from __future__ import annotations

import argparse
import base64
import gzip
import hashlib
import json
import math
import os
import re
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
MANIFEST = ROOT / "tests" / "integration" / "golden_manifest.json.gz"
EXAMPLES = ("paper-example1", "paper-example2", "paper-example3")
#: Simulated seconds of the lock-step real-time run (Example 1): 200 control cycles.
RT_DURATION_S = 2.0
_RT_MACHINE_KEYS = ("policy", "policies", "warnings", "cpu_dma_latency_us", "machine")

#: relative tolerance, of a column's largest magnitude (a number's own, in JSON)
RTOL = 1e-6
#: absolute tolerance per unit: 1e-9 in SI units
ATOL_SI = 1e-9
_ATOL_UNIT = {"mm": 1e-6, "deg": math.degrees(1e-9)}
#: a variant within this fraction of the tolerance counts as agreeing (stable rows)
STABLE_FRACTION = 1e-2
#: rows sampled per CSV (evenly over the compared rows, first and last included)
SAMPLES = 17
#: figures: the largest mean absolute grey-level difference of the thumbnails (0-255)
PNG_TOLERANCE = 0.5
#: thumbnail width (px) of the figures
THUMB_WIDTH = 96


# ------------------------------------------------------------------------------------------
# the commands


def algorithms() -> list[str]:
    """Every algorithm of the planner registry (the CLI's ``--algorithm`` choices)."""
    out = subprocess.run(
        [sys.executable, "-c", "from spacearm.planners.registry import PLANNERS\n"
         "print(' '.join(PLANNERS))"], check=True, capture_output=True, text=True, cwd=ROOT)
    return out.stdout.split()


def recorded_algorithms(manifest: dict[str, Any]) -> list[str]:
    """The algorithms whose runs the manifest holds (in its commands' order). A planner
    registered after the manifest was written is not among them: the check runs the recorded
    ones (a new per-step planner's own test covers it until ``--update`` records it)."""
    seen: list[str] = []
    for c in manifest["commands"]:
        if "--algorithm" in c:
            alg = c[c.index("--algorithm") + 1]
            if alg not in seen:
                seen.append(alg)
    return seen


def commands(out: Path, algs: list[str] | None = None) -> list[list[list[str]]]:
    """The command lines (after ``python -m spacearm``) whose outputs are kept, in groups
    that may run in parallel: the demo, the dynamic simulations (of ``algs``, default every
    registered algorithm), the lock-step rt run."""
    # what `make demo` runs: the reproduction, then the Panda on its satellite (issue 10)
    demo = [["reproduce", "--out", str(out / "results")]] + [
        ["simulate", f"scenarios/{sc}.toml", "--dynamic",
         "--out", str(out / "results" / sc / "dynamic.csv")]
        for sc in ("panda-on-satellite", "panda-on-satellite-reactionless")]
    sims = [["simulate", f"scenarios/{ex}.toml", "--dynamic", "--algorithm", alg,
             "--out", str(out / "simulate" / f"{ex}-{alg}.csv")]
            for ex in EXAMPLES for alg in (algorithms() if algs is None else algs)]
    rt = [["rt", "scenarios/paper-example1.toml", "--lockstep", "--duration",
           f"{RT_DURATION_S:g}", "--out", str(out / "rt" / "paper-example1-lockstep.csv")]]
    return [demo, sims + rt]


def run_command(args: list[str], env: dict[str, str] | None = None) -> None:
    """One command; exit 0, 1 (a failed run keeps its log) and 3 (a missed task) are kept."""
    e = dict(os.environ, PYTHONHASHSEED="0", **(env or {}))
    r = subprocess.run([sys.executable, "-m", "spacearm", *args], cwd=ROOT, env=e,
                       capture_output=True, text=True)
    if r.returncode not in (0, 1, 3):
        raise RuntimeError(f"spacearm {' '.join(args)}: exit {r.returncode}\n"
                           f"{r.stderr[-2000:]}")


def generate(out: Path, env: dict[str, str] | None = None,
             algs: list[str] | None = None) -> None:
    """Run every command into ``out`` (two groups in parallel: CI has two cores)."""

    def run_group(group: list[list[str]]) -> None:
        for args in group:
            run_command(args, env)

    with ThreadPoolExecutor(max_workers=2) as pool:
        for f in [pool.submit(run_group, g) for g in commands(out, algs)]:
            f.result()


def variant_envs() -> list[dict[str, str]]:
    """The environments that give two other CPUs' arithmetic on this machine: numpy without
    its widest SIMD level (and OpenBLAS's Haswell kernels), then numpy's baseline alone (and
    OpenBLAS's Sandybridge or Nehalem kernels). OpenBLAS is left alone where the machine's
    environment chooses its kernels already (some processors need that)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    found = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    wide = [f for f in found if f.startswith(("X86_V4", "AVX512"))] or found[-1:]
    blas = "OPENBLAS_CORETYPE" not in os.environ
    avx2, avx = __cpu_features__.get("AVX2"), __cpu_features__.get("AVX")
    v1 = {"NPY_DISABLE_CPU_FEATURES": " ".join(wide)}
    v2 = {"NPY_DISABLE_CPU_FEATURES": " ".join(found)}
    if blas:
        if avx2:
            v1["OPENBLAS_CORETYPE"] = "Haswell"
        v2["OPENBLAS_CORETYPE"] = "Sandybridge" if avx else "Nehalem"
    return [v for v in (v1, v2) if v["NPY_DISABLE_CPU_FEATURES"] or len(v) > 1]


# ------------------------------------------------------------------------------------------
# reading the outputs


def atol_of(column: str) -> float:
    from spacearm.telemetry.schema import unit_of

    return _ATOL_UNIT.get(unit_of(column), ATOL_SI)


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.size == 0:
        data = np.zeros((0, len(header)))
    return header, data


def _normalised_json(path: Path, out: Path, sidecar: bool) -> Any:
    meta = json.loads(path.read_text(encoding="utf-8"))
    if sidecar and isinstance(meta, dict):
        meta.pop("started_at", None)
        meta.pop("finished_at", None)
        for block in (meta.get("optimal"), meta.get("summary")):
            if isinstance(block, dict):
                block.pop("solve_time_s", None)
        summ = meta.get("summary")
        rt = summ.get("rt") if isinstance(summ, dict) else None
        if isinstance(rt, dict):
            for k in _RT_MACHINE_KEYS:
                rt.pop(k, None)
    text = json.dumps(meta, indent=1, sort_keys=True)
    text = text.replace(str(out.resolve()), "<out>").replace(str(ROOT), "<repo>")
    return json.loads(text)


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """``{"a.b[2]": leaf}`` of a JSON value."""
    if isinstance(obj, dict):
        out: dict[str, Any] = {}
        for k in sorted(obj):
            out.update(flatten(obj[k], f"{prefix}.{k}" if prefix else str(k)))
        return out or {prefix: {}}
    if isinstance(obj, list):
        out = {}
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}[{i}]"))
        return out or {prefix: []}
    return {prefix: obj}


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def json_close(a: Any, b: Any) -> bool:
    if _is_number(a) and _is_number(b):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        if math.isinf(a) or math.isinf(b):
            return a == b
        return abs(a - b) <= ATOL_SI + RTOL * abs(a)
    return a == b


def _thumb(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        g = im.convert("L")
        w, h = g.size
        tw = min(THUMB_WIDTH, w)
        th = max(1, round(h * tw / w))
        return np.asarray(g.resize((tw, th), Image.Resampling.BOX), dtype=np.uint8)


def _png_size(path: Path) -> list[int]:
    from PIL import Image

    with Image.open(path) as im:
        return list(im.size)


def _sha(path: Path, out: Path) -> str:
    if path.suffix == ".json":
        data = json.dumps(_normalised_json(path, out, path.with_suffix(".csv").exists()),
                          indent=1, sort_keys=True).encode()
    else:
        data = path.read_bytes()
    return hashlib.sha256(data).hexdigest()


def outputs(out: Path) -> list[str]:
    return sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())


# ------------------------------------------------------------------------------------------
# stability against other CPUs' arithmetic


def csv_stable_rows(ref: Path, variants: list[Path]) -> list[int]:
    """Per column of ``ref``: the rows before the first where a variant's log differs by more
    than :data:`STABLE_FRACTION` of the tolerance (all its rows where none does; a variant
    with fewer rows bounds every column)."""
    header, A = read_csv(ref)
    scale = np.abs(A).max(axis=0) if len(A) else np.zeros(len(header))
    tol = np.array([atol_of(c) for c in header]) + RTOL * scale
    stable = np.full(len(header), len(A))
    for v in variants:
        h2, B = read_csv(v)
        if h2 != header:
            return [0] * len(header)
        m = min(len(A), len(B))
        bad = np.abs(A[:m] - B[:m]) > STABLE_FRACTION * tol
        bad |= np.isnan(A[:m]) != np.isnan(B[:m])
        first = np.where(bad.any(axis=0), bad.argmax(axis=0), m)
        stable = np.minimum(stable, first)
    return [int(k) for k in stable]


def json_sensitive(ref: Any, variants: list[Any]) -> list[str]:
    """The keys of a JSON value whose leaves differ in a variant (or are missing there)."""
    a = flatten(ref)
    out = set()
    for v in variants:
        b = flatten(v)
        for k, x in a.items():
            if k not in b:
                out.add(k)
            elif _is_number(x) and _is_number(b[k]):
                if not math.isfinite(x) or not math.isfinite(b[k]):
                    if x != b[k]:
                        out.add(k)
                elif abs(x - b[k]) > STABLE_FRACTION * (ATOL_SI + RTOL * abs(x)):
                    out.add(k)
            elif x != b[k]:
                out.add(k)
    return sorted(out)


# ------------------------------------------------------------------------------------------
# the fingerprint of one output


def _g(x: float) -> float:
    """A value as stored: 12 significant digits (far below the tolerance)."""
    return float(f"{x:.12g}")


def _region_stats(A: np.ndarray, stable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and rms of each column over its stable rows (0 where it has none)."""
    mean, rms = np.zeros(A.shape[1]), np.zeros(A.shape[1])
    for j, k in enumerate(stable):
        if k:
            col = A[:k, j]
            mean[j], rms[j] = col.mean(), np.sqrt(np.mean(col ** 2))
    return mean, rms


def csv_fingerprint(path: Path, stable: list[int] | None = None) -> dict[str, Any]:
    header, A = read_csv(path)
    n = len(A)
    st = np.full(len(header), n) if stable is None else np.minimum(stable, n)
    scale = np.abs(A).max(axis=0) if n else np.zeros(len(header))
    idx = sorted({int(round(i)) for i in np.linspace(0, n - 1, SAMPLES)}) if n else []
    mean, rms = _region_stats(A, st)
    return {
        "kind": "csv", "columns": header, "rows": n, "stable_rows": [int(k) for k in st],
        "scale": [_g(v) for v in scale],
        "sample_rows": idx, "samples": [[_g(v) for v in A[i]] for i in idx],
        "mean": [_g(v) for v in mean], "rms": [_g(v) for v in rms],
    }


def fingerprint(out: Path, rel: str, variants: list[Path] | None = None) -> dict[str, Any]:
    """The manifest entry of one output (``variants``: the same output of the variant runs,
    where they exist, to find what of it is stable)."""
    p = out / rel
    entry: dict[str, Any]
    variants = [v for v in (variants or []) if v.is_file()]
    if p.suffix == ".csv":
        entry = csv_fingerprint(p, csv_stable_rows(p, variants) if variants else None)
    elif p.suffix == ".json":
        sidecar = p.with_suffix(".csv").exists()
        value = _normalised_json(p, out, sidecar)
        entry = {"kind": "json", "values": flatten(value)}
        if variants:
            vs = [_normalised_json(v, v.parents[len(Path(rel).parts) - 1], sidecar)
                  for v in variants]
            entry["sensitive"] = json_sensitive(value, vs)
    elif p.suffix == ".png":
        th = _thumb(p)
        tol = PNG_TOLERANCE
        for v in variants:
            tv = _thumb(v)
            if tv.shape == th.shape:
                tol = max(tol, 3.0 * float(np.abs(tv.astype(float) - th).mean()))
            else:
                tol = 255.0
        entry = {"kind": "png", "size": _png_size(p), "thumb_shape": list(th.shape),
                 "thumb": base64.b64encode(gzip.compress(th.tobytes(), mtime=0)).decode(),
                 "tolerance": round(tol, 3)}
    elif p.suffix == ".md":
        entry = {"kind": "markdown", "masked_sha256": _masked_sha(p)}
    else:
        entry = {"kind": "bytes"}
    entry["sha256"] = _sha(p, out)
    return entry


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _masked_sha(path: Path) -> str:
    """A Markdown table's text with every number masked: its words (statuses, claim verdicts,
    reasons) compared exactly; its numbers are the JSON's, compared there."""
    return hashlib.sha256(_NUMBER.sub("#", path.read_text(encoding="utf-8")).encode()).hexdigest()


# ------------------------------------------------------------------------------------------
# comparing


def _fmt(x: float) -> str:
    return f"{x:.9g}"


def compare_csv(rel: str, exp: dict[str, Any], path: Path) -> list[str]:
    header, A = read_csv(path)
    if header != exp["columns"]:
        gone = [c for c in exp["columns"] if c not in header]
        new = [c for c in header if c not in exp["columns"]]
        return [f"{rel}: columns changed (missing {gone}, new {new})"]
    st, n = np.array(exp["stable_rows"], dtype=int), exp["rows"]
    if (st == n).all() and len(A) != n:
        return [f"{rel}: {len(A)} rows, recorded {n}"]
    if len(A) < st.max(initial=0):
        return [f"{rel}: {len(A)} rows, recorded {n} (the first {st.max()} compared)"]
    tol = np.array([atol_of(c) for c in header]) + RTOL * np.array(exp["scale"])
    moved: dict[int, str] = {}
    for i, row in zip(exp["sample_rows"], exp["samples"], strict=True):
        if i >= len(A):  # beyond every column's stable rows (checked above)
            continue
        rec = np.array(row, dtype=float)
        bad = (np.abs(A[i] - rec) > tol) | (np.isnan(A[i]) != np.isnan(rec))
        for j in np.flatnonzero(bad & (i < st)):
            moved.setdefault(int(j), f"row {i}: {_fmt(A[i, j])}, recorded {_fmt(rec[j])}")
    mean, rms = _region_stats(A, st)
    for what, got, rec in (("mean", mean, exp["mean"]), ("rms", rms, exp["rms"])):
        rec = np.array(rec, dtype=float)
        bad = (np.abs(got - rec) > tol) | (np.isnan(got) != np.isnan(rec))
        for j in np.flatnonzero(bad):
            moved.setdefault(int(j), f"{what} over rows 0-{st[j] - 1}: {_fmt(got[j])}, "
                                     f"recorded {_fmt(rec[j])}")
    if not moved:
        return []
    cols = ", ".join(header[j] for j in sorted(moved))
    lines = [f"{rel}: {len(moved)} column(s) moved beyond the tolerance: {cols}"]
    for j in sorted(moved)[:12]:
        lines.append(f"    {header[j]} (tolerance {tol[j]:.3g}): {moved[j]}")
    return lines


def compare_json(rel: str, exp: dict[str, Any], path: Path, out: Path) -> list[str]:
    got = flatten(_normalised_json(path, out, path.with_suffix(".csv").exists()))
    want = exp["values"]
    sensitive = set(exp.get("sensitive", ()))
    bad = []
    for k in sorted(set(want) | set(got)):
        if k not in got:
            bad.append(f"    {k}: missing (recorded {want[k]!r})")
        elif k not in want:
            bad.append(f"    {k}: new ({got[k]!r})")
        elif k not in sensitive and not json_close(want[k], got[k]):
            bad.append(f"    {k}: {got[k]!r}, recorded {want[k]!r}")
    if not bad:
        return []
    return [f"{rel}: {len(bad)} value(s) moved"] + bad[:12]


def compare_png(rel: str, exp: dict[str, Any], path: Path) -> list[str]:
    if _png_size(path) != exp["size"]:
        return [f"{rel}: figure size {_png_size(path)}, recorded {exp['size']}"]
    th = _thumb(path)
    rec = np.frombuffer(gzip.decompress(base64.b64decode(exp["thumb"])), dtype=np.uint8)
    rec = rec.reshape(exp["thumb_shape"])
    d = float(np.abs(th.astype(float) - rec).mean())
    if d > exp["tolerance"]:
        return [f"{rel}: figure differs by {d:.2f} grey levels on average "
                f"(tolerance {exp['tolerance']})"]
    return []


def compare(expected: dict[str, Any], out: Path, *, exact: bool = False) -> list[str]:
    """Every output under ``out`` against the manifest's ``files``: the lines that say what
    moved (empty: all within the tolerance; ``exact``: byte for byte)."""
    lines: list[str] = []
    got = set(outputs(out))
    for rel in sorted(set(expected) | got):
        if rel not in got:
            lines.append(f"missing   {rel}")
            continue
        if rel not in expected:
            lines.append(f"new       {rel}")
            continue
        exp, p = expected[rel], out / rel
        if exact or exp["kind"] == "bytes":
            if _sha(p, out) != exp["sha256"]:
                lines.append(f"differs   {rel} (bytes)")
        elif exp["kind"] == "csv":
            lines += compare_csv(rel, exp, p)
        elif exp["kind"] == "json":
            lines += compare_json(rel, exp, p, out)
        elif exp["kind"] == "png":
            lines += compare_png(rel, exp, p)
        elif exp["kind"] == "markdown" and _masked_sha(p) != exp["masked_sha256"]:
            lines.append(f"differs   {rel} (its words: a status or a verdict)")
    return lines


def sensitive_report(files: dict[str, Any]) -> list[str]:
    """One line per output that is compared only in part (see the module doc)."""
    lines = []
    for rel, e in sorted(files.items()):
        if e["kind"] == "csv" and min(e["stable_rows"], default=0) < e["rows"]:
            part = [(k, c) for k, c in zip(e["stable_rows"], e["columns"], strict=True)
                    if k < e["rows"]]
            k0, c0 = min(part)
            lines.append(f"{rel}: {len(part)} of {len(e['columns'])} columns compared only "
                         f"in part (another CPU's arithmetic diverges first in {c0} at row "
                         f"{k0} of {e['rows']})")
        elif e["kind"] == "json" and e.get("sensitive"):
            lines.append(f"{rel}: {len(e['sensitive'])} value(s) only checked for presence "
                         f"({', '.join(e['sensitive'][:4])}"
                         f"{', ...' if len(e['sensitive']) > 4 else ''})")
    return lines


# ------------------------------------------------------------------------------------------
# the manifest


def command_lines(out: Path, algs: list[str] | None = None) -> list[list[str]]:
    return [["spacearm", *[a.replace(str(out), "<out>") for a in c]]
            for g in commands(out, algs) for c in g]


def unrecorded(manifest: dict[str, Any],
               registered: list[str] | None = None) -> tuple[list[str], list[str]]:
    """(registered algorithms, default :func:`algorithms`, the manifest does not hold;
    recorded ones no longer registered: a failure, the manifest must be regenerated)."""
    rec = recorded_algorithms(manifest)
    reg = algorithms() if registered is None else list(registered)
    return [a for a in reg if a not in rec], [a for a in rec if a not in reg]


def build_manifest(out: Path, variant_dirs: list[Path]) -> dict[str, Any]:
    files = {rel: fingerprint(out, rel, [d / rel for d in variant_dirs])
             for rel in outputs(out)}
    return {
        "what": "fingerprints of the outputs of the commands below, compared with a "
                "tolerance; see tests/helpers/golden.py",
        "rtol": RTOL, "atol_si": ATOL_SI, "stable_fraction": STABLE_FRACTION,
        "variants": variant_envs(),
        "commands": command_lines(out),
        "files": files,
    }


def load_manifest() -> dict[str, Any]:
    with gzip.open(MANIFEST, "rt", encoding="utf-8") as f:
        return json.load(f)


def write_manifest(m: dict[str, Any]) -> None:
    text = json.dumps(m, indent=0, sort_keys=True, separators=(",", ":")) + "\n"
    with open(MANIFEST, "wb") as f:  # mtime=0: the same manifest, the same bytes
        f.write(gzip.compress(text.encode("utf-8"), compresslevel=9, mtime=0))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--update", action="store_true",
                   help="rewrite the manifest (runs every command 3 times: ~10 min)")
    g.add_argument("--check", action="store_true", help="compare with the manifest")
    g.add_argument("--report", action="store_true",
                   help="list the outputs the manifest compares only in part")
    ap.add_argument("--bytes", action="store_true", help="with --check: byte for byte")
    ap.add_argument("--out", help="scratch directory (default: a temporary one)")
    args = ap.parse_args(argv)
    if args.report:
        lines = sensitive_report(load_manifest()["files"])
        print("\n".join(lines) or "every output is compared whole")
        return 0
    with tempfile.TemporaryDirectory(prefix="spacearm-golden-") as tmp:
        out = Path(args.out or tmp) / "ref"
        algs = None if args.update else recorded_algorithms(load_manifest())
        generate(out, algs=algs)
        if args.update:
            vdirs = []
            for i, env in enumerate(variant_envs()):
                d = Path(args.out or tmp) / f"variant{i + 1}"
                print(f"variant {i + 1}: {env}", file=sys.stderr)
                generate(d, env)
                vdirs.append(d)
            m = build_manifest(out, vdirs)
            write_manifest(m)
            print(f"{MANIFEST.relative_to(ROOT)}: {len(m['files'])} files")
            for line in sensitive_report(m["files"]):
                print("  partly compared: " + line)
            return 0
        m = load_manifest()
        bad = []
        new, gone = unrecorded(m)
        if new:
            print(f"not in the manifest (their own tests cover them; --update records them): "
                  f"{', '.join(new)}", file=sys.stderr)
        if gone:
            bad.append(f"the manifest holds unregistered algorithms {gone} (regenerate it)")
        if m["commands"] != command_lines(out, algs):
            bad.append("the commands differ from the manifest's (regenerate it)")
        bad += compare(m["files"], out, exact=args.bytes)
    print("\n".join(bad) or f"all {len(m['files'])} outputs within the tolerance")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
