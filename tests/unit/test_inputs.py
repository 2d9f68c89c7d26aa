"""The declaration of every input (spacearm/inputs.py) is the one source: docs/scenario.md's
tables print its units and defaults, the code's defaults and ranges are its own, and the bus
carries its tunables in its order."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
from helpers import scenario_doc

from spacearm import inputs
from spacearm.config import scenario as S
from spacearm.config.ranges import RANGES
from spacearm.errors import InputError
from spacearm.inputs import INPUTS, LIVE_TABLE, TUNABLES, lookup

ROOT = Path(__file__).resolve().parents[2]
DOC = scenario_doc.DOC


def documented_rows() -> list[tuple[str, str, str, str]]:
    """(``table.key``, type, unit, default) of every row of docs/scenario.md's key tables."""
    return [(f"{t}.{k}", ty, unit, d) for t, k, ty, unit, d in scenario_doc.documented_rows()]


ROWS = [r for r in documented_rows() if r[0] in RANGES]


def unit_agrees(doc: str, unit: str) -> bool:
    """A documented unit cell names the declared unit: equal, ``-`` for none, or the unit
    followed by a parenthesis (``- (times s_max(J_M), m)``)."""
    want = unit or "-"
    return doc == want or doc.startswith(want + " (")


def plain_number(cell: str) -> list[float] | None:
    """The number(s) of a default cell (``1e-3``, ``[0, 0, 0]``), None for prose."""
    cell = cell.strip().strip("`")
    try:
        return [float(cell)]
    except ValueError:
        pass
    m = re.fullmatch(r"\[([^\]]*)\]", cell)
    if m:
        try:
            return [float(x) for x in m.group(1).split(",")]
        except ValueError:
            return None
    return None


def test_rows_found():
    assert len(ROWS) >= 50, len(ROWS)
    assert {k.split(".")[0] for k, *_ in ROWS} >= {"robot", "task", "planner", "simulation",
                                                  "servo", "plant"}


@pytest.mark.parametrize("key,ty,unit,default", ROWS, ids=[r[0] for r in ROWS])
def test_documented_row_is_the_declaration(key, ty, unit, default):
    d = lookup(key)
    assert unit_agrees(unit, d.unit), \
        f"docs/scenario.md: {key} unit {unit!r}, declared {d.unit or '-'!r} (spacearm/inputs.py)"
    shown = plain_number(default)
    if d.default is None:
        assert shown is None, f"docs/scenario.md: {key} default {default!r}, declared derived " \
                              f"({d.derived})"
    else:
        assert shown is not None and all(x == d.default for x in shown), \
            f"docs/scenario.md: {key} default {default!r}, declared {d.default:g}"
    if d.positive:  # the type column says "> 0" (or "0 < ... ")
        assert "> 0" in ty or "0 <" in ty, f"docs/scenario.md: {key} type {ty!r}, declared > 0"


def test_every_file_input_is_documented_with_its_table():
    documented = {k for k, *_ in documented_rows()}
    missing = [i.key for i in INPUTS if not i.key.startswith(LIVE_TABLE + ".")
               and i.key not in documented and not i.key.startswith("plant.links.")]
    assert not missing, f"declared but not in docs/scenario.md's tables: {missing}"


def test_every_declared_default_lies_in_its_range():
    for i in INPUTS:
        assert i.lo <= i.hi, i.key
        if i.default is not None:
            assert i.contains(i.default), (i.key, i.default)
        else:
            assert i.derived, f"{i.key}: no default and no word on how it is found"


def test_the_code_defaults_are_the_declared_ones(tmp_path):
    from spacearm.planners.base import PlannerParams
    from spacearm.planners.optimal.solve import OptimalOptions
    from spacearm.plant.perturbation import PlantSpec

    pp = PlannerParams()
    for f in dataclasses.fields(PlannerParams):
        key = f"planner.{f.name}"
        if key in RANGES and lookup(key).default is not None:
            assert getattr(pp, f.name) == lookup(key).default, key
    opt = OptimalOptions()
    assert opt.max_iterations == lookup("planner.max_iterations").default
    assert opt.max_rounds == lookup("planner.max_rounds").default
    assert opt.time_limit_s == lookup("planner.time_limit_s").default
    assert opt.joint_limit_margin_rad == math.radians(lookup("planner.joint_limit_margin_deg")
                                                      .default)
    ps = PlantSpec()
    for f in dataclasses.fields(PlantSpec):
        if f"plant.{f.name}" in RANGES:
            assert getattr(ps, f.name) == lookup(f"plant.{f.name}").default, f.name
    # a minimal file resolves to the declared defaults (in the file's units), and the specs'
    # own defaults (a PlannerSpec built in code) are what a file without the key resolves to
    p = tmp_path / "minimal.toml"
    p.write_text('[robot]\nbuiltin = "zhou2017"\n[task]\nee_displacement_mm = [10.0, 0, 0]\n'
                 'base_attitude_deg = [1.0, 0, 0]\n[planner]\nalgorithm = "optimal"\n'
                 '[simulation]\n[servo]\n[plant]\n')
    scen = S.load_scenario(p)
    checked = 0
    for i in INPUTS:
        table, _, name = i.key.partition(".")
        spec = getattr(scen, table, None)
        if spec is None or i.default is None or not hasattr(spec, name):
            continue
        got = getattr(spec, name)
        got = got if isinstance(got, tuple) else (got,)
        assert all(g == i.default for g in got), (i.key, got, i.default)
        checked += 1
    assert checked >= 30, checked
    fields = {f.name: f.default for f in dataclasses.fields(S.PlannerSpec)}
    assert fields["attitude_tolerance_rad"] == scen.planner.attitude_tolerance_rad
    assert fields["ee_tolerance_m"] == scen.planner.ee_tolerance_m
    assert fields["dt_s"] == scen.planner.dt_s
    assert opt.attitude_tolerance_rad == scen.planner.attitude_tolerance_rad
    assert opt.ee_tolerance_m == scen.planner.ee_tolerance_m
    task = {f.name: f.default for f in dataclasses.fields(S.TaskSpec)}
    assert task["attitude_tolerance_rad"] == scen.task.attitude_tolerance_rad
    assert task["ee_tolerance_m"] == scen.task.ee_tolerance_m


def test_the_bus_carries_the_declared_tunables():
    from spacearm.telemetry.bus import PARAM_MIN_EXCLUSIVE, PARAM_NAMES, PARAM_SPECS, TARGET_PARAMS

    assert PARAM_NAMES == tuple(t.name for t in TUNABLES)
    assert TARGET_PARAMS == tuple(t.name for t in TUNABLES if t.key.startswith("task."))
    for t in TUNABLES:
        lo, hi, _, doc = PARAM_SPECS[t.name]
        assert (lo, hi, doc) == (t.input.lo, t.input.hi, t.doc)
        assert (t.name in PARAM_MIN_EXCLUSIVE) == t.input.positive
    # docs/rt.md lists the params block's slots in the bus's order
    rt = (ROOT / "docs" / "rt.md").read_text()
    line = next(ln for ln in rt.splitlines() if ln.startswith("| params |"))
    assert re.findall(r"\b(?:" + "|".join(PARAM_NAMES) + r")\b", line) == list(PARAM_NAMES)


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.stem)
def test_the_runs_start_the_bus_inside_its_ranges(path):
    """A run's start values are values the monitor accepts (one range for both)."""
    from spacearm.runners.tasks import default_params
    from spacearm.telemetry.bus import PARAM_NAMES

    scen = S.load_scenario(path)
    vals = default_params(scen)
    assert tuple(vals) == PARAM_NAMES
    for t in TUNABLES:
        assert t.input.contains(vals[t.name]), (t.name, vals[t.name])


def test_fractions_are_the_parsers():
    assert S.PLAN_ATTITUDE_FRACTION == inputs.PLAN_ATTITUDE_FRACTION
    assert S.PLAN_EE_FRACTION == inputs.PLAN_EE_FRACTION


POSITIVE = [i.key for i in INPUTS if i.positive and not i.key.startswith(LIVE_TABLE + ".")]


@pytest.mark.parametrize("key", POSITIVE)
def test_the_parser_refuses_zero_where_declared_positive(tmp_path, key):
    """``positive`` in the declaration is what the parser enforces: 0 stops with one line."""
    table, _, name = key.partition(".")
    doc = {"robot": {"builtin": '"zhou2017"'},
           "task": {"ee_displacement_mm": "[10.0, 0, 0]", "base_attitude_deg": "[1.0, 0, 0]"},
           "planner": {"algorithm": '"optimal"'}}
    doc.setdefault(table, {})[name] = "0.0"
    text = "".join(f"[{t}]\n" + "".join(f"{k} = {v}\n" for k, v in kv.items())
                   for t, kv in doc.items())
    p = tmp_path / "zero.toml"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        S.load_scenario(p)
    msg = str(e.value)
    assert "\n" not in msg and f"{key}:" in msg, msg


# ------------------------------------------------------------- the inputs that are not numbers
TEXT_ROWS = scenario_doc.every_row()
#: the docs' type cell of each kind of text input
TYPE_WORD = {"choice": "string", "string": "string", "boolean": "boolean",
             "names": "array of link names", "pairs": "array of pairs of names"}


@pytest.mark.parametrize("t", inputs.TEXTS, ids=[t.key for t in inputs.TEXTS])
def test_documented_text_input_is_the_declaration(t):
    """docs/scenario.md's row of a text input shows its declared type, its default (or that it
    is required, or prose for a derived one) and every name a choice allows."""
    from spacearm.config.ranges import choices, documented_choices

    assert t.key in TEXT_ROWS, f"docs/scenario.md: {t.key} is not in its table"
    ty, unit, shown, meaning = TEXT_ROWS[t.key]
    assert ty == TYPE_WORD[t.kind] and unit == "-", (t.key, ty, unit)
    if isinstance(t.default, bool):
        assert shown == str(t.default).lower(), (t.key, shown, t.default)
    elif t.default is not None:
        assert shown == f'`"{t.default}"`', (t.key, shown, t.default)
    elif t.required:
        assert "required" in shown, (t.key, shown)
    else:
        assert t.derived and not re.fullmatch(r'`"\w+"`', shown), (t.key, shown, t.derived)
    if t.kind == "choice":
        names = choices(t.key)
        assert t.default is None or t.default in names, (t.key, t.default, names)
        shown_names = documented_choices(t.key)
        assert set(shown_names) <= set(names), (t.key, shown_names, names)
        missing = [n for n in shown_names if not re.search(rf'`"?{n}"?`', meaning)]
        assert not missing, f"docs/scenario.md: {t.key} does not name {missing}"


def test_every_key_the_parser_takes_is_declared():
    """Each key of the scenario's tables is declared once, as a number or a text (the
    obstacles' dimensions and placement and ``plant.links``, a table of per-link numbers
    declared as ``plant.links.*``, aside)."""
    keys = {"robot": S._ROBOT_KEYS, "task": S._TASK_KEYS, "planner": S._PLANNER_KEYS,
            "simulation": S._SIM_KEYS, "servo": S._SERVO_KEYS, "plant": S._PLANT_KEYS,
            "obstacles": S._OBSTACLE_KEYS}
    numbers = {i.key for i in INPUTS}
    texts = {t.key for t in inputs.TEXTS}
    aside = {"plant.links", "obstacles.size_m", "obstacles.radius_m", "obstacles.length_m",
             "obstacles.position_m", "obstacles.rpy_deg"}
    taken = {f"{table}.{k}" for table, ks in keys.items() for k in ks}
    assert taken - numbers - texts == aside
    assert texts <= taken  # nothing declared that no file can set


def test_choices_come_from_their_one_source():
    """A choice's names are its source's (the planner registry, the inverses, ...), that
    source lies below the scenario's layer, and the parser refuses any other name."""
    import importlib

    from test_layers import layer_of

    from spacearm.config.ranges import choices
    from spacearm.planners.registry import ALGORITHMS

    assert choices("planner.algorithm") == ALGORITHMS == S.ALGORITHMS
    for t in inputs.TEXTS:
        if t.choices_from:
            module, _, name = t.choices_from.partition(":")
            assert choices(t.key) == tuple(getattr(importlib.import_module(module), name))
            assert layer_of(module) < layer_of("spacearm.config"), t.key
    with pytest.raises(InputError, match=r"planner\.inverse: unknown inverse 'svd' \(expected "
                                         r"one of: pinv, svf, dls, dls_variable\)"):
        S.parse_scenario({"robot": {"builtin": "zhou2017"},
                          "task": {"ee_displacement_mm": [10.0, 0, 0],
                                   "base_attitude_deg": [1.0, 0, 0]},
                          "planner": {"algorithm": "rns", "inverse": "svd"}}, "x.toml", ROOT)


def test_the_code_text_defaults_are_the_declared_ones(tmp_path):
    """A file without the key, and the specs and classes built in code, take the declared
    default of each text input."""
    from spacearm.control.central import CentralController
    from spacearm.model.collision import Obstacle
    from spacearm.planners.base import PlannerParams
    from spacearm.runners.watch import LimitWatch

    p = tmp_path / "minimal.toml"
    p.write_text('[robot]\nbuiltin = "zhou2017"\n[task]\nee_displacement_mm = [10.0, 0, 0]\n'
                 'base_attitude_deg = [1.0, 0, 0]\n[planner]\nalgorithm = "optimal"\n'
                 '[simulation]\n')
    scen = S.load_scenario(p)
    checked = 0
    for t in inputs.TEXTS:
        table, _, name = t.key.partition(".")
        spec = getattr(scen, table, None)
        if t.default is None or spec is None or isinstance(spec, tuple):  # obstacles: below
            continue
        assert getattr(spec, name) == t.default, t.key
        field = {f.name: f.default for f in dataclasses.fields(type(spec))}.get(name)
        assert field in (t.default, dataclasses.MISSING), (t.key, field)
        checked += 1
    assert checked == 9, checked  # all but the obstacles' frame
    assert PlannerParams().inverse == inputs.text_default("planner.inverse")
    defaults = {
        "planner.collision_avoidance_keeps": inspect_default(CentralController, "collision_keeps"),
        "robot.on_joint_limit": inspect_default(LimitWatch, "on_joint_limit"),
        "obstacles.frame": {f.name: f.default for f in dataclasses.fields(Obstacle)}["frame"]}
    for key, d in defaults.items():
        assert d == inputs.text_default(key), key


def inspect_default(cls, arg: str):
    import inspect

    return inspect.signature(cls.__init__).parameters[arg].default
