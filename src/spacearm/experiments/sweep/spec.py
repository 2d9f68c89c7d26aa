"""The sweep file: a base scenario and axes of inputs, expanded to the ordered list of runs.

Schema: ``docs/sweep.md``. Every problem raises :class:`~spacearm.errors.InputError` with one
line ``<file>: <where>: <what was expected>``; nothing is written.

Each run is a resolved scenario written as canonical TOML (tables in schema order, keys
sorted, numbers as floats, no comments) plus its mode (``kinematic`` = ``spacearm plan``,
``dynamic`` = ``spacearm simulate --dynamic``). Its key is the first 16 hex digits of
``sha256(mode + "\\n" + scenario_toml)``: equal inputs give equal keys, so runs are
deduplicated and results reproducible. Robot variants (mass factors) and URDF bases are
referenced as ``robots/<name>-<sha>.urdf``, relative to the sweep's output directory.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import json
import math
import tempfile
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from spacearm.config.ranges import RANGES
from spacearm.config.scenario import read_toml, value_kind
from spacearm.errors import InputError
from spacearm.experiments.sweep.post import check_name
from spacearm.telemetry.budget import MAX_SWEEP_RUNS, SWEEP_RUN_BYTES, check_bytes

#: Modes: how a run is simulated (``spacearm plan`` or ``spacearm simulate --dynamic``).
MODES: tuple[str, ...] = ("kinematic", "dynamic")
#: Top-level tables of a sweep file.
TABLES: tuple[str, ...] = ("sweep", "success", "axes", "stage", "monte_carlo")
_SWEEP_KEYS = ("name", "description", "base", "map", "facet", "sample", "seed", "claims")
_SUCCESS_KEYS = ("attitude_tol_deg", "ee_tol_mm", "allow_rate_limit")
#: Scalar axes: name -> (unit, kind, label for a person).
SCALAR_AXES: dict[str, tuple[str, str, str]] = {
    "scenario": ("", "str", "base scenario"),
    "planner": ("", "str", "planner"),
    "mode": ("", "str", "simulation"),
    "duration_s": ("s", "float", "duration T (s)"),
    "gain": ("1/s", "float", "feedback gain k_ee = k_att (1/s)"),
    "k_ee": ("1/s", "float", "end-effector gain k_ee (1/s)"),
    "k_att": ("1/s", "float", "attitude gain k_att (1/s)"),
    "link_mass_factor": ("", "float", "link masses and inertias (x shipped)"),
    "base_mass_factor": ("", "float", "base mass and inertia (x shipped)"),
    "replan_period_s": ("s", "float", "re-planning period (s; 0 = none)"),
}
#: Grouped axes (sub-tables of [axes]): name -> allowed keys.
GROUP_AXES: dict[str, tuple[str, ...]] = {
    "attitude": ("axis", "angle_deg"),
    "ee": ("direction", "distance_mm", "x_mm", "y_mm", "z_mm"),
    "q0": ("deg", "random", "seed"),
}
#: Columns of the grouped axes: column -> (kind, label).
GROUP_COLUMNS: dict[str, tuple[str, str]] = {
    "attitude_axis": ("str", "base rotation axis"),
    "attitude_angle_deg": ("float", "base attitude change (deg, rotation angle)"),
    "ee_direction": ("str", "end-effector direction"),
    "ee_distance_mm": ("float", "end-effector displacement (mm)"),
    "ee_x_mm": ("float", "end-effector displacement x (mm, world)"),
    "ee_y_mm": ("float", "end-effector displacement y (mm, world)"),
    "ee_z_mm": ("float", "end-effector displacement z (mm, world)"),
    "q0_index": ("int", "start pose (index)"),
    "q0_deg": ("str", "start pose q0 (deg)"),
}
#: The mass factors a sweep may apply (a millionth to a million times the base robot's):
#: beyond them the joint-space inertia is not computable in float64.
MASS_FACTOR_RANGE = (1e-6, 1e6)
#: A base rotation angle about an axis (deg): the scenario's attitude range.
ANGLE_RANGE_DEG = RANGES["task.base_attitude_deg"][:2]
_NAMED_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
_SCEN_TABLES = ("robot", "task", "planner", "simulation", "servo", "plant")
#: ``[monte_carlo]``: the keys of a scenario a draw may set, per table (value kind: "float",
#: "int" or "vec3"); ``[plant]`` keys need mode = "dynamic" (the kinematic run simulates the
#: model itself)
MC_KEYS: dict[str, dict[str, str]] = {
    "plant": {"seed": "int", "base_inertia_scale": "float", "arm_inertia_scale": "float",
              "com_offset_mm": "float", "attitude_noise_deg": "float",
              "rate_noise_deg_s": "float", "joint_noise_deg": "float",
              "torque_noise_Nm": "float"},
    "task": {"duration_s": "float", "ee_displacement_mm": "vec3",
             "base_attitude_deg": "vec3", "base_rate_deg_s": "vec3",
             "base_velocity_m_s": "vec3"},
}
_MC_TOP = ("runs", "seed", "plant", "task")
#: the column of a draw's index
MC_RUN = "mc_run"


@dataclass(frozen=True)
class Tolerances:
    """Success of a run: its verdict is ``met`` with these tolerances as the acceptance of
    its task (``task.attitude_tolerance_deg = attitude_tol_deg``, ``task.ee_tolerance_mm =
    ee_tol_mm``: the final distance from the targets, every limit held; docs/cli.md,
    "Outcomes") and (unless ``allow_rate_limit``) the joint-rate limit never engaged."""

    attitude_tol_deg: float = 0.1
    ee_tol_mm: float = 5.0
    allow_rate_limit: bool = False

    def text(self) -> str:
        rl = "" if self.allow_rate_limit else ", joint-rate limit never engaged"
        return (f"final attitude error <= {self.attitude_tol_deg:g} deg, final EE error <= "
                f"{self.ee_tol_mm:g} mm{rl}")

    def success(self, status: str, limited: int | None) -> bool:
        return status == "met" and (self.allow_rate_limit or not limited)


@dataclass(frozen=True)
class MonteCarlo:
    """``[monte_carlo]``: ``runs`` draws seeded by ``seed`` of the ``specs`` (table, key,
    kind, distribution); draw ``i`` uses the generator ``default_rng([seed, i])``, the keys in
    the file's order (so a draw is the same whatever ``runs``, ``--limit`` or the other axes),
    and, without a fixed ``plant.seed``, its own plant seed (the noise and CoM directions)."""

    runs: int
    seed: int
    specs: tuple[tuple[str, str, str, Any], ...]

    @property
    def plant_keys(self) -> bool:
        return any(t == "plant" for t, *_ in self.specs)

    def columns(self) -> list[str]:
        """The input columns of the draws: the index, each key (a vector: its components),
        and the plant seed drawn when no fixed one is given."""
        out = [MC_RUN]
        for table, key, kind, _ in self.specs:
            if kind == "vec3":
                out += [f"{table}.{key}.{c}" for c in "xyz"]
            else:
                out.append(f"{table}.{key}")
        if self.plant_keys and not any(t == "plant" and k == "seed" for t, k, *_ in self.specs):
            out.append("plant.seed")
        return out

    def draws(self) -> list[dict[str, Any]]:
        """One setting per draw: its columns and the scenario keys it sets (``_mc``)."""
        out = []
        for i in range(self.runs):
            rng = np.random.default_rng([self.seed, i])
            cols: dict[str, Any] = {MC_RUN: i}
            keys: dict[tuple[str, str], Any] = {}
            for table, key, kind, spec in self.specs:
                if kind == "vec3":
                    vals = [_draw(rng, d) for d in spec]
                    cols.update({f"{table}.{key}.{c}": x for c, x in zip("xyz", vals,
                                                                         strict=True)})
                    keys[(table, key)] = vals
                else:
                    x = _draw(rng, spec)
                    if kind == "int":
                        x = int(x)
                    cols[f"{table}.{key}"] = x
                    keys[(table, key)] = x
            if "plant.seed" in self.columns() and ("plant", "seed") not in keys:
                sd = int(np.random.SeedSequence([self.seed, i, 1]).generate_state(1)[0])
                cols["plant.seed"] = sd
                keys[("plant", "seed")] = sd
            out.append({**cols, "_mc": keys})
        return out


def _draw(rng: np.random.Generator, spec: tuple[str, Any]) -> float:
    form, p = spec
    if form == "value":
        return float(p)
    if form == "uniform":
        return float(round(float(rng.uniform(p[0], p[1])), 12))
    return float(round(float(rng.normal(p[0], p[1])), 12))


@dataclass(frozen=True)
class Column:
    """An input column of the results: name, kind (float, int, str) and a label with units."""

    name: str
    kind: str
    label: str


@dataclass(frozen=True)
class Run:
    """One run: position in the fixed order, key, inputs (column -> value) and what the worker
    needs (mode, scenario TOML, the robot files it names)."""

    index: int
    key: str
    stage: str
    mode: str
    planner: str
    robot: str
    inputs: dict[str, Any]
    scenario_toml: str
    robot_files: tuple[str, ...] = ()
    #: estimated wall time of the run (s; :func:`spacearm.telemetry.budget.run_seconds`)
    estimate_s: float = 0.0


@dataclass(frozen=True)
class SweepPlan:
    """A validated sweep: its runs in the fixed order (deduplicated, sampled)."""

    path: Path
    name: str
    description: str
    text: str
    columns: tuple[Column, ...]
    map_axes: tuple[str, str] | None
    tolerances: Tolerances
    runs: tuple[Run, ...]
    robot_texts: dict[str, str] = field(repr=False)
    claims: str | None = None
    duplicates: int = 0
    product_size: int = 0
    #: maps: one row of panels per value of this input column (optional)
    facet: str | None = None
    #: the combinations removed as duplicates: (key of the run they equal, their inputs)
    aliases: tuple[tuple[str, dict[str, Any]], ...] = ()

    def payload(self, run: Run, run_timeout_s: float | None = None) -> dict[str, Any]:
        """What a worker needs to run ``run`` (picklable, self-contained), with its timeout:
        ``run_timeout_s`` (``--run-timeout``), else derived from the run's estimated cost."""
        from spacearm.telemetry.budget import default_run_timeout

        if run_timeout_s is None:
            timeout = default_run_timeout(run.estimate_s)
            why = (f"the default: 10 x its estimated {run.estimate_s:.3g} s + 60 s; "
                   f"--run-timeout sets it")
        else:
            timeout, why = float(run_timeout_s), "--run-timeout"
        return {"key": run.key, "mode": run.mode, "scenario_toml": run.scenario_toml,
                "robots": {p: self.robot_texts[p] for p in run.robot_files},
                "timeout_s": timeout, "timeout_why": why}


# ------------------------------------------------------------------------------ reading


def load_sweep(path: str | Path) -> SweepPlan:
    """Read, validate and expand a sweep file (InputError with one line on any problem)."""
    p = Path(path)
    text, doc = read_toml(p, "sweep file")
    return _Reader(str(path), p.resolve().parent, text).read(doc)


def _fail(src: str, where: str, what: str) -> NoReturn:
    raise InputError(" ".join(f"{src}: {where}: {what}".split()))


def _hint(key: str, options) -> str:
    close = difflib.get_close_matches(key, list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class _Reader:
    def __init__(self, src: str, base_dir: Path, text: str) -> None:
        self.src, self.dir, self.text = src, base_dir, text

    def fail(self, where: str, what: str) -> NoReturn:
        _fail(self.src, where, what)

    def keys(self, where: str, tab: Any, allowed) -> dict[str, Any]:
        if not isinstance(tab, dict):
            self.fail(where, f"expected a table, got {value_kind(tab)}")
        for k in tab:
            if k not in allowed:
                self.fail(f"{where}.{k}" if where else k,
                          f"unknown key{_hint(k, allowed)} (expected one of: "
                          f"{', '.join(allowed)})")
        return tab

    def num(self, where: str, v: Any, unit: str = "") -> float:
        u = f" ({unit})" if unit else ""
        if not _is_num(v):
            self.fail(where, f"expected a number{u}, got {value_kind(v)}")
        x = float(v)
        if not math.isfinite(x):
            self.fail(where, f"expected a finite number{u}, got {v!r}")
        return x

    # -- the value of an axis: a list, a range or random samples -------------------------------
    def values(self, where: str, v: Any, unit: str = "", *, minimum: float | None = None,
               strict: bool = False, maximum: float | None = None) -> list[float]:
        if _is_num(v):
            vals = [self.num(where, v, unit)]
        elif isinstance(v, list):
            if not v:
                self.fail(where, "empty axis (give at least one value)")
            self.budget(where, len(v), "values")
            vals = [self.num(f"{where}[{i}]", x, unit) for i, x in enumerate(v)]
        elif isinstance(v, dict):
            vals = self.range(where, v, unit)
        else:
            self.fail(where, f"expected a number, a list, {{start, stop, num}}, "
                             f"{{start, stop, step}} or {{random, low, high, seed}} ({unit}), "
                             f"got {value_kind(v)}")
        u = f" {unit}" if unit else ""
        for x in vals:
            if minimum is not None and (x < minimum or (strict and x == minimum)):
                rel = ">" if strict else ">="
                self.fail(where, f"expected values {rel} {minimum:g}{u}, got {x:g}")
            if maximum is not None and x > maximum:
                self.fail(where, f"expected values <= {maximum:g}{u}, got {x:g}")
        return vals

    def budget(self, where: str, n: float, what: str, limit: int | None = None) -> int:
        """``n`` (values, draws, combinations) within the size budget, checked before they are
        made (:mod:`spacearm.telemetry.budget`)."""
        from spacearm.telemetry.budget import MAX_AXIS_VALUES, check_count

        try:
            return check_count(where, n, MAX_AXIS_VALUES if limit is None else limit, what)
        except InputError as exc:
            raise InputError(f"{self.src}: {exc}") from None

    def seed(self, where: str, v: Any) -> int:
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            self.fail(where, f"expected a whole number >= 0, got {value_kind(v)}")
        return v

    def range(self, where: str, v: dict[str, Any], unit: str) -> list[float]:
        forms = ("start", "stop", "num", "step", "random", "low", "high", "seed")
        self.keys(where, v, forms)
        if "random" in v:
            extra = set(v) - {"random", "low", "high", "seed"}
            if extra or "low" not in v or "high" not in v:
                self.fail(where, "random samples: expected {random = N, low, high, seed}")
            n = self.budget(f"{where}.random", self.count(f"{where}.random", v["random"]),
                            "random draws")
            lo, hi = self.num(f"{where}.low", v["low"], unit), self.num(f"{where}.high",
                                                                         v["high"], unit)
            if hi < lo:
                self.fail(f"{where}.high", f"expected high >= low = {lo:g}, got {hi:g}")
            seed = self.seed(f"{where}.seed", v.get("seed", 0))
            if not math.isfinite(hi - lo):
                self.fail(where, f"the span high - low = {hi:g} - {lo:g} is not a finite number")
            return [float(x) for x in np.random.default_rng(seed).uniform(lo, hi, n)]
        if "start" not in v or "stop" not in v or ("num" in v) == ("step" in v):
            self.fail(where, "a range is {start, stop, num} or {start, stop, step}")
        a, b = self.num(f"{where}.start", v["start"], unit), self.num(f"{where}.stop",
                                                                       v["stop"], unit)
        if b < a:
            self.fail(f"{where}.stop", f"expected stop >= start = {a:g}, got {b:g}")
        if not math.isfinite(b - a):
            self.fail(where, f"the span stop - start = {b:g} - {a:g} is not a finite number")
        if "num" in v:
            n = self.budget(f"{where}.num", self.count(f"{where}.num", v["num"]), "values")
            xs = np.linspace(a, b, n) if n > 1 else np.array([a])
        else:
            step = self.num(f"{where}.step", v["step"], unit)
            if step <= 0:
                self.fail(f"{where}.step", f"expected a step > 0, got {step:g}")
            k = self.budget(f"{where}.step", (b - a) / step + 1e-9 + 1, "values") - 1
            xs = a + step * np.arange(k + 1)
        return [float(round(x, 12)) for x in xs]

    def count(self, where: str, v: Any) -> int:
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            self.fail(where, f"expected a whole number >= 1, got {value_kind(v)}")
        return v

    def strings(self, where: str, v: Any, options: tuple[str, ...] | None = None) -> list[str]:
        items = [v] if isinstance(v, str) else v
        if not isinstance(items, list) or not all(isinstance(x, str) for x in items):
            self.fail(where, f"expected a string or a list of strings, got {value_kind(v)}")
        self.budget(where, len(items), "values")
        if not items:
            self.fail(where, "empty axis (give at least one value)")
        if options is not None:
            for x in items:
                if x not in options:
                    self.fail(where, f"unknown value {x!r}{_hint(x, options)} (expected one "
                                     f"of: {', '.join(options)})")
        return list(dict.fromkeys(items))

    def vectors(self, where: str, v: Any) -> list[tuple[str, tuple[float, float, float]]]:
        """Directions: "x", "y", "z" or [ax, ay, az] (normalised); one or a list of them."""
        items = v if isinstance(v, list) and (not v or not _is_num(v[0])) else [v]
        if not items:
            self.fail(where, "empty axis (give at least one direction)")
        self.budget(where, len(items), "directions")
        out = []
        for i, d in enumerate(items):
            w = f"{where}[{i}]"
            if isinstance(d, str):
                if d not in _NAMED_AXES:
                    self.fail(w, f"expected \"x\", \"y\", \"z\" or [ax, ay, az], got {d!r}")
                out.append((d, _NAMED_AXES[d]))
                continue
            if not isinstance(d, list) or len(d) != 3:
                self.fail(w, f"expected \"x\", \"y\", \"z\" or 3 numbers, got {value_kind(d)}")
            vec = np.array([self.num(f"{w}[{j}]", x) for j, x in enumerate(d)])
            norm = float(np.linalg.norm(vec))
            if norm == 0.0:
                self.fail(w, "expected a non-zero direction")
            u = tuple(float(x) for x in vec / norm)
            out.append(("[" + ", ".join(f"{x:g}" for x in d) + "]", u))
        return out

    # -- the file ------------------------------------------------------------------------------
    def read(self, doc: dict[str, Any]) -> SweepPlan:
        self.keys("", doc, TABLES)
        sw = self.keys("sweep", doc.get("sweep", {}), _SWEEP_KEYS)
        name = sw.get("name", Path(self.src).stem)
        if not isinstance(name, str) or not name.strip():
            self.fail("sweep.name", f"expected a non-empty string, got {value_kind(name)}")
        desc = sw.get("description", "")
        if not isinstance(desc, str):
            self.fail("sweep.description", f"expected a string, got {value_kind(desc)}")
        claims = sw.get("claims")
        if claims is not None and (why := check_name(claims)):
            self.fail("sweep.claims", f"{why}, got {value_kind(claims)}")
        tol = self.tolerances(doc.get("success", {}))
        common = self.keys("axes", doc.get("axes", {}), (*SCALAR_AXES, *GROUP_AXES))
        stages_raw = doc.get("stage", [{}])
        if not isinstance(stages_raw, list) or not stages_raw:
            self.fail("stage", "expected one or more [[stage]] tables")
        bases = {}
        if "base" in sw:
            b = sw["base"]
            if not isinstance(b, str) or not b.strip():
                self.fail("sweep.base", f"expected a scenario file path, got {value_kind(b)}")
            bases["base"] = b
        stages: list[tuple[str, dict[str, Any]]] = []
        for i, st in enumerate(stages_raw):
            where = f"stage[{i}]"
            st = self.keys(where, st, ("name", *SCALAR_AXES, *GROUP_AXES))
            sname = st.get("name", str(i + 1) if len(stages_raw) > 1 else "")
            if not isinstance(sname, str):
                self.fail(f"{where}.name", f"expected a string, got {value_kind(sname)}")
            axes = dict(common)
            axes.update({k: v for k, v in st.items() if k != "name"})
            stages.append((sname, axes))
        mc = None
        if "monte_carlo" in doc:
            mc = self.monte_carlo(doc["monte_carlo"])
            for _, axes in stages:
                modes = axes.get("mode", ["kinematic"])
                modes = [modes] if isinstance(modes, str) else modes
                if mc.plant_keys and "kinematic" in modes:
                    self.fail("monte_carlo.plant", "[plant] dispersions act on the dynamic "
                                                   "runs: set axes.mode = [\"dynamic\"] (the "
                                                   "kinematic run simulates the model itself)")
                axes["monte_carlo"] = mc
        return _Expander(self, name, desc, tol, claims, bases, stages, sw).expand()

    # -- [monte_carlo] -------------------------------------------------------------------------
    def monte_carlo(self, tab: Any) -> MonteCarlo:
        """``[monte_carlo]``: ``runs`` draws seeded by ``seed`` of the ``[plant]`` and
        ``[task]`` keys given, each a value or a distribution (docs/sweep.md)."""
        self.keys("monte_carlo", tab, _MC_TOP)
        if "runs" not in tab:
            self.fail("monte_carlo.runs", "missing (expected runs = N, the number of draws)")
        runs = self.budget("monte_carlo.runs", self.count("monte_carlo.runs", tab["runs"]),
                           "Monte Carlo runs")
        seed = self.seed("monte_carlo.seed", tab.get("seed", 0))
        specs: list[tuple[str, str, str, Any]] = []  # (table, key, kind, spec)
        for table in ("plant", "task"):
            sub = tab.get(table)
            if sub is None:
                continue
            sub = self.keys(f"monte_carlo.{table}", sub, tuple(MC_KEYS[table]))
            for key, v in sub.items():
                where = f"monte_carlo.{table}.{key}"
                kind = MC_KEYS[table][key]
                specs.append((table, key, kind, self.dispersion(where, v, kind,
                                                                f"{table}.{key}")))
        if not specs:
            self.fail("monte_carlo", "expected [monte_carlo.plant] or [monte_carlo.task] keys "
                                     "to draw")
        return MonteCarlo(runs, seed, tuple(specs))

    def dispersion(self, where: str, v: Any, kind: str, key: str) -> Any:
        """A value or a distribution of ``kind`` (per component for a vector: a list of 3,
        or one distribution for every component)."""
        if kind == "vec3":
            if isinstance(v, list):
                if len(v) != 3:
                    self.fail(where, f"expected 3 values or distributions, got {len(v)}")
                return [self.distribution(f"{where}[{i}]", x, key) for i, x in enumerate(v)]
            d = self.distribution(where, v, key)
            return [d, d, d]
        if kind == "int":
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                self.fail(where, f"expected a whole number >= 0 (a fixed seed; without it each "
                                 f"draw has its own), got {value_kind(v)}")
            return ("value", float(v))
        return self.distribution(where, v, key)

    def distribution(self, where: str, v: Any, key: str) -> tuple[str, Any]:
        """``("value", x)``, ``("uniform", (a, b))`` or ``("normal", (mean, sigma))``, checked
        against the key's physical range (the bounds, the mean)."""
        r = RANGES.get(key)

        def in_range(w: str, x: float) -> None:
            if r is not None and not r[0] <= x <= r[1]:
                self.fail(w, f"{x:g} is outside the physical range of {key} [{r[0]:g}, "
                             f"{r[1]:g}] {r[2]}")

        if _is_num(v):
            x = self.num(where, v)
            in_range(where, x)
            return ("value", x)
        if isinstance(v, dict) and len(v) == 1 and set(v) <= {"uniform", "normal"}:
            (form, pair), = v.items()
            w = f"{where}.{form}"
            if not isinstance(pair, list) or len(pair) != 2:
                what = "low, high" if form == "uniform" else "mean, sigma"
                self.fail(w, f"expected [{what}], got {value_kind(pair)}")
            a, b = self.num(f"{w}[0]", pair[0]), self.num(f"{w}[1]", pair[1])
            if form == "uniform":
                if b < a:
                    self.fail(w, f"expected high >= low = {a:g}, got {b:g}")
                in_range(f"{w}[0]", a)
                in_range(f"{w}[1]", b)
            else:
                if b < 0:
                    self.fail(w, f"expected sigma >= 0, got {b:g}")
                in_range(f"{w}[0]", a)
            if not math.isfinite(b - a) or not math.isfinite(a + b):
                self.fail(w, "the distribution's span is not a finite number")
            return (form, (a, b))
        self.fail(where, f"expected a number, {{uniform = [low, high]}} or {{normal = [mean, "
                         f"sigma]}}, got {value_kind(v)}")

    def tolerances(self, tab: Any) -> Tolerances:
        self.keys("success", tab, _SUCCESS_KEYS)
        d = Tolerances()
        att = self.num("success.attitude_tol_deg", tab.get("attitude_tol_deg",
                                                          d.attitude_tol_deg), "deg")
        ee = self.num("success.ee_tol_mm", tab.get("ee_tol_mm", d.ee_tol_mm), "mm")
        for k, x in (("attitude_tol_deg", att), ("ee_tol_mm", ee)):
            if x < 0:
                self.fail(f"success.{k}", f"expected a tolerance >= 0, got {x:g}")
        arl = tab.get("allow_rate_limit", False)
        if not isinstance(arl, bool):
            self.fail("success.allow_rate_limit", f"expected true or false, got {value_kind(arl)}")
        return Tolerances(att, ee, arl)


# ------------------------------------------------------------------------------ expansion

#: One setting of one axis: column values (public) and private keys (leading "_").
Setting = dict[str, Any]


class _Base:
    """A base scenario: its TOML dict, its directory, and its robot (loaded once)."""

    def __init__(self, reader: _Reader, where: str, path: str) -> None:
        from spacearm.config.scenario import load_scenario

        p = Path(path).expanduser()
        if not p.is_absolute():
            p = reader.dir / p
        if not p.is_file():
            reader.fail(where, f"scenario file not found: {p}")
        self.path = p.resolve()
        self.stem = p.stem
        scen = load_scenario(self.path)  # InputError names the scenario file and key
        self.raw = copy.deepcopy(scen.raw)
        self.spec = scen.robot
        self.robot = scen.build_robot()
        rob = self.raw.get("robot", {})
        self.robot_name = rob.get("builtin") or Path(str(rob.get("urdf"))).stem
        self.urdf_text = self.robot.urdf_text
        self.n = self.robot.n


class _Expander:
    def __init__(self, reader: _Reader, name: str, desc: str, tol: Tolerances,
                 claims: str | None, bases: dict[str, str],
                 stages: list[tuple[str, dict[str, Any]]], sw: dict[str, Any]) -> None:
        self.r, self.name, self.desc, self.tol, self.claims = reader, name, desc, tol, claims
        self.stages, self.sw = stages, sw
        self._bases: dict[str, _Base] = {}
        self.default_base = bases.get("base")
        if self.default_base is None and not any("scenario" in ax for _, ax in stages):
            reader.fail("sweep.base", "missing (expected base = \"scenario.toml\" or an "
                                      "axes.scenario axis)")
        self.robot_texts: dict[str, str] = {}

    def base(self, where: str, path: str) -> _Base:
        key = str(path)
        if key not in self._bases:
            self._bases[key] = _Base(self.r, where, path)
        return self._bases[key]

    # -- axes -> settings --------------------------------------------------------------------
    def settings(self, stage: str, axis: str, v: Any) -> list[Setting]:
        r = self.r
        w = f"{stage}{axis}"
        if axis == "monte_carlo":
            return v.draws()
        if axis == "scenario":
            paths = r.strings(w, v)
            return [{"scenario": self.base(w, p).stem, "_base": p} for p in paths]
        if axis == "planner":
            names = _planner_names()
            items = names if v == "all" else r.strings(w, v, names)
            return [{"planner": a} for a in items]
        if axis == "mode":
            return [{"mode": m} for m in r.strings(w, v, MODES)]
        if axis in ("duration_s",):
            return [{axis: x} for x in r.values(w, v, "s", minimum=0.0, strict=True)]
        if axis in ("gain", "k_ee", "k_att"):
            return [{axis: x} for x in r.values(w, v, "1/s", minimum=0.0)]
        if axis == "replan_period_s":
            return [{axis: x} for x in r.values(w, v, "s", minimum=0.0)]
        if axis in ("link_mass_factor", "base_mass_factor"):
            lo, hi = MASS_FACTOR_RANGE
            return [{axis: x} for x in r.values(w, v, "", minimum=lo, maximum=hi)]
        if axis == "attitude":
            tab = r.keys(w, v, GROUP_AXES["attitude"])
            if "axis" not in tab or "angle_deg" not in tab:
                r.fail(w, "expected axis = [...] and angle_deg = ... (both)")
            dirs = r.vectors(f"{w}.axis", tab["axis"])
            lo, hi = ANGLE_RANGE_DEG
            angles = r.values(f"{w}.angle_deg", tab["angle_deg"], "deg", minimum=lo, maximum=hi)
            r.budget(w, len(dirs) * len(angles), "combinations of axis and angle")
            return [{"attitude_axis": name, "attitude_angle_deg": a, "_att_axis": u}
                    for (name, u), a in itertools.product(dirs, angles)]
        if axis == "ee":
            tab = r.keys(w, v, GROUP_AXES["ee"])
            polar = "direction" in tab or "distance_mm" in tab
            grid = [c for c in ("x_mm", "y_mm", "z_mm") if c in tab]
            if polar and grid:
                r.fail(w, "give either direction and distance_mm or x_mm/y_mm/z_mm, not both")
            if polar:
                if "direction" not in tab or "distance_mm" not in tab:
                    r.fail(w, "expected direction = [...] and distance_mm = ... (both)")
                dirs = r.vectors(f"{w}.direction", tab["direction"])
                dist = r.values(f"{w}.distance_mm", tab["distance_mm"], "mm", minimum=0.0)
                r.budget(w, len(dirs) * len(dist), "combinations of direction and distance")
                return [{"ee_direction": name, "ee_distance_mm": d, "_ee_dir": u}
                        for (name, u), d in itertools.product(dirs, dist)]
            if not grid:
                r.fail(w, "expected direction and distance_mm, or x_mm/y_mm/z_mm")
            comps = [r.values(f"{w}.{c}", tab[c], "mm") for c in grid]
            r.budget(w, math.prod(len(c) for c in comps), "grid points")
            return [{f"ee_{c}": x for c, x in zip(grid, xs, strict=True)}
                    for xs in itertools.product(*comps)]
        if axis == "q0":
            tab = r.keys(w, v, GROUP_AXES["q0"])
            if ("deg" in tab) == ("random" in tab):
                r.fail(w, "expected deg = [[...], ...] or random = N (with seed)")
            base = self.base(w, self.first_base())
            if "deg" in tab:
                poses = tab["deg"]
                if not isinstance(poses, list) or not poses:
                    r.fail(f"{w}.deg", "expected a non-empty list of joint-angle lists (deg)")
                if _is_num(poses[0]):
                    poses = [poses]
                r.budget(f"{w}.deg", len(poses), "poses")
                out = []
                for i, q in enumerate(poses):
                    if not isinstance(q, list) or len(q) != base.n:
                        r.fail(f"{w}.deg[{i}]", f"expected {base.n} joint angles (deg), "
                                                f"got {value_kind(q)}")
                    out.append([r.num(f"{w}.deg[{i}][{j}]", x, "deg") for j, x in enumerate(q)])
            else:
                seed = r.seed(f"{w}.seed", tab.get("seed", 0))
                n = r.budget(f"{w}.random", r.count(f"{w}.random", tab["random"]),
                             "random poses")
                lo = np.array([x if math.isfinite(x) else -math.pi
                               for x in base.robot.lower_limits])
                hi = np.array([x if math.isfinite(x) else math.pi
                               for x in base.robot.upper_limits])
                rng = np.random.default_rng(seed)
                out = [[float(round(math.degrees(x), 9)) for x in rng.uniform(lo, hi)]
                       for _ in range(n)]
            return [{"q0_index": i, "q0_deg": "[" + ", ".join(f"{x:g}" for x in q) + "]",
                     "_q0": q} for i, q in enumerate(out)]
        raise AssertionError(axis)  # pragma: no cover (keys() checked the names)

    def first_base(self) -> str:
        if self.default_base is not None:
            return self.default_base
        for _, axes in self.stages:
            if "scenario" in axes:
                v = axes["scenario"]
                return v if isinstance(v, str) else v[0]
        raise AssertionError  # pragma: no cover

    # -- the runs ------------------------------------------------------------------------------
    def expand(self) -> SweepPlan:
        r = self.r
        columns: list[str] | None = None
        combos: list[tuple[str, Setting]] = []
        for i, (sname, axes) in enumerate(self.stages):
            prefix = f"stage[{i}]." if len(self.stages) > 1 or sname else "axes."
            per_axis = [self.settings(prefix, a, v) for a, v in axes.items()]
            total = r.budget(f"stage[{i}]" if len(self.stages) > 1 else "axes",
                             len(combos) + math.prod(len(x) for x in per_axis),
                             "combinations of the axes" + (" (all stages so far)" if i else ""),
                             MAX_SWEEP_RUNS)
            check_bytes(total * SWEEP_RUN_BYTES, f"{r.src}: the sweep's {total} runs")
            cols = [c for s in per_axis for c in s[0] if not c.startswith("_")]
            if columns is None:
                columns = cols
            elif sorted(cols) != sorted(columns):
                miss = sorted(set(columns) ^ set(cols))
                r.fail(f"stage[{i}]", f"every stage must set the same axes; this one differs "
                                      f"in {', '.join(miss)} (give a one-value list)")
            for combo in itertools.product(*per_axis):
                merged: Setting = {}
                for s in combo:
                    merged.update(s)
                combos.append((sname, merged))
        assert columns is not None
        product_size = len(combos)
        runs: list[Run] = []
        seen: set[str] = set()
        aliases: list[tuple[str, dict[str, Any]]] = []
        tmp = Path(tempfile.mkdtemp(prefix="spacearm-sweep-check-"))
        try:
            for sname, setting in combos:
                run = self.resolve(len(runs), sname, setting, columns, tmp)
                if run.key in seen:
                    aliases.append((run.key, run.inputs))
                    continue
                seen.add(run.key)
                runs.append(run)
        finally:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
        dup = product_size - len(runs)
        if "sample" in self.sw:
            n = r.count("sweep.sample", self.sw["sample"])
            seed = r.seed("sweep.seed", self.sw.get("seed", 0))
            if n < len(runs):
                pick = sorted(np.random.default_rng(seed).choice(len(runs), n, replace=False))
                runs = [runs[int(k)] for k in pick]
        elif "seed" in self.sw:
            r.fail("sweep.seed", "a seed needs sweep.sample = N (random subset of the runs)")
        runs = [replace(x, index=i) for i, x in enumerate(runs)]
        cols = tuple(Column(c, *self.column_meta(c)) for c in columns)
        map_axes = self.map_axes(cols)
        facet = self.sw.get("facet")
        if facet is not None and (facet not in columns or facet == "planner"
                                  or (map_axes and facet in map_axes)):
            r.fail("sweep.facet", f"expected an axis column other than planner and the map "
                                  f"axes (columns: {', '.join(columns)}), got {value_kind(facet)}")
        keep = {x.key for x in runs}
        aliases = [(k, inp) for k, inp in aliases if k in keep]
        return SweepPlan(path=Path(r.src), name=self.name, description=self.desc,
                         text=r.text, columns=cols, map_axes=map_axes, tolerances=self.tol,
                         runs=tuple(runs), robot_texts=self.robot_texts, claims=self.claims,
                         duplicates=dup, product_size=product_size, facet=facet,
                         aliases=tuple(aliases))

    def column_meta(self, c: str) -> tuple[str, str]:
        if c in SCALAR_AXES:
            return SCALAR_AXES[c][1], SCALAR_AXES[c][2]
        if c == MC_RUN:
            return "int", "Monte Carlo draw (index)"
        if c == "plant.seed":
            return "int", "plant.seed (the draw's noise and CoM directions)"
        if c.startswith(("plant.", "task.")):
            return "float", f"{c} (drawn)"
        return GROUP_COLUMNS[c]

    def map_axes(self, cols: tuple[Column, ...]) -> tuple[str, str] | None:
        names = [c.name for c in cols]
        if "map" not in self.sw:
            cand = [c for c in names if c not in ("planner", "mode", "scenario", "q0_deg")
                    and not is_mc_column(c)]
            return (cand[0], cand[1]) if len(cand) >= 2 else None
        m = self.sw["map"]
        if (not isinstance(m, list) or len(m) != 2 or not all(isinstance(x, str) for x in m)
                or m[0] == m[1]):
            self.r.fail("sweep.map", f"expected two different axis columns [x, y], "
                                     f"got {value_kind(m)}")
        for x in m:
            if x == "planner":
                self.r.fail("sweep.map", "planner cannot be a map axis (one map per planner)")
            if x not in names:
                self.r.fail("sweep.map", f"{x!r} is not an axis column of this sweep "
                                         f"(columns: {', '.join(names)})")
        return (m[0], m[1])

    def resolve(self, index: int, stage: str, s: Setting, columns: list[str],
                tmp: Path) -> Run:
        """The run of one combination of settings: its scenario TOML and key."""
        base = self.base("sweep.base", s.get("_base", self.default_base))
        doc = copy.deepcopy(base.raw)
        task = doc.setdefault("task", {})
        plan = doc.setdefault("planner", {})
        rob = doc.setdefault("robot", {})
        # the sweep's [success] tolerances are its runs' acceptance (the runs' own verdict,
        # spacearm.runners.outcome, decides "met")
        task["attitude_tolerance_deg"] = self.tol.attitude_tol_deg
        task["ee_tolerance_mm"] = self.tol.ee_tol_mm
        if "planner" in s:
            plan["algorithm"] = s["planner"]
        if "duration_s" in s:
            t0 = float(task.get("duration_s", 10.0))
            ramp0 = float(task.get("ramp_s", 2.0))
            task["duration_s"] = s["duration_s"]
            task["ramp_s"] = float(round(ramp0 * s["duration_s"] / t0, 12))
        if "gain" in s:
            plan["k_ee"] = plan["k_att"] = s["gain"]
        if "replan_period_s" in s:
            plan["replan_period_s"] = s["replan_period_s"]
        for k in ("k_ee", "k_att"):
            if k in s:
                plan[k] = s[k]
        if "_att_axis" in s:
            from spacearm.maths.attitude import euler_zyx_from_quat, quat_exp

            rv = np.radians(s["attitude_angle_deg"]) * np.asarray(s["_att_axis"])
            rpy = euler_zyx_from_quat(quat_exp(rv))
            task["base_attitude_deg"] = [float(round(math.degrees(a), 12)) for a in rpy]
            task.pop("reactionless", None)
        if "_ee_dir" in s:
            task["ee_displacement_mm"] = [float(round(s["ee_distance_mm"] * u, 12))
                                          for u in s["_ee_dir"]]
        for i, c in enumerate(("x_mm", "y_mm", "z_mm")):
            if f"ee_{c}" in s:
                disp = list(task.get("ee_displacement_mm", [0.0, 0.0, 0.0]))
                disp[i] = s[f"ee_{c}"]
                task["ee_displacement_mm"] = disp
        if "_q0" in s:
            rob["q0_deg"] = list(s["_q0"])
        for (table, key), value in s.get("_mc", {}).items():  # a Monte Carlo draw
            doc.setdefault(table, {})[key] = value
        lf = s.get("link_mass_factor", 1.0)
        bf = s.get("base_mass_factor", 1.0)
        files: tuple[str, ...] = ()
        robot_label = base.robot_name
        if lf != 1.0 or bf != 1.0 or "urdf" in rob:
            text = base.urdf_text
            if lf != 1.0 or bf != 1.0:
                text = variant_urdf_text(text, base.spec.base_link, lf, bf, base.robot_name)
                robot_label = f"{base.robot_name} m{lf:g}x-b{bf:g}x"
            sha = hashlib.sha256(text.encode()).hexdigest()[:12]
            tag = f"-m{lf:g}x-b{bf:g}x" if (lf != 1.0 or bf != 1.0) else ""
            rel = f"robots/{base.robot_name}{tag}-{sha}.urdf"
            self.robot_texts[rel] = text
            rob.pop("builtin", None)
            rob["urdf"] = rel
            if "ee_link" not in rob:  # the base's resolved links: the variant is the same arm
                rob["ee_link"] = base.spec.ee_link
            if "base_link" not in rob:
                rob["base_link"] = base.spec.base_link
            files = (rel,)
        toml = scenario_toml(doc)
        mode = s.get("mode", "kinematic")
        key = run_key(mode, toml)
        # validate the resolved scenario as `spacearm plan` would read it
        for rel in files:
            f = tmp / rel
            if not f.exists():
                f.parent.mkdir(parents=True, exist_ok=True)
                f.write_text(self.robot_texts[rel], encoding="utf-8")
        desc = ", ".join(f"{c}={s[c]}" for c in columns if c in s)
        try:
            from spacearm.config.scenario import parse_scenario

            scen = parse_scenario(tomllib.loads(toml), f"run {index} ({desc})", tmp)
        except InputError as exc:
            self.r.fail(f"run {index} ({desc})", str(exc).split(": ", 1)[-1])
        inputs = {c: s.get(c) for c in columns}
        planner = plan.get("algorithm", "")
        from spacearm.telemetry.budget import run_seconds

        return Run(index, key, stage, mode, planner, robot_label, inputs, toml, files,
                   estimate_s=run_seconds(scen, mode))


def _planner_names() -> tuple[str, ...]:
    """Every planner the registry knows (new planners join ``planner = "all"`` sweeps)."""
    from spacearm.planners.registry import ALGORITHMS

    return ALGORITHMS


# ------------------------------------------------------------------------------ scenarios


def run_key(mode: str, scenario_toml: str) -> str:
    """The run's key: 16 hex digits of sha256(mode + "\\n" + scenario_toml)."""
    return hashlib.sha256(f"{mode}\n{scenario_toml}".encode()).hexdigest()[:16]


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if _is_num(v):
        return repr(float(v) + 0.0)  # + 0.0: -0.0 and 0.0 are one value
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (plant.links), keys sorted
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(v[k])}"
                               for k in sorted(v)) + "}"
    raise TypeError(f"cannot write {v!r} as TOML")


def is_mc_column(name: str) -> bool:
    """An input column of a Monte Carlo draw (:class:`MonteCarlo`)."""
    return name == MC_RUN or name.startswith(("plant.", "task."))


def scenario_toml(doc: dict[str, dict[str, Any]]) -> str:
    """Canonical TOML of a scenario dict: tables in schema order, keys sorted, floats."""
    lines: list[str] = []
    for table in _SCEN_TABLES:
        if table not in doc:
            continue
        if lines:
            lines.append("")
        lines.append(f"[{table}]")
        lines += [f"{k} = {_toml_value(doc[table][k])}" for k in sorted(doc[table])]
    return "\n".join(lines) + "\n"


def variant_urdf_text(text: str, base_link: str, link_factor: float, base_factor: float,
                      label: str = "robot") -> str:
    """A URDF with every arm link's mass and inertia x ``link_factor`` and the base link's
    x ``base_factor`` (:func:`spacearm.model.variant.urdf_variant`). Geometry (joints, axes,
    CoM positions) is untouched."""
    from spacearm.model.variant import urdf_links, urdf_variant

    scales = {name: (base_factor if name == base_link else link_factor)
              for name in urdf_links(text)}
    return urdf_variant(text, scales, comment=(
        f"spacearm sweep variant of {label}: link masses and inertias x {link_factor:g}, "
        f"base ({base_link}) mass and inertia x {base_factor:g}; geometry unchanged"))


__all__ = ["MC_KEYS", "MC_RUN", "MODES", "Column", "MonteCarlo", "Run", "SweepPlan",
           "Tolerances", "is_mc_column", "load_sweep", "run_key", "scenario_toml",
           "variant_urdf_text"]
