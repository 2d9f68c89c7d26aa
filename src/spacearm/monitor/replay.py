"""Replay of finished runs: ``spacearm view RUN...`` serves the monitor page on logs, and
``python -m spacearm.monitor --play RUN`` plays one through the live monitor.

A run is a CSV run log (with its ``.json`` sidecar and ``.urdf`` copy), its Parquet export or
an MCAP recording. Each becomes a :class:`Run` (columns, rows, label, robot scene); the page
gets them all from ``GET /api/scene`` and plays them back itself (play, pause, speed, a time
slider that moves the 3D view and a cursor in every plot). Several runs are overlaid, each in
its own colour. The server is the live monitor's (same token, Host and Origin checks) over a
:class:`ReplaySource` that produces no new rows and takes no parameters. A
:class:`PlaybackSource` instead hands the live monitor a run's rows at their logged times, as
if the run were happening now (the demo without a real-time run: plots, 3D view, recording).
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from spacearm.errors import InputError
from spacearm.model.scene import RobotScene, robot_scene, with_visuals

__all__ = ["MAX_ROWS", "PlaybackSource", "ReplaySource", "Run", "load_run", "serve_view",
           "view_api"]

#: Rows per run sent to the page (longer runs are thinned evenly; the last row is kept).
MAX_ROWS = 5_000


@dataclass
class Run:
    path: Path
    label: str
    columns: list[str]
    rows: np.ndarray
    scene: RobotScene
    scenario: dict
    status: str
    #: the run's reason for its status ("" when it gave none)
    reason: str = ""
    #: the robot as the run's metadata names it (joints, links, offset, loader notes): what a
    #: recording of the run needs for a run-log sidecar (docs/log-format.md)
    robot: dict = field(default_factory=dict)


def _scene_from_meta(path: Path, urdf_text: str | None, meta: dict, scenario: dict,
                     joints: Sequence[str] | None) -> RobotScene:
    """The run's robot: the kinematics of its URDF copy (what ran: the arm as loaded, locks
    applied), with the visuals, which the copy may lack, of the URDF the scenario named when
    that file still exists and has the same links (read as the model reads it: includes,
    ``package://``). Without a copy, that URDF alone."""
    rob = scenario.get("robot") if isinstance(scenario, dict) else None
    rob = rob if isinstance(rob, dict) else {}
    source_text, source_dir = None, None
    if rob.get("builtin"):
        from spacearm.model import BUILTIN_ROBOTS
        name = BUILTIN_ROBOTS.get(rob["builtin"])
        if name:
            source_text = (resources.files("spacearm") / "models" / name).read_text("utf-8")
    elif rob.get("urdf"):
        p = Path(rob["urdf"])
        if p.is_file():
            source_text, source_dir = p.read_text(encoding="utf-8"), p.parent
    ee = meta.get("ee_link") or rob.get("ee_link")
    off = meta.get("ee_offset") or rob.get("ee_offset_m") or (0.0, 0.0, 0.0)
    kw = dict(joint_names=joints, ee_link=ee, ee_offset=off)
    copy = None
    if urdf_text is not None:
        copy = robot_scene(urdf_text, str(path), urdf_dir=path.parent,
                           search_dirs=[source_dir] if source_dir else [], **kw)
    src = None
    if source_text is not None:
        try:
            src = robot_scene(source_text, str(rob.get("urdf") or path), urdf_dir=source_dir,
                              **kw)
        except InputError:
            src = None
    if copy is None:
        if src is None:
            raise InputError(f"{path}: no URDF for the robot (expected "
                             f"{path.with_suffix('.urdf')} or a scenario naming the robot)")
        return src
    return with_visuals(copy, src) if src is not None else copy


def _label(meta: dict, scenario: dict, path: Path) -> str:
    planner = scenario.get("planner") if isinstance(scenario, dict) else None
    alg = meta.get("algorithm") or (planner.get("algorithm") if isinstance(planner, dict)
                                    else None)
    return str(alg) if alg else path.stem


def load_run(path: str | os.PathLike[str]) -> Run:
    """Read one run (``.csv``, ``.parquet`` or ``.mcap``); ``InputError`` for bad input."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if not p.is_file():
        raise InputError(f"{p}: not a file")
    suffix = p.suffix.lower()
    urdf_text: str | None = None
    if suffix in (".csv", ".parquet"):
        from spacearm.telemetry.runlog import (
            OptionalDependencyError,
            read_parquet,
            read_run_log,
            sidecar_file,
        )
        if suffix == ".csv":
            log = read_run_log(p)
        else:
            try:
                log = read_parquet(p)
            except OptionalDependencyError as e:
                raise InputError(f"{p}: {e}") from None
        meta, columns, rows = log.meta, list(log.columns), log.data
        scenario = meta.get("scenario") or {}
        urdf_text = log.urdf_text   # a Parquet log carries its URDF; a CSV has it beside
        copy = sidecar_file(p, meta, "robot_urdf")
        if copy is None or not copy.is_file():
            copy = p.with_suffix(".urdf")
        if urdf_text is None and copy.is_file():
            urdf_text = copy.read_text(encoding="utf-8")
        status = str(meta.get("status", "unknown"))
        reason = str(meta.get("reason") or "")
        joints = meta.get("joints")
        robot = {**(meta.get("robot") if isinstance(meta.get("robot"), dict) else {}),
                 **{k: v for k, v in (("joints", joints), ("base_link", meta.get("base_link")),
                                      ("ee_link", meta.get("ee_link")),
                                      ("n", meta.get("n_joints")),
                                      ("ee_offset", meta.get("ee_offset"))) if v is not None}}
    elif suffix == ".mcap":
        from spacearm.telemetry.mcap import read_mcap
        columns, rows, _changes, metadata = read_mcap(p)
        scenario = metadata.get("scenario") or {}
        meta = {}
        robot = metadata.get("robot") or {}
        joints = robot.get("joints") if isinstance(robot, dict) else None
        if isinstance(robot, dict):
            meta["ee_link"] = robot.get("ee_link")
        from spacearm.telemetry.mcap import recording_urdf
        urdf_text = recording_urdf(p)
        status = "complete" if metadata.get("_file", {}).get("complete") else "cut short"
        reason = ""
    else:
        raise InputError(f"{p}: unknown run format {p.suffix!r} (expected a .csv run log, "
                         "a .parquet export or a .mcap recording)")
    if "t" not in columns:
        raise InputError(f"{p}: not a run log (no column 't')")
    if len(rows) == 0:
        raise InputError(f"{p}: the run has no rows")
    scene = _scene_from_meta(p, urdf_text, meta, scenario, joints)
    n = int(scene.data["n"])
    missing = [c for c in ("base_x", "base_qw", *(f"q{i}" for i in range(1, n + 1)))
               if c not in columns]
    if missing:
        raise InputError(f"{p}: the log lacks the columns {missing} the robot needs")
    return Run(p, _label(meta, scenario, p), columns, rows, scene, scenario, status, reason,
               robot if isinstance(robot, dict) else {})


def _thin(rows: np.ndarray, cap: int = MAX_ROWS) -> np.ndarray:
    if len(rows) <= cap:
        return rows
    idx = np.unique(np.r_[np.linspace(0, len(rows) - 1, cap).round().astype(int)])
    return rows[idx]


def _unique_labels(runs: Sequence[Run]) -> list[str]:
    """The runs' labels, told apart by as much of their paths as it takes."""
    labels = [r.label for r in runs]
    for depth in range(1, 8):
        dup = {lb for lb in labels if labels.count(lb) > 1}
        if not dup:
            return labels
        labels = [f"{r.label} ({'/'.join(r.path.with_suffix('').parts[-depth:])})"
                  if r.label in {x.split(' (')[0] for x in dup} and lb in dup else lb
                  for r, lb in zip(runs, labels, strict=True)]
    return [f"{lb} #{i + 1}" for i, lb in enumerate(labels)]


def view_api(runs: Sequence[Run]) -> Any:
    """The :class:`~spacearm.monitor.view_api.ViewApi` of ``runs`` (robots shared by text)."""
    from spacearm.monitor.view_api import ViewApi
    from spacearm.telemetry.display import derive, describe, display_columns, plots_for
    from spacearm.telemetry.mcap import rows_to_lists

    robots: list[RobotScene] = []
    index: dict[str, int] = {}
    labels = _unique_labels(runs)
    out = []
    for r in runs:
        cols = display_columns(r.columns)
        key = json.dumps(r.scene.data, sort_keys=True)
        if key not in index:
            index[key] = len(robots)
            robots.append(r.scene)
        out.append({"label": labels[len(out)], "robot": index[key], "path": str(r.path),
                    "status": r.status, "columns": cols, "schema": describe(cols),
                    "plots": plots_for(cols),
                    "rows": rows_to_lists(derive(r.columns, _thin(r.rows), r.rows[0]))})
    return ViewApi(robots, out, mode="replay")


class ReplaySource:
    """A finished run as a :class:`~spacearm.monitor.source.MonitorSource`: no new rows, no
    parameters; the status names the runs."""

    def __init__(self, runs: Sequence[Run]) -> None:
        self.runs = list(runs)
        self.columns = list(self.runs[0].columns)

    def read_new(self) -> np.ndarray:
        return np.empty((0, len(self.columns)))

    def params(self) -> dict[str, dict]:
        return {}

    def apply_params(self, changes: dict[str, float]) -> None:
        raise ValueError("a replay takes no parameter changes")

    def status(self) -> dict:
        t_end = max(float(np.nanmax(r.rows[:, r.columns.index("t")])) for r in self.runs)
        return {"state": "replay", "t": t_end, "cycles": sum(len(r.rows) for r in self.runs),
                "reason": ", ".join(f"{r.label}: {r.status}" for r in self.runs), "timing": {}}

    def scenario(self) -> dict:
        return self.runs[0].scenario


#: a played run's end state: its own verdict when it has one (docs/cli.md, "Outcomes")
_VERDICTS = ("met", "missed", "failed", "interrupted")


class PlaybackSource:
    """A finished run played live, a :class:`~spacearm.monitor.source.MonitorSource`: its rows
    (all of them, at the log's resolution) come out when ``speed`` x the wall time since the
    first :meth:`read_new` reaches their ``t``; then the run is over with its own verdict
    (``met``, ``missed``, ...; ``finished`` for a run without one). No parameters: a played
    run cannot take a change."""

    def __init__(self, run: Run, speed: float = 1.0) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise InputError(f"--speed {speed}: must be a number > 0")
        self.run = run
        self.speed = float(speed)
        self.columns = list(run.columns)
        t = run.rows[:, self.columns.index("t")]
        self._offset = t - t[0]   # s after the first row
        if not np.all(np.diff(self._offset) >= 0):
            raise InputError(f"{run.path}: column 't' does not increase: not one run to play")
        self._lock = threading.Lock()
        self._t0: float | None = None
        self._produced = 0

    def read_new(self) -> np.ndarray:
        with self._lock:
            now = time.monotonic()
            if self._t0 is None:
                self._t0 = now
            due = int(np.searchsorted(self._offset, (now - self._t0) * self.speed, "right"))
            out = self.run.rows[self._produced:due]
            self._produced = max(self._produced, due)
            return out.copy()

    def params(self) -> dict[str, dict]:
        return {}

    def apply_params(self, changes: dict[str, float]) -> None:
        raise ValueError("a played run takes no parameter changes")

    def status(self) -> dict:
        with self._lock:
            k = self._produced
        t = float(self.run.rows[k - 1, self.columns.index("t")]) if k else 0.0
        if k < len(self.run.rows):
            state, reason = "running", f"playing {self.run.path} at {self.speed:g}x"
        else:
            state = self.run.status if self.run.status in _VERDICTS else "finished"
            reason = self.run.reason or f"played {self.run.path}"
        out = {"state": state, "t": t, "reason": reason, "timing": {}, "cycles": k}
        if state in _VERDICTS:   # the run's own verdict, as the supervisor's would be
            out["outcome"] = {"status": state, "reason": reason}
        return out

    def scenario(self) -> dict:
        return self.run.scenario


def serve_view(paths: Sequence[str | os.PathLike[str]], port: int = 0,
               allow_embed: bool = False) -> None:
    """Load ``paths`` (bad input: ``InputError`` before anything is served) and serve them
    until SIGINT/SIGTERM; prints ``view: URL``. ``allow_embed``: localhost pages may frame it."""
    import asyncio

    from spacearm.monitor.server import MonitorServer

    runs = [load_run(p) for p in paths]
    api = view_api(runs)
    server = MonitorServer(ReplaySource(runs), port=port, view=api, allow_embed=allow_embed)

    def ready(url: str) -> None:
        print(f"view: {url}", flush=True)
        for r, info in zip(runs, api.runs, strict=True):
            print(f"view: {info['label']:<12} {len(r.rows)} rows  {r.path}", flush=True)

    try:
        asyncio.run(server.serve(on_ready=ready, handle_signals=True, print_url=False))
    except OSError as e:
        raise InputError(f"--port {port}: {e.strerror or e}") from None
