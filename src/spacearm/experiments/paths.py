"""Where the shipped scenario files are, for the experiments that run them."""

from __future__ import annotations

from pathlib import Path

__all__ = ["default_scenario_dir"]


def default_scenario_dir() -> Path:
    """The repository's ``scenarios/`` (a source checkout), else the working directory's;
    the shipped sweep files are in ``sweeps/`` beside it."""
    here = Path(__file__).resolve().parents[3] / "scenarios"
    if here.is_dir():
        return here
    return Path.cwd() / "scenarios"
