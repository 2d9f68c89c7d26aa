"""The typed TOML reader of scenario and sweep files: reading, the value kinds and checks.

One reader for both (issue 23): :func:`read_toml` reads and parses a file (one line naming the
file on any problem), :func:`fail_at` raises the one-line :class:`~spacearm.errors.InputError`
naming ``file: where: what``, :func:`check_keys` refuses unknown keys with a close-match hint,
:func:`finite_number` reads a number (not a boolean, finite) and :func:`value_kind` names a
value as the messages do. ``config/scenario.py``'s tables and ``experiments/sweep/spec.py``'s
reader are built on these.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, NoReturn

from spacearm.errors import InputError

__all__ = ["MAX_TOML_DEPTH", "check_keys", "close_hint", "fail_at", "finite_number",
           "is_number", "one_line", "read_toml", "value_kind"]

#: The deepest nesting of arrays and tables a scenario or sweep file may have.
MAX_TOML_DEPTH = 32


def one_line(s: str) -> str:
    """``s`` with every run of white space (newlines too) one space."""
    return " ".join(s.split())


def read_toml(path: str | Path, kind: str) -> tuple[str, dict[str, Any]]:
    """The text and the table of the TOML file ``path`` (a ``kind`` such as "scenario
    file"); InputError with one line naming the file if it cannot be read or parsed."""
    source = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"{source}: cannot read {kind} ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{source}: not a UTF-8 text file") from None
    deep = InputError(f"{source}: arrays or tables nested more than {MAX_TOML_DEPTH} levels "
                      f"deep (no {kind} value nests more than a few)")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: TOML syntax error: {one_line(str(exc))}") from None
    except RecursionError:  # e.g. 100 000 nested arrays
        raise deep from None
    if _depth(doc) > MAX_TOML_DEPTH:  # nothing downstream (copies, checks) may recurse deeply
        raise deep
    return text, doc


def _depth(doc: Any) -> int:
    """How deeply ``doc`` nests (iteratively: the value may be deeper than the stack)."""
    deepest, stack = 0, [(doc, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict | list):
            deepest = max(deepest, d)
            if deepest > MAX_TOML_DEPTH:
                break
            stack.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return deepest


def is_number(v: Any) -> bool:
    """A TOML integer or float (a boolean is not a number)."""
    return isinstance(v, int | float) and not isinstance(v, bool)


def value_kind(v: Any) -> str:
    """A TOML value as an error message names it ("string 'x'", "an array of 3", ...)."""
    if isinstance(v, bool):
        return f"boolean {str(v).lower()}"
    if isinstance(v, str):
        return f"string {v!r}"
    if isinstance(v, int | float):
        return f"number {v!r}"
    if isinstance(v, list):
        return f"an array of {len(v)}"
    return "a table" if isinstance(v, dict) else type(v).__name__


def close_hint(key: str, options: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``options``, or ""."""
    close = difflib.get_close_matches(key, list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def fail_at(source: str, where: str, what: str) -> NoReturn:
    """The one-line InputError ``source: where: what``."""
    raise InputError(one_line(f"{source}: {where}: {what}"))


def check_keys(keys: Iterable[str], allowed: Iterable[str],
               fail: Callable[[str, str], NoReturn]) -> None:
    """``fail(key, why)`` for the first of ``keys`` not ``allowed`` (with a close match)."""
    allowed = tuple(allowed)
    for k in keys:
        if k not in allowed:
            fail(k, f"unknown key{close_hint(k, allowed)} (expected one of: "
                    f"{', '.join(allowed)})")


def finite_number(v: Any, unit: str, fail: Callable[[str], NoReturn], where: str = "") -> float:
    """``v`` as a float if a finite TOML number, else ``fail(why)`` (``unit`` and ``where``,
    e.g. " at index 2", name it in the message)."""
    u = f" ({unit})" if unit else ""
    if not is_number(v):
        fail(f"expected a number{u}{where}, got {value_kind(v)}")
    x = float(v)
    if not math.isfinite(x):
        fail(f"expected a finite number{u}{where}, got {v!r}")
    return x
