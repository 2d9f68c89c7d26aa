"""REPRODUCTION.md's run tables come from the runs' rows: each run's own status and the claims
evaluated on the rows (spacearm.experiments.reproduce.format_markdown)."""

from __future__ import annotations

from spacearm.experiments.reproduce import format_dynamic_markdown, format_markdown


def _row(alg: str, loop: str, status: str, att: float, ee: float, limited: int = 0) -> dict:
    return {"example": 2, "reading": "main", "loop": loop, "algorithm": alg,
            "scenario": "paper-example2.toml", "status": status,
            "reason": "joint 7 beyond its limit" if status == "failed" else "",
            "final_attitude_error_deg": att, "max_attitude_error_deg": att,
            "final_ee_error_mm": ee, "max_ee_error_mm": ee, "peak_joint_rate_rad_s": 2.0,
            "peak_joint_torque_Nm": 5.0, "servo_saturated_rows": 0,
            "rate_limit_engaged_rows": limited, "rate_limit_engaged_cycles": limited,
            "singularity": "none"}


def _rows(loop: str, tprns_att: float) -> list[dict]:
    return [_row("rns", loop, "failed", 2.6, 31.0, 400),
            _row("ej", loop, "failed", 2.6, 31.0, 400),
            _row("tprns", loop, "missed", tprns_att, 313.0),
            _row("ctp", loop, "missed", 0.05, 240.0)]


def test_the_tables_show_each_runs_status_and_the_claims_per_loop():
    md = format_markdown(_rows("open", 1e-7) + _rows("sampled", 0.2))
    assert "#### Example 2 (`main`, `paper-example2.toml`)" in md
    assert "| open | tprns | missed | 1e-07 / 1e-07 | 313 / 313 |" in md
    assert "| sampled | rns | failed |" in md and "open rns failed: joint 7 beyond its limit" in md
    # Example 2's pattern: TP-RNS achieves the attitude in open loop (1e-7 deg), not sampled (0.2)
    line = next(x for x in md.splitlines() if x.startswith("| `ex2_tprns_attitude` |"))
    assert line == "| `ex2_tprns_attitude` | yes | **no** |"
    assert "| `ex2_rns_fails` | yes | yes |" in md


def test_the_dynamic_table_names_what_did_not_meet_its_task():
    rows = [dict(r, loop="dynamic") for r in _rows("dynamic", 0.04)]
    md = format_dynamic_markdown(rows)
    assert "| 2 | ctp | missed | 0.05 / 0.05 | 240 / 240 | 2 | 5 | 0 | 0 |" in md
    assert "| `ex2_all` | yes |" in md
    assert "Ex2 rns failed: joint 7 beyond its limit" in md
