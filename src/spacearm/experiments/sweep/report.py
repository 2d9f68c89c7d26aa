"""Maps and summary of a sweep directory: ``maps/<planner>.png`` and ``summary.md``.

A map shows, for one planner, the two axes the sweep file names in ``sweep.map``: each cell
holds the runs with those two values (over every other axis); its colour is the worst final
error of those runs (attitude on the left, end-effector on the right, log scale) and its text
the successes over the runs. Success is the sweep's ``[success]`` criterion.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from spacearm.errors import InputError
from spacearm.experiments.sweep.post import run_step
from spacearm.experiments.sweep.spec import Tolerances
from spacearm.experiments.sweep.store import read_results
from spacearm.telemetry.outputs import atomic_file, write_text


def load_dir(out: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The sweep description (``sweep.json``) and its rows (results of the current set)."""
    out = Path(out)
    meta_p = out / "sweep.json"
    if not meta_p.is_file():
        raise InputError(f"{out}: not a sweep directory (no sweep.json; run spacearm sweep)")
    try:
        meta = json.loads(meta_p.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise InputError(f"{meta_p}: unreadable sweep description "
                         f"({' '.join(str(exc).split())[:200]})") from None
    _check_meta(meta_p, meta)
    keys = set(meta["keys"])
    rows = [r for r in read_results(out).to_pylist() if r.get("key") in keys]
    return meta, rows


def _check_meta(path: Path, meta: Any) -> None:
    """``sweep.json`` has what the report reads (one line naming the key otherwise)."""
    def bad(what: str) -> InputError:
        return InputError(f"{path}: not a sweep description written by spacearm sweep ({what})")

    if not isinstance(meta, dict):
        raise bad("not a JSON object")
    if not isinstance(meta.get("name"), str):
        raise bad("name")
    if not isinstance(meta.get("keys"), list) or not all(isinstance(k, str)
                                                          for k in meta["keys"]):
        raise bad("keys")
    cols = meta.get("columns")
    if not isinstance(cols, list) or not all(
            isinstance(c, dict) and isinstance(c.get("name"), str)
            and isinstance(c.get("label"), str) for c in cols):
        raise bad("columns")
    m = meta.get("map")
    if m is not None and (not isinstance(m, list) or len(m) != 2
                          or not all(isinstance(x, str) for x in m)):
        raise bad("map")
    tol = meta.get("tolerances")
    if not isinstance(tol, dict) or set(tol) != {"attitude_tol_deg", "ee_tol_mm",
                                                 "allow_rate_limit"}:
        raise bad("tolerances")
    al = meta.get("aliases", [])
    if not isinstance(al, list) or not all(isinstance(a, dict) and isinstance(a.get("key"), str)
                                           and isinstance(a.get("inputs"), dict) for a in al):
        raise bad("aliases")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _sorted_values(rows: list[dict[str, Any]], col: str) -> list[Any]:
    vals = {r[col] for r in rows if r.get(col) is not None}
    try:
        return sorted(vals)
    except TypeError:
        return sorted(vals, key=str)


def _cells(rows, xa, ya):
    cells: dict[tuple[Any, Any], list[dict[str, Any]]] = {}
    for r in rows:
        cells.setdefault((r.get(xa), r.get(ya)), []).append(r)
    return cells


def _worst(runs, col) -> float:
    vals = [r[col] for r in runs if r.get(col) is not None and math.isfinite(r[col])]
    return max(vals) if vals else math.nan


def _cell_text(runs) -> str:
    ok = sum(bool(r["success"]) for r in runs)
    if len(runs) == 1:
        r = runs[0]
        if r["status"] in ("error", "lost"):
            return "err"
        return "ok" if ok else ("fail" if r["status"] in ("met", "missed") else "stop")
    return f"{ok}/{len(runs)}"


def _planner_label(name: str) -> str:
    """``name`` with the registry's label (its equation), e.g. ``tprns: TP-RNS (41)``; a label
    that already begins with the name is the label alone (``optimal (global)``)."""
    from spacearm.planners.registry import ENTRIES

    e = ENTRIES.get(name)
    if e is None or e.label == name:
        return name
    if e.label.lower().startswith(name.lower()):
        return e.label
    return f"{name}: {e.label}"


def _wrap(text: str, width_in: float, fontsize: float) -> str:
    """``text`` broken into lines no wider than ``width_in`` inches at ``fontsize`` points
    (each line of it on its own; a generous 0.6 em per character)."""
    import textwrap

    n = max(16, int(width_in * 72.0 / (0.6 * fontsize)))
    return "\n".join(textwrap.fill(line, n, break_on_hyphens=False) if line else ""
                     for line in text.split("\n"))


def _with_aliases(meta: dict[str, Any], rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows plus, for every combination removed as a duplicate, a copy of the run it equals
    under its own inputs (so a faceted map shows e.g. angle 0 under every rotation axis)."""
    by_key = {r["key"]: r for r in rows}
    extra = [{**by_key[a["key"]], **a["inputs"]} for a in meta.get("aliases", [])
             if a["key"] in by_key]
    return rows + extra


def planner_map(meta: dict[str, Any], rows: list[dict[str, Any]], planner: str,
                dest: Path, norms: dict[str, tuple[float, float]]) -> Path:
    """One planner's map as a PNG: two panels (final attitude error, final EE error), one
    row of them per value of the sweep's ``facet`` column (if any)."""
    return _save_png(map_figure(meta, rows, planner, norms), dest, "the map")


def _save_png(fig, dest: Path, what: str) -> Path:
    """Write ``fig`` to ``dest`` as a PNG (atomically, ``what`` naming it in an error) and
    close it."""
    import matplotlib.pyplot as plt

    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_file(dest, what) as fh:
            fig.savefig(fh, dpi=MAP_DPI, format="png")
    finally:
        plt.close(fig)
    return dest


MAP_DPI = 110
_TITLE_PT = 10       # panel titles
_HEAD_PT = 9         # the figure's heading


def map_figure(meta: dict[str, Any], rows: list[dict[str, Any]], planner: str,
               norms: dict[str, tuple[float, float]]):
    """The matplotlib figure of :func:`planner_map` (the caller closes it). Every title is
    wrapped to the width it has, so none runs into another or off the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xa, ya = meta["map"]
    facet = meta.get("facet")
    tol = Tolerances(**meta["tolerances"])
    shown_rows = _with_aliases(meta, rows) if facet else rows
    xs, ys = _sorted_values(shown_rows, xa), _sorted_values(shown_rows, ya)
    fvals = _sorted_values(shown_rows, facet) if facet else [None]
    others = [c["name"] for c in meta["columns"]
              if c["name"] not in (xa, ya, facet, "planner")
              and len(_sorted_values(rows, c["name"])) > 1]
    robots = sorted({r["robot"] for r in rows})
    robot = robots[0] if len(robots) == 1 else f"{len(robots)} robot variants"
    width = max(9.0, 1.1 * len(xs) * 2 + 3)
    done = len(rows)
    ok = sum(bool(r["success"]) for r in rows)
    over = f"; a cell = the runs over {', '.join(others)}" if others else ""
    head = _wrap(
        f"{meta['name']}: planner {_planner_label(planner)} on {robot}: {ok}/{done} runs "
        f"succeed\n"
        f"success = {tol.text()}\n"
        f"colour: the worst final error of the cell's runs; red box, bold text: every run of "
        f"the cell succeeds; dashed: some do\n"
        f"cell text: successes/runs{over}; one run: ok, fail, stop (run stopped early) "
        f"or err; grey: not run", 0.92 * width, _HEAD_PT)
    head_h = (head.count("\n") + 1) * _HEAD_PT * 1.35 / 72.0
    fig, axes = plt.subplots(len(fvals), 2, squeeze=False,
                             figsize=(width, len(fvals) * max(3.4, 0.5 * len(ys) + 1.9)
                                      + head_h + 0.4),
                             constrained_layout=True)
    # a panel has about 40 % of the width (the rest: its colour bar, labels, margins)
    panel_w = 0.4 * width
    for k, fv in enumerate(fvals):
        sub = [r for r in shown_rows if facet is None or r.get(facet) == fv]
        _panels(fig, axes[k], meta, sub, xs, ys, norms, tol,
                None if facet is None else f"{facet} = {_fmt(fv)}", panel_w)
    fig.suptitle(head, fontsize=_HEAD_PT)
    return fig


def _panels(fig, axes, meta, rows, xs, ys, norms, tol: Tolerances, facet: str | None,
            panel_w: float) -> None:
    import matplotlib
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm

    xa, ya = meta["map"]
    labels = {c["name"]: c["label"] for c in meta["columns"]}
    cells = _cells(rows, xa, ya)
    panels = (("target_attitude_error_deg", "final attitude error (deg)", tol.attitude_tol_deg),
              ("target_ee_error_mm", "final end-effector error (mm)", tol.ee_tol_mm))
    for ax, (col, title, tv) in zip(axes, panels, strict=True):
        grid = np.full((len(ys), len(xs)), np.nan)
        for (x, y), runs in cells.items():
            if x in xs and y in ys:
                grid[ys.index(y), xs.index(x)] = _worst(runs, col)
        lo, hi = norms[col]
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="#d9d9d9")
        shown = np.where(np.isfinite(grid), np.clip(grid, lo, hi), np.nan)
        im = ax.imshow(shown, origin="lower", aspect="auto", cmap=cmap,
                       norm=LogNorm(vmin=lo, vmax=hi), interpolation="nearest")
        for (x, y), runs in cells.items():
            if x not in xs or y not in ys:
                continue
            i, j = ys.index(y), xs.index(x)
            ok = all(r["success"] for r in runs)
            v = grid[i, j]
            light = (not math.isfinite(v)) or (math.log(max(v, lo)) - math.log(lo)
                                               > 0.6 * (math.log(hi) - math.log(lo)))
            ax.text(j, i, _cell_text(runs), ha="center", va="center", fontsize=8,
                    color="black" if light else "white",
                    fontweight="bold" if ok else "normal")
            if any(r["success"] for r in runs):  # all succeed: solid red box; some: dashed
                ax.add_patch(plt.Rectangle((j - 0.45, i - 0.45), 0.9, 0.9, fill=False,
                                           edgecolor="#e6194b", linewidth=1.8,
                                           linestyle="-" if ok else "--"))
        ax.set_xticks(range(len(xs)), [_fmt(v) for v in xs], rotation=45 if len(xs) > 8 else 0)
        ax.set_yticks(range(len(ys)), [_fmt(v) for v in ys])
        ax.set_xlabel(labels.get(xa, xa))
        ax.set_ylabel(labels.get(ya, ya))
        ax.set_title(_wrap(title + (f"\n{facet}" if facet else ""), panel_w, _TITLE_PT),
                     fontsize=_TITLE_PT)
        cb = fig.colorbar(im, ax=ax, shrink=0.9)
        cb.ax.minorticks_off()  # decades only (drawing minor log ticks is slow)
        unit = title.rsplit("(", 1)[-1].rstrip(")")
        cb.set_label(f"{unit} (red line: tolerance {tv:g} {unit})")
        if lo <= tv <= hi:
            cb.ax.axhline(tv, color="#e6194b", linewidth=2)


def _norms(rows) -> dict[str, tuple[float, float]]:
    out = {}
    for col in ("target_attitude_error_deg", "target_ee_error_mm"):
        vals = [r[col] for r in rows if r.get(col) is not None and math.isfinite(r[col])
                and r[col] > 0]
        if not vals:
            out[col] = (1e-6, 1.0)
            continue
        hi = max(vals)
        lo = max(min(vals), hi * 1e-9)
        out[col] = (lo, hi if hi > lo else lo * 10)
    return out


def markdown(meta: dict[str, Any], rows: list[dict[str, Any]], maps: dict[str, Path],
             out: Path) -> str:
    tol = Tolerances(**meta["tolerances"])
    labels = {c["name"]: c["label"] for c in meta["columns"]}
    planners = _sorted_values(rows, "planner")
    robots = sorted({r["robot"] for r in rows})
    total = len(meta["keys"])
    by_status: dict[str, int] = {}
    for r in rows:
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1
    lines = [f"# Sweep `{meta['name']}`", ""]
    if meta.get("description"):
        lines += [meta["description"].strip(), ""]
    lines += [
        f"- runs: {len(rows)} of {total} done"
        + (f" (`--limit {meta['limit']}` of the file's {meta['plan_size']} runs)"
           if meta.get("limit") and meta.get("plan_size", 0) > total else "")
        + (f" ({total - len(rows)} missing: re-run with `--resume`)" if len(rows) < total
           else "")
        + "; " + ", ".join(f"{v} {k}" for k, v in sorted(by_status.items())),
        f"- robot: {', '.join(robots)}",
        f"- success: {tol.text()}",
        "- inputs: " + "; ".join(f"`{c['name']}` = {c['label']}" for c in meta["columns"]),
        "",
        "| planner | runs | succeed | met | missed | failed | median final attitude error "
        "(deg) | median final EE error (mm) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in planners:
        rs = [r for r in rows if r["planner"] == p]
        lines.append(f"| {p} | {len(rs)} | {sum(bool(r['success']) for r in rs)} | "
                     + "".join(f"{sum(r['status'] == k for r in rs)} | "
                               for k in ("met", "missed", "failed"))
                     + f"{_median(rs, 'target_attitude_error_deg'):.3g} | "
                     f"{_median(rs, 'target_ee_error_mm'):.3g} |")
    if meta.get("map"):
        xa, ya = meta["map"]
        lines += ["", f"Per planner: rows {labels.get(ya, ya)}, columns {labels.get(xa, xa)}; "
                  "a cell: successes/runs, then the worst final attitude (deg) and EE (mm) "
                  "errors of its runs.", ""]
        for p in planners:
            rs = [r for r in rows if r["planner"] == p]
            xs, ys = _sorted_values(rs, xa), _sorted_values(rs, ya)
            cells = _cells(rs, xa, ya)
            lines += [f"## {_planner_label(p)}", ""]
            if p in maps:
                lines += [f"![{p} map]({maps[p].relative_to(out).as_posix()})", ""]
            lines += [f"| {ya} \\ {xa} | " + " | ".join(_fmt(x) for x in xs) + " |",
                      "|---|" + "---|" * len(xs)]
            for y in ys:
                cols = []
                for x in xs:
                    c = cells.get((x, y))
                    if not c:
                        cols.append("-")
                        continue
                    ok = sum(bool(r["success"]) for r in c)
                    cols.append(f"{ok}/{len(c)} ({_worst(c, 'target_attitude_error_deg'):.2g}, "
                                f"{_worst(c, 'target_ee_error_mm'):.3g})")
                lines.append(f"| {_fmt(y)} | " + " | ".join(cols) + " |")
            lines.append("")
    failed = [r for r in rows if r["status"] not in ("met", "missed")]
    if failed:
        reasons: dict[str, int] = {}
        for r in failed:
            k = f"{r['status']}: {(r['reason'] or '').split(':')[-1].strip()[:80]}"
            reasons[k] = reasons.get(k, 0) + 1
        lines += ["## Runs that did not run to their end", ""]
        lines += [f"- {n} x {k}" for k, n in sorted(reasons.items(), key=lambda kv: -kv[1])]
        lines.append("")
    lines += ["Re-run any row alone: write its `scenario_toml` to a file in this directory "
              "(robot files are under `robots/`) and run `spacearm plan FILE --out run.csv` "
              "(`spacearm simulate --dynamic` for mode dynamic).", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------ Monte Carlo


def is_monte_carlo(meta: dict[str, Any]) -> bool:
    """The sweep has a ``[monte_carlo]`` table (its draws are input columns)."""
    from spacearm.experiments.sweep.spec import MC_RUN

    return any(c["name"] == MC_RUN for c in meta["columns"])


def _mc_groups(meta: dict[str, Any], rows: list[dict[str, Any]]
               ) -> list[tuple[str, list[dict[str, Any]]]]:
    """The rows by the inputs that are not drawn (scenario, planner, mode, ...): one set of
    draws each, labelled by the inputs that differ between the groups."""
    from spacearm.experiments.sweep.spec import is_mc_column

    fixed = [c["name"] for c in meta["columns"] if not is_mc_column(c["name"])]
    for c in ("mode", "planner"):
        if c not in fixed:
            fixed.append(c)
    varying = [c for c in fixed if len({str(r.get(c)) for r in rows}) > 1]
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(str(r.get(c)) for c in fixed), []).append(r)
    out = []
    for key, rs in groups.items():
        label = ", ".join(f"{c} = {v}" for c, v in zip(fixed, key, strict=True) if c in varying)
        out.append((label or "all runs", sorted(rs, key=lambda r: r.get("mc_run", 0))))
    return sorted(out)


def _badness(r: dict[str, Any], tol: Tolerances) -> float:
    """How far a run is from success: the larger of its final errors over their tolerances
    (inf for a run with no final state)."""
    a, e = r.get("target_attitude_error_deg"), r.get("target_ee_error_mm")
    if a is None or e is None or not (math.isfinite(a) and math.isfinite(e)):
        return math.inf
    return max(a / max(tol.attitude_tol_deg, 1e-300), e / max(tol.ee_tol_mm, 1e-300))


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success probability from ``k`` of ``n``."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def _pct(vals: list[float], q: float) -> float:
    vals = sorted(vals)
    if not vals:
        return math.nan
    k = (len(vals) - 1) * q
    lo, hi = math.floor(k), math.ceil(k)
    return vals[lo] + (vals[hi] - vals[lo]) * (k - lo)


def mc_markdown(meta: dict[str, Any], rows: list[dict[str, Any]], figure: Path | None,
                out: Path, worst: int = 5) -> str:
    """The Monte Carlo section of ``summary.md``: per set of draws the success rate (with its
    95 % interval), the final errors' percentiles and the worst runs (their draws, to re-run
    alone)."""
    from spacearm.experiments.sweep.spec import is_mc_column

    tol = Tolerances(**meta["tolerances"])
    drawn = [c["name"] for c in meta["columns"] if is_mc_column(c["name"])
             and c["name"] != "mc_run"]
    lines = ["## Monte Carlo", "",
             f"Success: {tol.text()}. Each set draws the same dispersions (draw `i` of every "
             "set has the same values), so the sets compare run by run.", ""]
    if figure is not None:
        lines += [f"![final errors, cumulative]({figure.relative_to(out).as_posix()})", ""]
    lines += ["| set | runs | succeed | success rate (95 % interval) | final attitude error "
              "p50 / p90 / max (deg) | final EE error p50 / p90 / max (mm) |",
              "|---|---|---|---|---|---|"]
    groups = _mc_groups(meta, rows)
    for label, rs in groups:
        k = sum(bool(r["success"]) for r in rs)
        lo, hi = wilson_interval(k, len(rs))
        att = [r["target_attitude_error_deg"] if r.get("target_attitude_error_deg") is not None
               else math.inf for r in rs]
        ee = [r["target_ee_error_mm"] if r.get("target_ee_error_mm") is not None else math.inf
              for r in rs]
        lines.append(f"| {label} | {len(rs)} | {k} | {100 * k / max(len(rs), 1):.0f} % "
                     f"({100 * lo:.0f}-{100 * hi:.0f} %) | {_pct(att, .5):.3g} / "
                     f"{_pct(att, .9):.3g} / {max(att):.3g} | {_pct(ee, .5):.3g} / "
                     f"{_pct(ee, .9):.3g} / {max(ee):.3g} |")
    lines.append("")
    for label, rs in groups:
        ranked = sorted(rs, key=lambda r: -_badness(r, tol))[:worst]
        lines += [f"### Worst runs: {label}", "",
                  "| key | draw | " + " | ".join(f"`{c}`" for c in drawn)
                  + " | status | final attitude (deg) | final EE (mm) | reason |",
                  "|---|---|" + "---|" * len(drawn) + "---|---|---|---|"]
        for r in ranked:
            vals = " | ".join(_fmt(r.get(c)) for c in drawn)
            a, e = r.get("target_attitude_error_deg"), r.get("target_ee_error_mm")
            lines.append(f"| `{r['key']}` | {r.get('mc_run')} | {vals} | {r['status']} | "
                         f"{'-' if a is None else f'{a:.3g}'} | "
                         f"{'-' if e is None else f'{e:.3g}'} | "
                         f"{(r.get('reason') or '')[:120]} |")
        lines.append("")
    lines += ["A run's `scenario_toml` (its drawn values in `[plant]` and `[task]`, its plant "
              "seed) re-runs it alone: `spacearm simulate FILE --dynamic` gives its numbers.",
              ""]
    return "\n".join(lines)


def mc_figure(meta: dict[str, Any], rows: list[dict[str, Any]], dest: Path) -> Path:
    """The empirical cumulative distribution of the final errors per set of draws (two
    panels: attitude, end-effector; log scale), the tolerance as a red line; a run with no
    final state counts and keeps its curve below 1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    import numpy as np

    tol = Tolerances(**meta["tolerances"])
    groups = _mc_groups(meta, rows)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    panels = (("target_attitude_error_deg", "final base attitude error (deg)",
               tol.attitude_tol_deg),
              ("target_ee_error_mm", "final end-effector error (mm)", tol.ee_tol_mm))
    for ax, (col, title, tv) in zip(axes, panels, strict=True):
        lo = math.inf
        for label, rs in groups:
            vals = [r[col] for r in rs if r.get(col) is not None and math.isfinite(r[col])]
            n = len(rs)
            if not vals:
                continue
            v = np.sort(np.maximum(np.array(vals), 1e-12))
            lo = min(lo, float(v[0]))
            y = np.arange(1, len(v) + 1) / n
            ok = sum(bool(r["success"]) for r in rs)
            ax.step(np.concatenate([[v[0]], v]), np.concatenate([[0.0], y]), where="post",
                    label=f"{label}: {ok}/{n} succeed")
        ax.axvline(tv, color="#e6194b", linewidth=1.8, label=f"tolerance {tv:g}")
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # no crowded labels
        ax.set_ylim(0.0, 1.02)
        ax.set_xlabel(title)
        ax.set_ylabel("fraction of the runs")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(_wrap(f"{meta['name']}: Monte Carlo, {len(rows)} runs; cumulative "
                       f"distribution of the final errors from the targets", 10.0, _HEAD_PT),
                 fontsize=_HEAD_PT)
    return _save_png(fig, dest, "the Monte Carlo figure")


def _median(rows, col) -> float:
    vals = sorted(r[col] for r in rows if r.get(col) is not None and math.isfinite(r[col]))
    if not vals:
        return math.nan
    m = len(vals) // 2
    return vals[m] if len(vals) % 2 else 0.5 * (vals[m - 1] + vals[m])


def write_report(out: str | Path) -> list[Path]:
    """(Re)write ``maps/<planner>.png``, ``summary.md`` (and the files of the sweep's
    post-processing step, :mod:`.post`: ``claims.md`` for the paper study) from the
    directory's results; returns the paths written."""
    out = Path(out)
    meta, rows = load_dir(out)
    written: list[Path] = []
    maps: dict[str, Path] = {}
    if meta.get("map") and rows:
        norms = _norms(rows)
        for p in _sorted_values(rows, "planner"):
            rs = [r for r in rows if r["planner"] == p]
            maps[p] = planner_map(meta, rs, p, out / "maps" / f"{p}.png", norms)
            written.append(maps[p])
    text = markdown(meta, rows, maps, out)
    if is_monte_carlo(meta) and rows:
        fig = mc_figure(meta, rows, out / "maps" / "montecarlo.png")
        written.append(fig)
        text += "\n" + mc_markdown(meta, rows, fig, out)
    if meta.get("claims") is not None and rows:
        step = run_step(meta["claims"], rows, out, str(out / "sweep.json"))
        written += step.written
        text += "\n" + step.line + "\n"
    write_text(out / "summary.md", text, "the sweep summary")
    written.append(out / "summary.md")
    return written


__all__ = ["is_monte_carlo", "load_dir", "map_figure", "markdown", "mc_figure", "mc_markdown",
           "planner_map", "wilson_interval", "write_report"]
