"""Post-processing steps a sweep file names (``[sweep] claims = "NAME"``, docs/sweep.md).

A step reads a sweep directory's rows after the generic report and writes files of its own
beside ``summary.md``; the summary links them with the step's line. The generic sweep code
knows a step by its name and the dotted path of its function only (imported when a report
runs it): the paper study's claims (``zhou2017``, :func:`spacearm.experiments.study.claims_step`)
are one, and a new step is one entry in :data:`STEPS`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spacearm.errors import InputError

__all__ = ["STEPS", "PostResult", "PostStep", "check_name", "run_step"]


@dataclass(frozen=True)
class PostResult:
    """What a step wrote (the paths a report lists) and the summary's line linking it."""

    written: list[Path]
    line: str


@dataclass(frozen=True)
class PostStep:
    """One post-processing step: its name in a sweep file, what it is (for messages), and
    ``module:function``, the function ``(rows, out) -> PostResult``."""

    name: str
    what: str
    function: str

    def load(self) -> Callable[[list[dict[str, Any]], Path], PostResult]:
        module, _, attr = self.function.partition(":")
        return getattr(importlib.import_module(module), attr)


#: Every step, by the name a sweep file gives.
STEPS: dict[str, PostStep] = {s.name: s for s in (
    PostStep("zhou2017", "the paper's claims", "spacearm.experiments.study:claims_step"),
)}


def expected() -> str:
    """The names a sweep file may give, for a message."""
    return " or ".join(f'"{s.name}" ({s.what})' for s in STEPS.values())


def check_name(name: Any) -> str | None:
    """The reason ``name`` names no step (None when it names one)."""
    return None if isinstance(name, str) and name in STEPS else f"expected {expected()}"


def run_step(name: str, rows: list[dict[str, Any]], out: Path, where: str) -> PostResult:
    """Run the step ``name`` (from ``where``, for the message when it names none)."""
    if why := check_name(name):
        raise InputError(f"{where}: claims {name!r}: {why}")
    return STEPS[name].load()(rows, out)
