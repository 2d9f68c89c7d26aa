"""The one summary of a run, computed from its log rows, for every runner.

:class:`RunSummary` takes the rows as they are logged (one at a time or in blocks, in order)
and keeps what the sidecar's ``summary`` and the CLI's result line report. Every number is a
function of the logged columns (the schema's names), so the summary of a log re-read from disk
equals the one the runner wrote. One key set for every runner (docs/log-format.md, "The
summary"); the dynamic runs (offline and real time) add the servo's torque peak:

===============================  ==========  =========  ==============================
key                              kinematic   dynamic    meaning
===============================  ==========  =========  ==============================
final_attitude_error_deg         x           x          ``att_err_deg`` of the last row
max_attitude_error_deg           x           x          its maximum over the rows
final_ee_error_mm                x           x          ``ee_err_mm`` of the last row
max_ee_error_mm                  x           x          its maximum over the rows
peak_joint_rate_rad_s            x           x          max ``|dq_i|`` over the rows
peak_joint_torque_Nm                         x          max ``|tau_i|`` over the rows
singularity                      x           x          kinds met: ``none``, ``dynamic``,
                                                        ``algorithmic``, ``task``, joined
                                                        with ``+``
singular_rows                    x           x          rows per kind
first_singularity_s              x           x          ``t`` of the first row per kind
rate_limit_engaged_rows          x           x          rows with ``rate_scale < 1``
min_rate_scale                   x           x          min ``rate_scale``
max_R1_norm                      x           x          max ``|R1|``
min_sv_J_M_P                     x           x          min ``sv_JMP_3``
rows                             x           x          rows logged
peaks_from                       x           x          ``"logged rows"``
replans_applied                  x           x          rows with ``replan`` 1
replans_overrun                  x           x          rows with ``replan`` 2
replans_rejected                 x           x          rows with ``replan`` 3
===============================  ==========  =========  ==============================

:data:`ALIASES` are the 0.1.0 development names, still written (same value) for one version:
``rate_limit_engaged_cycles`` and ``singular_cycles``. The runners add ``status``,
``reason`` and ``algorithm``, and ``joint_limit_cycles``, ``servo_saturated_rows``,
``servo_chatter_joints`` (docs/log-format.md: they need the scenario's limits and the
controller, not only the logged columns).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from spacearm.telemetry.schema import layout

__all__ = ["ALIASES", "SINGULARITY_NAMES", "RunSummary"]

#: The codes of the ``singularity`` column (notes E7).
SINGULARITY_NAMES = {0: "none", 1: "dynamic", 2: "algorithmic", 3: "task"}
KINDS = ("kinematic", "dynamic")
#: Old key -> the key it repeats (deprecated; removed in the version after 0.1.0).
ALIASES = {"rate_limit_engaged_cycles": "rate_limit_engaged_rows",
           "singular_cycles": "singular_rows"}


def row_batch(rows: np.ndarray) -> np.ndarray:
    """``rows`` (one log row, or ``k x width``) as a ``k x width`` array: what every
    row consumer's ``update`` takes."""
    rows = np.asarray(rows)
    return rows[None, :] if rows.ndim == 1 else rows


def _max_norm(R: np.ndarray, start: float) -> float:
    """``max(start, norm(r) for r in R)`` with ``np.linalg.norm`` on each row, as a loop over
    the rows computes it (NaN norms skipped, as ``max`` skips them), for the cost of a few:
    the rows' norms computed at once are within a few ulp of each row's own, so the largest
    is among the rows within 1e-12 of their largest, and only those are computed row by row
    (a summary of 10,000 rows spent ~1 us per simulated step in that loop)."""
    if len(R) == 0:
        return start
    with np.errstate(over="ignore", invalid="ignore"):  # the row's own norm says it below
        fast = np.sqrt(np.einsum("ij,ij->i", R, R))
    fast[np.isnan(fast)] = -np.inf
    top = float(fast.max())
    if top == -np.inf:  # every norm NaN: none counts
        return start
    out = start
    for r in R[fast >= top * (1.0 - 1e-12)] if top > 0.0 else R:
        out = max(out, float(np.linalg.norm(r)))
    return out


class RunSummary:
    """Running summary over the log rows of an ``n``-joint run of ``kind``."""

    def __init__(self, n: int, kind: str) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        self.kind = kind
        self.n = n
        L = layout(n, dynamic=kind == "dynamic")
        self._att = L["att_err_deg"].start
        self._ee = L["ee_err_mm"].start
        self._dq = L["dq"]
        self._tau = L["tau"] if kind == "dynamic" else None
        self._scale = L["rate_scale"].start
        self._sing = L["singularity"].start
        self._R1 = L["R1"]
        self._svjmp = L["sv_JMP"].stop - 1
        self._t = L["t"].start
        self._replan = L["replan"].start
        #: the global planner's re-plans by outcome (the ``replan`` column's codes 1, 2, 3)
        self.replans = {1: 0, 2: 0, 3: 0}
        self.max_att = self.max_ee = self.final_att = self.final_ee = 0.0
        self.peak_rate = self.peak_tau = 0.0
        self.min_scale = 1.0
        self.limited = 0
        self.rows = 0
        self.sing_rows = {1: 0, 2: 0}
        self.first_sing: dict[int, float] = {}
        self.max_R1 = 0.0
        self.min_sv_JMP = math.inf

    def update(self, rows: np.ndarray) -> None:
        """Add rows (one row, or ``k x width``), in log order."""
        rows = row_batch(rows)
        if len(rows) == 0:
            return
        att, ee = rows[:, self._att], rows[:, self._ee]
        self.max_att = max(self.max_att, float(att.max()))
        self.max_ee = max(self.max_ee, float(ee.max()))
        self.final_att, self.final_ee = float(att[-1]), float(ee[-1])
        self.peak_rate = max(self.peak_rate, float(np.abs(rows[:, self._dq]).max()))
        if self._tau is not None:
            self.peak_tau = max(self.peak_tau, float(np.abs(rows[:, self._tau]).max()))
        scale = rows[:, self._scale]
        self.min_scale = min(self.min_scale, float(scale.min()))
        self.limited += int(np.sum(scale < 1.0))
        sing = rows[:, self._sing]
        firsts = []
        for k in (1, 2, 3):  # 3 (task) only from the global planner: counted once seen
            hits = np.flatnonzero(sing == k)
            if len(hits):
                self.sing_rows[k] = self.sing_rows.get(k, 0) + len(hits)
                firsts.append((int(hits[0]), k))
        for i, k in sorted(firsts):  # in the order the kinds first appear
            self.first_sing.setdefault(k, float(rows[i, self._t]))
        self.max_R1 = _max_norm(rows[:, self._R1], self.max_R1)
        self.min_sv_JMP = min(self.min_sv_JMP, float(rows[:, self._svjmp].min()))
        rp = rows[:, self._replan]
        if rp.any():
            for k in self.replans:
                self.replans[k] += int(np.sum(rp == k))
        self.rows += len(rows)

    @property
    def singularity(self) -> str:
        kinds = [SINGULARITY_NAMES[k] for k in (1, 2, 3) if self.sing_rows.get(k)]
        return "+".join(kinds) if kinds else "none"

    def to_dict(self) -> dict[str, Any]:
        """The summary of the rows so far (the keys of the module's table for this kind)."""
        out: dict[str, Any] = {
            "final_attitude_error_deg": self.final_att,
            "max_attitude_error_deg": self.max_att,
            "final_ee_error_mm": self.final_ee,
            "max_ee_error_mm": self.max_ee,
            "peak_joint_rate_rad_s": self.peak_rate,
        }
        if self.kind == "dynamic":
            out["peak_joint_torque_Nm"] = self.peak_tau
        out.update({
            "singularity": self.singularity,
            "singular_rows": {SINGULARITY_NAMES[k]: v for k, v in self.sing_rows.items()},
            "first_singularity_s": {SINGULARITY_NAMES[k]: v
                                    for k, v in self.first_sing.items()},
            "rate_limit_engaged_rows": int(self.limited),
            "min_rate_scale": self.min_scale,
            "max_R1_norm": self.max_R1,
            "min_sv_J_M_P": self.min_sv_JMP,
            "rows": self.rows,
            # the peaks are over the logged rows; in a dynamic run, between control cycles
            # only --log-every-step sees every dynamics step (the servo's can be higher there)
            "peaks_from": "logged rows",
            "replans_applied": self.replans[1],
            "replans_overrun": self.replans[2],
            "replans_rejected": self.replans[3],
        })
        for old, new in ALIASES.items():
            out[old] = out[new]
        return out
