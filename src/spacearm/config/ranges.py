"""The physical range of every number a scenario (or the rt command line) can give.

One table, :data:`RANGES` (derived from the declaration of every input, :mod:`spacearm.inputs`),
is the source of both the check (:func:`check_value`, called by the scenario parser for every
number, element by element for vectors) and the table in
``docs/scenario.md`` (:func:`markdown_table`; a test keeps the two equal). A finite value
outside its range is refused with one line naming the key, the range and its unit: such a
value is a typo or a unit slip (1e300 mm, q0 in radians given as degrees...), never a run.
The bounds are generous on purpose: they stop absurd input, not unusual experiments.
"""

from __future__ import annotations

import importlib
from functools import cache

from spacearm.errors import InputError
from spacearm.inputs import INPUTS, LIVE_TABLE, text

__all__ = ["RANGES", "check_value", "choices", "documented_choices", "markdown_table"]

#: ``"table.key": (min, max, unit, why)``, from the declaration of every input
#: (:data:`spacearm.inputs.INPUTS`; the live-only parameters excluded); both bounds inclusive
#: (strict positivity, where a key needs it, is checked by the parser as before).
RANGES: dict[str, tuple[float, float, str, str]] = {
    i.key: (i.lo, i.hi, i.unit, i.why) for i in INPUTS
    if not i.key.startswith(LIVE_TABLE + ".")
}


def _g(x: float) -> str:
    return f"{x:g}"


def check_value(where: str, x: float, key: str) -> float:
    """``x`` if ``key`` has no range or ``x`` lies in it; else InputError naming ``where``."""
    r = RANGES.get(key)
    if r is None:
        return x
    lo, hi, unit, _ = r
    if not (lo <= x <= hi):
        u = f" {unit}" if unit else ""
        raise InputError(f"{where}: {x:g} is outside the physical range "
                         f"[{_g(lo)}, {_g(hi)}]{u}")
    return x


def markdown_table() -> str:
    """The table of ``docs/scenario.md`` ("Physical ranges"), generated from :data:`RANGES`."""
    lines = ["| key | min | max | unit | why |", "|---|---|---|---|---|"]
    for key, (lo, hi, unit, why) in RANGES.items():
        lines.append(f"| `{key}` | {_g(lo)} | {_g(hi)} | {unit or '-'} | {why} |")
    return "\n".join(lines)


@cache
def choices(key: str) -> tuple[str, ...]:
    """The names the choice input ``key`` allows (:data:`spacearm.inputs.TEXTS`): its own, or
    those of its one source (``choices_from``: a tuple, or the keys of a dict, in a layer
    below this one: the planner registry, the inverses, the obstacle shapes...)."""
    t = text(key)
    if t.kind != "choice":
        raise ValueError(f"{key}: a {t.kind} input, not a choice")
    if t.choices:
        return t.choices
    module, _, name = t.choices_from.partition(":")
    return tuple(getattr(importlib.import_module(module), name))


def documented_choices(key: str) -> tuple[str, ...]:
    """The names of the choice ``key`` that docs/scenario.md must list: every choice, or those
    of its ``documented_from`` source (the planner registry's paper, compared and
    whole-horizon planners: ``spacearm --help`` lists every one)."""
    t = text(key)
    if not t.documented_from:
        return choices(key)
    module, _, name = t.documented_from.partition(":")
    return tuple(getattr(importlib.import_module(module), name))
