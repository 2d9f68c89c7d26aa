"""Runs and files for the 3D view and replay tests (monitor/replay, model/scene)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "paper-example1.toml"

def make_runs(out: Path, algorithms=("rns", "tprns"), duration: float = 4.0) -> list[Path]:
    """Kinematic runs of example 1 (shortened), one per algorithm: ``out/ALG.csv``."""
    from spacearm.config.scenario import load_scenario
    from spacearm.runners.plan import plan_scenario

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for alg in algorithms:
        scen = load_scenario(SCENARIO, overrides={"planner.algorithm": alg,
                                                  "task.duration_s": duration,
                                                  "task.ramp_s": 1.0})
        p = out / f"{alg}.csv"
        plan_scenario(scen, p)
        paths.append(p)
    return paths

def write_stl(path: Path, tris) -> None:
    """A binary STL of the triangles ``tris`` (each 3 points)."""
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(tris)))
        for t in tris:
            f.write(struct.pack("<12fH", 0, 0, 1, *np.ravel(t), 0))
