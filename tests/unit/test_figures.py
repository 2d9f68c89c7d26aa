"""Figures: each run against its own reference, a marker where a run stopped, readable axes
(spacearm.experiments.figures); sweep map titles that never overlap (sweep.report)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from spacearm.experiments import figures  # noqa: E402
from spacearm.experiments.sweep.report import map_figure  # noqa: E402
from spacearm.maths.attitude import quat_from_euler_zyx  # noqa: E402
from spacearm.telemetry import schema  # noqa: E402
from spacearm.telemetry.runlog import RunLog  # noqa: E402

N = 2
DT = 0.01


def run_log(t_end: float, *, duration: float = 8.0, ee_goal=(0.1, 0.0, 0.0),
            reason: str = "", rate_peak: float = 0.5) -> RunLog:
    """A run of ``duration`` s that stopped at ``t_end``: reference ramps to ``ee_goal`` and
    a 3 deg roll over the duration; the run follows it."""
    cols = schema.columns(N)
    lay = schema.layout(N)
    t = np.arange(0.0, t_end + DT / 2, DT)
    s = np.clip(t / duration, 0, 1)
    data = np.zeros((len(t), len(cols)))
    data[:, lay["t"]] = t[:, None]
    data[:, lay["ee_ref"]] = np.outer(s, ee_goal) + [1.0, 0.0, 1.5]
    data[:, lay["ee"]] = data[:, lay["ee_ref"]]
    q = np.array([quat_from_euler_zyx(np.radians(3.0) * si, 0.0, 0.0) for si in s])
    data[:, lay["base_ref_q"]] = q
    data[:, lay["base_q"]] = q
    data[:, lay["dq"]] = np.outer(np.sin(np.pi * s), [rate_peak, -0.3 * rate_peak])
    meta = {"status": "failed" if reason else "completed", "reason": reason, "dt_s": DT,
            "scenario": {"task": {"duration_s": duration}}}
    return RunLog(cols, data, meta)


def desired_lines(fig) -> list:
    return [ln for ax in fig.axes for ln in ax.get_lines()
            if str(ln.get_label()).startswith("desired")]


def test_the_desired_curve_is_not_cut_by_a_run_that_stopped():
    logs = {"rns": run_log(3.0, reason="t=3.000 s: joint limit: joint 2 'j2' at 2 rad is "
                                       "beyond its upper limit 1.9 rad"),
            "ctp": run_log(8.0)}
    groups = figures.reference_groups(logs)
    assert [g for g, _ in groups] == [["rns", "ctp"]]       # one reference, shared
    assert groups[0][1] is logs["ctp"]                      # drawn over the longest run
    fig = figures.attitude_position_figure(logs, "t")
    try:
        lines = desired_lines(fig)
        assert len(lines) == 6                              # one per panel
        assert all(max(ln.get_xdata()) == pytest.approx(8.0) for ln in lines)
    finally:
        plt.close(fig)


def test_runs_with_different_references_each_get_theirs():
    logs = {"rns": run_log(8.0), "ej": run_log(8.0, ee_goal=(0.0, 0.2, 0.0))}
    groups = figures.reference_groups(logs)
    assert [g for g, _ in groups] == [["rns"], ["ej"]]
    fig = figures.attitude_position_figure(logs, "t")
    try:
        labels = {ln.get_label() for ln in desired_lines(fig)}
        assert labels == {"desired (RNS (39))", "desired (EJ (40))"}
    finally:
        plt.close(fig)


@pytest.mark.parametrize("make", [figures.attitude_position_figure, figures.errors_figure])
def test_a_run_that_stopped_early_is_marked_with_its_reason(make):
    reason = "t=3.000 s: joint limit: joint 2 'j2' at 2 rad is beyond its upper limit"
    logs = {"rns": run_log(3.0, reason=reason), "ctp": run_log(8.0)}
    fig = make(logs, "t")
    try:
        marks = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_marker() == "X"]
        n_axes = len(fig.axes)
        assert len(marks) == n_axes                          # one per panel, rns only
        assert all(ln.get_xdata()[0] == pytest.approx(3.0) for ln in marks)
        legend = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
        assert "RNS (39): stopped at 3.00 s, joint limit (j2)" in legend
        assert "CTP (ours)" in legend                        # the full run: no remark
    finally:
        plt.close(fig)


def test_a_run_that_ran_its_duration_has_no_marker_whatever_its_status():
    lg = run_log(8.0, reason="missed its task")
    assert figures.stop_time(lg) is None
    assert figures.stop_time(run_log(5.0)) == pytest.approx(5.0)
    held = run_log(8.0)                         # a hold after the motion is part of the run
    held.meta["scenario"]["task"]["hold_s"] = 2.0
    assert figures.stop_time(held) == pytest.approx(8.0)
    held = run_log(10.0)
    held.meta["scenario"]["task"]["hold_s"] = 2.0
    assert figures.stop_time(held) is None


def test_peak_rate_axis_is_floored_below_the_largest_peak():
    logs = {"rns": run_log(8.0, rate_peak=2.0), "ctp": run_log(8.0, rate_peak=0.1)}
    fig = figures.errors_figure(logs, "t")
    try:
        ax = fig.axes[2]
        lo, hi = ax.get_ylim()
        assert ax.get_yscale() == "log"
        assert lo == pytest.approx(2.0 * 10.0 ** -figures.RATE_DECADES)
        assert hi == pytest.approx(4.0)
        assert np.log10(hi / lo) < 5                         # not down to 1e-12
    finally:
        plt.close(fig)


@pytest.mark.parametrize("reason, short", [
    ("t=6.870 s: joint limit: joint 7 'joint7' at 4.73 rad (271 deg) is beyond its upper "
     "limit", "joint limit (joint7)"),
    ("t=1.200 s: non-finite state (NaN or inf)", "non-finite state"),
    ("t=0.500 s: central task: missed 5 deadlines in a row", "missed 5 deadlines in a row"),
    ("t=2.000 s: joint 3 'j3' rate 120 rad/s beyond the blow-up bound 100 rad/s of "
     "simulation.max_joint_rate_rad_s", "joint 3 'j3' rate 120 rad/s b…"),
    ("", "stopped"),
])
def test_short_reasons(reason, short):
    assert figures.short_reason(reason) == short


# ---- sweep maps --------------------------------------------------------------------------

def _map_inputs(planner: str, xs, ys, facets):
    meta = {"name": "zhou2017-feasibility", "map": ["attitude_angle_deg", "ee_distance_mm"],
            "facet": "attitude_axis", "aliases": [],
            "tolerances": {"attitude_tol_deg": 0.1, "ee_tol_mm": 5.0,
                           "allow_rate_limit": False},
            "columns": [{"name": "planner", "label": "planner"},
                        {"name": "attitude_axis", "label": "rotation axis"},
                        {"name": "attitude_angle_deg",
                         "label": "base attitude change (deg, rotation angle)"},
                        {"name": "ee_distance_mm", "label": "end-effector displacement (mm)"},
                        {"name": "mass_factor", "label": "link mass factor"}]}
    rows = []
    for k, (x, y, f, m) in enumerate(itertools.product(xs, ys, facets, (1.0, 2.0))):
        rows.append({"key": str(k), "planner": planner, "robot": "zhou2017",
                     "attitude_angle_deg": x, "ee_distance_mm": y, "attitude_axis": f,
                     "mass_factor": m, "success": x == 0, "status": "completed",
                     "target_attitude_error_deg": 1e-6 + x, "target_ee_error_mm": 1e-3 + y})
    norms = {"target_attitude_error_deg": (1e-6, 10.0), "target_ee_error_mm": (1e-3, 400.0)}
    return meta, rows, norms


def _text_boxes(fig):
    """Every title, axis label and tick-free text of the figure with its box (display px)."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    out = [("suptitle", fig._suptitle.get_window_extent(r))]
    for i, ax in enumerate(fig.axes):
        for name, t in (("title", ax.title), ("xlabel", ax.xaxis.label),
                        ("ylabel", ax.yaxis.label)):
            if t.get_text():
                out.append((f"axes{i}.{name}", t.get_window_extent(r)))
    return out


@pytest.mark.parametrize("planner, xs, ys, facets", [
    ("optimal", [0, 1], [0, 25, 50], ["x", "y", "z"]),              # a --limit'ed sweep
    ("tprns_swapped", [0], [0, 25], ["x"]),                         # one column
    ("ctp", [0, 1, 2, 3, 5, 10], [0, 25, 50, 100, 200, 300], ["x", "y", "z"]),   # full
])
def test_map_titles_never_overlap_nor_leave_the_figure(planner, xs, ys, facets):
    meta, rows, norms = _map_inputs(planner, xs, ys, facets)
    fig = map_figure(meta, rows, planner, norms)
    try:
        head = fig._suptitle.get_text()
        assert "optimal (optimal" not in head
        assert ("optimal (global)" in head) == (planner == "optimal")
        boxes = _text_boxes(fig)
        W, H = fig.bbox.width, fig.bbox.height
        for name, b in boxes:
            assert b.x0 >= -0.5 and b.y0 >= -0.5 and b.x1 <= W + 0.5 and b.y1 <= H + 0.5, \
                f"{name} leaves the figure: {b}"
        for (n1, b1), (n2, b2) in itertools.combinations(boxes, 2):
            assert not b1.overlaps(b2), f"{n1} overlaps {n2}"
    finally:
        plt.close(fig)
