"""The numbers, tables and pictures the docs quote, made from the code so they cannot go stale.

The docs mark every number that comes from the code or from a measurement::

    ... 576 runs ...  written as  ... <!--n:feasibility_runs-->576<!--/n--> runs ...

and every generated table as a block between ``<!--block:NAME-->`` and ``<!--/block-->`` lines.
The values come from two places:

* :func:`derived` — computed from the code without running anything (the number of runs of
  each shipped sweep, of ``reproduce`` and of ``beyond``, the tube tolerances tried, the
  global planner's iteration and time budget...). ``--check`` (and
  ``tests/unit/test_docs_numbers.py``) compares every marked value with them;
* ``docs/numbers.json`` — what :func:`measure` measured when it last ran (wall times, the
  feasibility sweep's successes, the tube table, the "Beyond the paper" tables), with the date
  and the machine's load. ``--check`` compares the docs with that file; ``--measure`` runs the
  commands again (minutes) and rewrites it, the docs, ``docs/maps/`` and the README screenshot.

Also generated here: ``docs/foxglove-layout.json`` (from
:func:`spacearm.monitor.foxglove.foxglove_layout`). And checked, given the command line's
parser (:func:`check`'s ``parser``; the test passes ``spacearm.cli.build_parser()``, which this
layer may not import): every option of every ``spacearm`` subcommand is named in docs/cli.md,
and every option of ``spacearm rt`` in docs/rt.md.

``python -m spacearm.experiments.docs_numbers --check`` (fast; exit 1 and the stale places),
``--write`` (rewrite the docs from the code and docs/numbers.json),
``--measure [reproduce feasibility study beyond tube screenshot | all]`` (``make docs``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[3]
NUMBERS = ROOT / "docs" / "numbers.json"
LAYOUT = ROOT / "docs" / "foxglove-layout.json"
SCREENSHOT = ROOT / "docs" / "monitor-replay.png"
MAPS = ROOT / "docs" / "maps"
#: the files whose markers this module keeps
DOCS = ("README.md", "REPRODUCTION.md", "docs/sweep.md", "docs/optimal.md", "docs/rt.md",
        "docs/monitor.md", "docs/cli.md")
FEASIBILITY = ROOT / "sweeps" / "zhou2017-feasibility.toml"
STUDY = ROOT / "sweeps" / "paper-study.toml"
#: the replay shown in the README: the four compared planners of example 1 at this time (s)
SCREENSHOT_T = 6.5
SCREENSHOT_SIZE = (1280, 1000)      # the 3D view and the first row of plots

_NUM = re.compile(r"<!--n:([a-z0-9_]+)-->(.*?)<!--/n-->", re.S)
_BLOCK = re.compile(r"<!--block:([a-z0-9_]+)-->\n(.*?)<!--/block-->", re.S)

__all__ = ["check", "cli_problems", "derived", "measure", "render", "write"]


# ---- values from the code ------------------------------------------------------------------

def _sweep_counts(path: Path) -> tuple[int, int, int]:
    """(runs, planners, runs per planner) of a shipped sweep file, without running it."""
    from spacearm.experiments.sweep.spec import load_sweep

    plan = load_sweep(path)
    planners = {r.inputs.get("planner") for r in plan.runs}
    return len(plan.runs), len(planners), len(plan.runs) // max(1, len(planners))


def derived() -> dict[str, str]:
    """Every number the docs quote that the code gives without running anything."""
    from spacearm.experiments import beyond
    from spacearm.experiments.paths import default_scenario_dir
    from spacearm.experiments.reproduce import LOOPS, find_cases
    from spacearm.planners import COMPARED
    from spacearm.planners.optimal.solve import OptimalOptions

    runs, planners, cells = _sweep_counts(FEASIBILITY)
    study, _, _ = _sweep_counts(STUDY)
    scen = default_scenario_dir()
    cases = find_cases(scen)
    beyond_cases = len(cases) + len(beyond.real_arm_cases(scen))
    opt = OptimalOptions()
    return {
        "feasibility_runs": str(runs),
        "feasibility_planners": str(planners),
        "feasibility_cells": str(cells),
        "study_runs": str(study),
        "readings": str(len(cases)),
        "reproduce_runs": str(len(cases) * len(LOOPS) * len(COMPARED)),
        "beyond_runs": str(beyond_cases * len(beyond.ALGORITHMS) * len(beyond.MODES)),
        "tube_tolerances": str(len(beyond.TUBES_MM)),
        "optimal_max_iterations": str(opt.max_iterations),
        "optimal_max_rounds": str(opt.max_rounds),
        "screenshot_t": f"{SCREENSHOT_T:g}",
    }


def _layout_text() -> str:
    from spacearm.monitor.foxglove import foxglove_layout

    return json.dumps(foxglove_layout(), indent=2) + "\n"


def _options(parser: argparse.ArgumentParser, path: str = "spacearm"
             ) -> Iterable[tuple[str, str]]:
    """``(command, --option)`` of every subcommand, recursively."""
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _options(sub, f"{path} {name}")
        else:
            for o in a.option_strings:
                if o.startswith("--") and o != "--help":
                    yield path, o


def cli_problems(parser: argparse.ArgumentParser) -> list[str]:
    """The options of ``parser`` (``spacearm``'s) that docs/cli.md or docs/rt.md omit."""
    cli_md = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    rt_md = (ROOT / "docs" / "rt.md").read_text(encoding="utf-8")
    out = []
    for cmd, opt in _options(parser):
        if not re.search(re.escape(opt) + r"(?![\w-])", cli_md):
            out.append(f"docs/cli.md: `{cmd}` option {opt} is not documented")
        if cmd == "spacearm rt" and not re.search(re.escape(opt) + r"(?![\w-])", rt_md):
            out.append(f"docs/rt.md: `spacearm rt` option {opt} is not documented")
    return out


# ---- reading and writing the docs ----------------------------------------------------------

def _measured() -> dict[str, Any]:
    if not NUMBERS.is_file():
        return {"numbers": {}, "blocks": {}}
    return json.loads(NUMBERS.read_text(encoding="utf-8"))


def values() -> tuple[dict[str, str], dict[str, str]]:
    """(inline values, blocks): the code's and the last measurement's."""
    m = _measured()
    nums = {**{k: str(v) for k, v in m.get("numbers", {}).items()}, **derived()}
    return nums, dict(m.get("blocks", {}))


def render(text: str, nums: dict[str, str], blocks: dict[str, str], where: str = ""
           ) -> tuple[str, list[str]]:
    """``text`` with every marker's content replaced; and the markers with no value."""
    unknown: list[str] = []

    def num(m: re.Match) -> str:
        key = m.group(1)
        if key not in nums:
            unknown.append(f"{where}: no value for <!--n:{key}-->")
            return m.group(0)
        return f"<!--n:{key}-->{nums[key]}<!--/n-->"

    def block(m: re.Match) -> str:
        key = m.group(1)
        if key not in blocks:
            unknown.append(f"{where}: no value for <!--block:{key}-->")
            return m.group(0)
        body = blocks[key].rstrip("\n") + "\n"
        return f"<!--block:{key}-->\n{body}<!--/block-->"

    return _BLOCK.sub(block, _NUM.sub(num, text)), unknown


def check(parser: argparse.ArgumentParser | None = None) -> list[str]:
    """Every place where the docs disagree with the code or with docs/numbers.json (and, given
    the command line's ``parser``, every option the CLI docs omit)."""
    nums, blocks = values()
    problems: list[str] = []
    for rel in DOCS:
        path = ROOT / rel
        text = path.read_text(encoding="utf-8")
        new, unknown = render(text, nums, blocks, rel)
        problems += unknown
        for m in _NUM.finditer(text):
            key, got = m.group(1), m.group(2)
            if key in nums and got != nums[key]:
                src = "the code" if key in derived() else "docs/numbers.json"
                problems.append(f"{rel}: {key} is {got!r}, {src} says {nums[key]!r}")
        for m in _BLOCK.finditer(text):
            key = m.group(1)
            if key in blocks and m.group(2).rstrip("\n") != blocks[key].rstrip("\n"):
                problems.append(f"{rel}: block {key} differs from docs/numbers.json")
    if not LAYOUT.is_file() or LAYOUT.read_text(encoding="utf-8") != _layout_text():
        problems.append(f"{LAYOUT.relative_to(ROOT)}: not spacearm.monitor.foxglove."
                        "foxglove_layout()")
    return problems + (cli_problems(parser) if parser is not None else [])


def write() -> list[Path]:
    """Rewrite the markers of the docs and the generated files; returns what changed."""
    from spacearm.telemetry.outputs import write_text

    nums, blocks = values()
    changed = []
    for rel in DOCS:
        path = ROOT / rel
        text = path.read_text(encoding="utf-8")
        new, unknown = render(text, nums, blocks, rel)
        if unknown:
            raise SystemExit("\n".join(unknown))
        if new != text:
            write_text(path, new, rel)
            changed.append(path)
    layout = _layout_text()
    if not LAYOUT.is_file() or LAYOUT.read_text(encoding="utf-8") != layout:
        write_text(LAYOUT, layout, "the Foxglove layout")
        changed.append(LAYOUT)
    return changed


# ---- measuring -----------------------------------------------------------------------------

def duration_text(seconds: float) -> str:
    """``"50 s"``, ``"5 min 37 s"``."""
    s = int(round(seconds))
    return f"{s} s" if s < 60 else f"{s // 60} min {s % 60} s"


def timed_text(seconds: float, load: float) -> str:
    """A wall time as the docs quote it, with the machine's load then (a time measured on a
    busy shared machine says so): ``"5 min 37 s at load 9"``."""
    return f"{duration_text(seconds)} at load {load:.0f}"


def _run(args: list[str], what: str) -> str:
    """Run ``python -m ARGS`` in the repository; its wall time and the load (the 5-minute load
    average at the end, :func:`timed_text`). Exit 1 is a run that failed with its reason (an
    expected outcome of some planners), anything else an error."""
    t0 = time.perf_counter()
    print(f"docs_numbers: {what}: python -m {' '.join(args)}", file=sys.stderr, flush=True)
    r = subprocess.run([sys.executable, "-m", *args], cwd=ROOT)
    if r.returncode not in (0, 1):
        raise SystemExit(f"docs_numbers: {what} ended with exit {r.returncode}")
    return timed_text(time.perf_counter() - t0, os.getloadavg()[1])


def _measure_reproduce(out: Path, m: dict) -> None:
    from spacearm.experiments.reproduce import format_dynamic_markdown, reproduce_dynamic

    m["numbers"]["reproduce_time"] = _run(["spacearm", "reproduce", "--out", str(out)],
                                          "reproduce")
    m["blocks"]["reproduce_tables"] = (out / "reproduce.md").read_text(encoding="utf-8")
    print("docs_numbers: the dynamic runs of the main readings", file=sys.stderr, flush=True)
    m["blocks"]["dynamic_table"] = format_dynamic_markdown(reproduce_dynamic(out / "dynamic"))


def _measure_feasibility(out: Path, m: dict) -> None:
    from spacearm.experiments.sweep.report import load_dir

    d = out / "feasibility"
    if d.exists():
        shutil.rmtree(d)
    m["numbers"]["feasibility_time"] = _run(
        ["spacearm", "sweep", str(FEASIBILITY), "--out", str(d)], "feasibility sweep")
    _meta, rows = load_dir(d)
    for p in sorted({r["planner"] for r in rows}):
        m["numbers"][f"feasibility_ok_{p}"] = str(
            sum(bool(r["success"]) for r in rows if r["planner"] == p))
    m["numbers"]["feasibility_failed"] = str(
        sum(r["status"] == "failed" for r in rows if r["planner"] != "optimal"))
    dest = MAPS / FEASIBILITY.stem
    dest.mkdir(parents=True, exist_ok=True)
    for png in sorted((d / "maps").glob("*.png")):
        shutil.copyfile(png, dest / png.name)


def _measure_study(out: Path, m: dict) -> None:
    d = out / "study"
    if d.exists():
        shutil.rmtree(d)
    m["numbers"]["study_time"] = _run(["spacearm", "sweep", str(STUDY), "--out", str(d)],
                                      "paper study")


def _measure_beyond(out: Path, m: dict) -> None:
    d = out / "beyond"
    m["numbers"]["beyond_time"] = _run(["spacearm.experiments.beyond", "--out", str(d)],
                                       "beyond")
    m["blocks"]["beyond_tables"] = (d / "beyond.md").read_text(encoding="utf-8")


def _measure_tube(out: Path, m: dict) -> None:
    d = out / "beyond"
    m["numbers"]["tube_time"] = _run(["spacearm.experiments.beyond", "--tube", "--out",
                                      str(d)], "tube")
    m["blocks"]["tube_table"] = (d / "tube.md").read_text(encoding="utf-8")
    res = json.loads((d / "tube.json").read_text(encoding="utf-8"))
    for mode, tag in (("segment", ""), ("trajectory", "timed_")):
        rs = [r for r in res if r.get("ee_path", "segment") == mode]
        ok = [{t["tolerance_mm"] for t in r["tried"] if t["success"]} for r in rs]
        for k, r in enumerate(rs, 1):
            m["numbers"][f"tube_{tag}smallest_ex{k}"] = (
                f"{r['smallest_mm']:g} mm" if r["smallest_mm"] is not None else "none")
        both = set.intersection(*ok) if ok else set()
        m["numbers"][f"tube_{tag}smallest_both"] = f"{min(both):g} mm" if both else "none"


def screenshot(results: Path, dest: Path = SCREENSHOT, t: float = SCREENSHOT_T) -> Path:
    """``dest``: ``spacearm view`` of example 1's four compared planners (``results`` from
    ``spacearm reproduce``) at time ``t``, in headless Chromium (Playwright; Debian's
    /usr/bin/chromium)."""
    from playwright.sync_api import sync_playwright

    from spacearm.planners import COMPARED
    from spacearm.telemetry.outputs import atomic_file

    runs = [results / "example1" / f"{a}.csv" for a in COMPARED]
    missing = [str(p) for p in runs if not p.is_file()]
    if missing:
        raise SystemExit(f"docs_numbers: no {', '.join(missing)}: run `make demo` (or "
                         "--measure reproduce) first")
    proc = subprocess.Popen([sys.executable, "-m", "spacearm", "view", *map(str, runs)],
                            stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        m = re.match(r"view: (\S+)", proc.stdout.readline() if proc.stdout else "")
        if not m:
            raise SystemExit("docs_numbers: spacearm view printed no URL")
        args = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader"]
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                  args=args)
            w, h = SCREENSHOT_SIZE
            pg = b.new_context(viewport={"width": w, "height": h}).new_page()
            pg.goto(m.group(1))
            pg.wait_for_function("() => window.spacearmReplay && window.spacearmView"
                                 " && window.spacearmView.info().runs > 0")
            pg.evaluate(f"() => window.spacearmReplay.setTime({t})")
            pg.wait_for_timeout(500)
            pg.evaluate("() => new Promise(r => requestAnimationFrame(() => "
                        "requestAnimationFrame(r)))")
            with atomic_file(dest, "the screenshot") as fh:
                fh.write(pg.screenshot(type="png"))
            b.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    return dest


STEPS: dict[str, Callable[[Path, dict], None]] = {
    "reproduce": _measure_reproduce,
    "feasibility": _measure_feasibility,
    "study": _measure_study,
    "beyond": _measure_beyond,
    "tube": _measure_tube,
}


def measure(steps: Iterable[str], out: Path) -> None:
    """Run ``steps`` (names of :data:`STEPS` and ``screenshot``) into ``out``; record what
    they measured in docs/numbers.json and rewrite the docs."""
    from spacearm.telemetry.outputs import write_text

    m = _measured()
    m.setdefault("numbers", {})
    m.setdefault("blocks", {})
    out.mkdir(parents=True, exist_ok=True)
    steps = list(steps)
    for s in steps:
        if s == "screenshot":
            screenshot(out)
        else:
            STEPS[s](out, m)
        load = os.getloadavg()
        m.setdefault("measured", {})[s] = {
            "at": datetime.now(UTC).isoformat(timespec="seconds"),
            "cpus": os.cpu_count(), "load_average_1_5_15": [round(x, 2) for x in load]}
        # after every step: the docs agree with docs/numbers.json even if a later step fails
        write_text(NUMBERS, json.dumps(m, indent=1, sort_keys=True) + "\n", "docs/numbers.json")
        write()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m spacearm.experiments.docs_numbers",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--check", action="store_true",
                   help="report stale docs (exit 1); the CLI options: the test")
    g.add_argument("--write", action="store_true", help="rewrite the docs' numbers")
    g.add_argument("--measure", nargs="+", metavar="STEP",
                   choices=[*STEPS, "screenshot", "all"],
                   help="run and measure again: " + ", ".join([*STEPS, "screenshot"])
                        + " or all (minutes)")
    ap.add_argument("--out", default=str(ROOT / "results"),
                    help="where --measure runs (default: results/, as make demo)")
    args = ap.parse_args(argv)
    if args.check:
        problems = check()
        for p in problems:
            print(p)
        return 1 if problems else 0
    if args.write:
        for p in write():
            print(f"wrote {p.relative_to(ROOT)}")
        return 0
    steps = [*STEPS, "screenshot"] if "all" in args.measure else args.measure
    measure(steps, Path(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
