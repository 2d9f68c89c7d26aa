"""Tests for spacearm.telemetry.runlog: the run log contract (docs/log-format.md)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import spacearm
from spacearm.errors import InputError, RunFailure
from spacearm.telemetry.runlog import (
    STANDARD_EXTRAS,
    OptionalDependencyError,
    RunLogWriter,
    base_columns,
    column_units,
    dynamic_columns,
    export_parquet,
    read_run_log,
)

URDF = '<?xml version="1.0"?>\n<robot name="toy"><link name="base_link"/></robot>\n'
SCENARIO = {"name": "toy", "dt": 0.01, "duration": 2.0, "target_mm": [10.0, 0.0, -5.0],
            "base_deg": np.array([3.0, 3.0, 0.0])}


def make_writer(path: Path, n: int = 3, extras: list[str] | None = None, **kw) -> RunLogWriter:
    args = dict(robot_urdf_text=URDF, base_link="base_link", ee_link="link3",
                ee_offset=[0.0, 0.0, 0.1], joints=[f"j{i}" for i in range(1, n + 1)],
                algorithm="ctp", scenario=SCENARIO)
    args.update(kw)
    return RunLogWriter(path, n, STANDARD_EXTRAS if extras is None else extras, **args)


def nasty_floats(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Random floats over the whole exponent range, with special values sprinkled in."""
    a = rng.normal(size=shape) * 10.0 ** rng.integers(-320, 308, size=shape)
    special = np.array([0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308,
                        1.7976931348623157e308, -1.7976931348623157e308, 0.1, 1 / 3,
                        np.pi, 1.0, 2.0**53 + 1, np.nan, np.inf, -np.inf])
    flat = a.reshape(-1)
    idx = rng.choice(flat.size, size=special.size, replace=False)
    flat[idx] = special
    return a


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


# --- columns ---------------------------------------------------------------------------------

def test_column_order_n3() -> None:
    cols = base_columns(3)
    assert cols == [
        "t", "base_x", "base_y", "base_z", "base_qw", "base_qx", "base_qy", "base_qz",
        "base_vx", "base_vy", "base_vz", "base_wx", "base_wy", "base_wz",
        "q1", "q2", "q3", "dq1", "dq2", "dq3", "ee_x", "ee_y", "ee_z",
        "cmd_vx", "cmd_vy", "cmd_vz", "cmd_wx", "cmd_wy", "cmd_wz", "rate_scale",
        "ee_ref_x", "ee_ref_y", "ee_ref_z",
        "base_ref_qw", "base_ref_qx", "base_ref_qy", "base_ref_qz",
    ]


def test_column_order_n7() -> None:
    cols = base_columns(7)
    assert len(cols) == 31 + 2 * 7
    assert cols[14:28] == [f"q{i}" for i in range(1, 8)] + [f"dq{i}" for i in range(1, 8)]
    assert cols[28:31] == ["ee_x", "ee_y", "ee_z"]
    assert cols[:14] == base_columns(3)[:14]
    assert cols[31:] == base_columns(3)[23:]
    assert dynamic_columns(7) == ([f"q_ref{i}" for i in range(1, 8)]
                                  + [f"dq_ref{i}" for i in range(1, 8)]
                                  + [f"tau{i}" for i in range(1, 8)])


def test_standard_extras_and_units() -> None:
    assert STANDARD_EXTRAS == [
        "R1_x", "R1_y", "R1_z", "R2_x", "R2_y", "R2_z",
        "sv_IM_1", "sv_IM_2", "sv_IM_3", "sv_JM_1", "sv_JM_2", "sv_JM_3",
        "sv_JMP_1", "sv_JMP_2", "sv_JMP_3", "singularity", "inverse_engaged",
        "att_err_deg", "ee_err_mm", "replan",
        "mom_P_x", "mom_P_y", "mom_P_z", "mom_L_x", "mom_L_y", "mom_L_z",
    ]
    names = base_columns(7) + STANDARD_EXTRAS + dynamic_columns(7) + ["my_extra"]
    u = column_units(names)
    assert list(u) == names
    assert all(u[c] for c in names[:-1]), [c for c in names[:-1] if not u[c]]
    assert u["my_extra"] == ""
    assert (u["t"], u["q7"], u["dq3"], u["tau2"], u["dq_ref1"]) == ("s", "rad", "rad/s", "N m",
                                                                     "rad/s")
    assert (u["base_qw"], u["R1_x"], u["mom_P_z"], u["ee_err_mm"]) == ("1", "kg m^2/s",
                                                                       "kg m/s", "mm")


def test_bad_columns_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="duplicate"):
        make_writer(tmp_path / "run.csv", extras=["q1"])
    with pytest.raises(ValueError, match="bad column name"):
        make_writer(tmp_path / "run.csv", extras=["a,b"])
    with pytest.raises(ValueError, match="meta"):
        make_writer(tmp_path / "run.csv", meta={"status": "x"})


# --- round trip and sidecar ------------------------------------------------------------------

def test_round_trip_bit_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(20170417)
    path = tmp_path / "run.csv"
    with make_writer(path, n=7, extras=STANDARD_EXTRAS + dynamic_columns(7),
                     flush_every=16) as w:
        ncol = len(w.columns)
        data = nasty_floats(rng, (250, ncol))
        for row in data[:37]:
            w.write_row(row)
        w.write_rows(data[37:200])
        w.write_rows(data[200:200])  # empty block is fine
        for row in data[200:]:
            w.write_row(list(row))
    assert not list(tmp_path.glob("*.part"))
    log = read_run_log(path)
    assert log.columns == base_columns(7) + STANDARD_EXTRAS + dynamic_columns(7)
    assert log.data.dtype == np.float64
    assert same_bits(log.data, data)
    assert same_bits(log.q, data[:, 14:21])
    assert same_bits(log.dq, data[:, 21:28])
    assert same_bits(log.base_pos, data[:, 1:4])
    assert same_bits(log.base_quat, data[:, 4:8])
    assert same_bits(log.ee, data[:, 28:31])
    assert same_bits(log.col("tau7"), data[:, -1])
    assert same_bits(log.block("tau", 7), data[:, -7:])
    i = log.columns.index("sv_IM_1")
    assert i == len(base_columns(7)) + 6
    assert same_bits(log.block("sv_IM_", 3), data[:, i:i + 3])
    with pytest.raises(KeyError):
        log.col("nope")


def test_sidecar_contents(tmp_path: Path) -> None:
    path = tmp_path / "out" / "run.csv"
    path.parent.mkdir()
    with make_writer(path, meta={"controller_hz": 100, "seed": np.int64(7)}) as w:
        w.write_row(np.arange(len(w.columns), dtype=float))
        w.write_row(np.full(len(w.columns), np.nan))
    meta = json.loads((tmp_path / "out" / "run.json").read_text())
    assert meta["format"] == "spacearm-runlog"
    assert meta["format_version"] == 1
    assert meta["spacearm_version"] == spacearm.__version__
    assert meta["robot_urdf"] == "run.urdf"
    urdf = path.parent / meta["robot_urdf"]
    assert not Path(meta["robot_urdf"]).is_absolute() and urdf.is_file()
    assert urdf.read_text() == URDF
    assert (meta["base_link"], meta["ee_link"], meta["algorithm"]) == ("base_link", "link3",
                                                                       "ctp")
    assert meta["ee_offset"] == [0.0, 0.0, 0.1]
    assert meta["joints"] == ["j1", "j2", "j3"] and meta["n_joints"] == 3
    assert meta["scenario"] == {"name": "toy", "dt": 0.01, "duration": 2.0,
                                "target_mm": [10.0, 0.0, -5.0], "base_deg": [3.0, 3.0, 0.0]}
    assert list(meta["columns"]) == base_columns(3) + STANDARD_EXTRAS
    assert meta["columns"]["base_wx"] == "rad/s"
    assert meta["rows"] == 2
    assert (meta["status"], meta["reason"], meta["summary"]) == ("completed", "", {})
    assert meta["started_at"] <= meta["finished_at"]
    assert meta["controller_hz"] == 100 and meta["seed"] == 7
    log = read_run_log(path)
    assert log.meta == meta and len(log) == 2 and np.isnan(log.data[1]).all()


def test_close_with_summary_is_strict_json(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    w = make_writer(path)
    w.write_row(np.zeros(len(w.columns)))
    w.close(summary={"final_ee_err_mm": np.float64(0.25), "max_rate": float("inf"),
                     "flags": np.array([1, 0])})
    w.close("failed", "ignored: already closed")
    text = (tmp_path / "run.json").read_text()
    assert "Infinity" not in text and "NaN" not in text
    meta = json.loads(text)
    assert meta["status"] == "completed"
    assert meta["summary"] == {"final_ee_err_mm": 0.25, "max_rate": None, "flags": [1, 0]}
    with pytest.raises(RuntimeError, match="closed"):
        w.write_row(np.zeros(len(w.columns)))


def test_failure_in_with_block_keeps_rows(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    rng = np.random.default_rng(1)
    rows = rng.normal(size=(7, len(base_columns(3)) + len(STANDARD_EXTRAS)))
    with pytest.raises(RunFailure, match="blow-up"):
        with make_writer(path, flush_every=5) as w:
            for row in rows:
                w.write_row(row)
            raise RunFailure("blow-up at t = 0.07 s: |dq| = nan")
    assert not list(tmp_path.glob("*.part"))
    log = read_run_log(path)
    assert same_bits(log.data, rows)
    assert log.meta["status"] == "failed"
    assert log.meta["reason"] == "blow-up at t = 0.07 s: |dq| = nan"
    assert log.meta["rows"] == 7
    assert (tmp_path / "run.urdf").read_text() == URDF


def test_interrupt_marks_interrupted(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    with pytest.raises(KeyboardInterrupt):
        with make_writer(path) as w:
            w.write_row(np.ones(len(w.columns)))
            raise KeyboardInterrupt
    meta = read_run_log(path).meta
    assert (meta["status"], meta["reason"], meta["rows"]) == ("interrupted", "KeyboardInterrupt",
                                                              1)


def test_signal_during_a_write_writes_no_row_twice(tmp_path: Path) -> None:
    """A SIGINT that arrives while a block of rows is being written (its handler raises) is
    handled after the block is counted: the close does not write the same rows again."""
    import os
    import signal

    path = tmp_path / "run.csv"
    w = make_writer(path, flush_every=4)
    real = w._fh

    class SignalAfterWrite:  # the file: the data reaches it, then the signal comes
        closed = property(lambda self: real.closed)

        def write(self, text: str) -> int:
            n = real.write(text)
            os.kill(os.getpid(), signal.SIGINT)
            return n

        def __getattr__(self, name):
            return getattr(real, name)

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        w._fh = SignalAfterWrite()
        with pytest.raises(KeyboardInterrupt):
            for i in range(4):
                w.write_row(np.full(len(w.columns), float(i)))
        w._fh = real
        w.close("interrupted", "test")
    finally:
        signal.signal(signal.SIGINT, old)
    log = read_run_log(path)
    assert log.meta["rows"] == 4
    assert log.data.shape[0] == 4  # each row once
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back


def test_rows_are_on_disk_before_close(tmp_path: Path) -> None:
    w = make_writer(tmp_path / "run.csv", flush_every=4)
    for _ in range(9):
        w.write_row(np.zeros(len(w.columns)))
    assert w.tmp_path is not None and w.tmp_path.parent == tmp_path
    assert w.tmp_path.name.startswith("run.csv.") and w.tmp_path.suffix == ".part"
    lines = w.tmp_path.read_text().splitlines()
    assert len(lines) == 1 + 8  # header + two flushed blocks; one row still buffered
    w.close("interrupted", "test")
    assert read_run_log(tmp_path / "run.csv").data.shape[0] == 9


def test_wrong_row_length_raises(tmp_path: Path) -> None:
    with make_writer(tmp_path / "run.csv") as w:
        ncol = len(w.columns)
        with pytest.raises(ValueError, match="columns"):
            w.write_row(np.zeros(ncol - 1))
        with pytest.raises(ValueError, match="columns"):
            w.write_row(np.zeros(ncol + 1))
        with pytest.raises(ValueError, match="columns"):
            w.write_row(np.zeros((1, ncol)))
        with pytest.raises(ValueError, match="columns"):
            w.write_rows(np.zeros((3, ncol - 1)))
        w.write_row(np.zeros(ncol))
    assert len(read_run_log(tmp_path / "run.csv")) == 1


def test_many_rows_60_columns(tmp_path: Path) -> None:
    """The size the brief times (1000 rows x 60 columns); timing lives outside the tests."""
    extras = [f"x{i}" for i in range(1, 60 - len(base_columns(3)) + 1)]
    data = np.random.default_rng(2).normal(size=(1000, 60))
    w = make_writer(tmp_path / "run.csv", extras=extras)
    for row in data:
        w.write_row(row)
    w.close()
    log = read_run_log(tmp_path / "run.csv")
    assert log.meta["rows"] == 1000 and log.meta["columns"]["x1"] == ""
    assert same_bits(log.data, data)


# --- reading bad files -----------------------------------------------------------------------

def test_read_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="nothere.csv") as e:
        read_run_log(tmp_path / "nothere.csv")
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("text", [
    "",
    "1,2,3\n4,5,6\n",
    "t,q1\n0.0,abc\n",
    "t,q1\n0.0,1.0\n0.1\n",
    "t,t\n0,1\n",
    "t,q1,dq1\n0,1\n",
])
def test_read_malformed_file(tmp_path: Path, text: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match="bad.csv") as e:
        read_run_log(path)
    assert "\n" not in str(e.value)


def test_read_malformed_sidecar_and_truncation(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    with make_writer(path) as w:
        w.write_rows(np.zeros((3, len(w.columns))))
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(InputError, match="2 rows"):
        read_run_log(path)
    (tmp_path / "run.json").write_text("{not json")
    with pytest.raises(InputError, match="run.json"):
        read_run_log(path)


def test_read_without_sidecar(tmp_path: Path) -> None:
    path = tmp_path / "plain.csv"
    path.write_text("t,q1,dq1\n0,1.5,-2\n0.5,1e-300,inf\n")
    log = read_run_log(path)
    assert log.meta == {} and log.n == 1
    assert log.q.tolist() == [[1.5], [1e-300]]
    assert log.dq[1, 0] == np.inf


# --- optional exports ------------------------------------------------------------------------

def test_parquet_round_trip(tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    from spacearm.telemetry.runlog import read_parquet

    rng = np.random.default_rng(3)
    path = tmp_path / "run.csv"
    with make_writer(path) as w:
        data = nasty_floats(rng, (40, len(w.columns)))
        w.write_rows(data)
    out = export_parquet(path, tmp_path / "run.parquet")
    table = pq.read_table(out)
    assert table.column_names == base_columns(3) + STANDARD_EXTRAS
    assert same_bits(np.column_stack([table.column(c).to_numpy() for c in table.column_names]),
                     data)
    assert table.schema.field("base_wx").metadata[b"unit"] == b"rad/s"
    back = read_parquet(out)
    assert back.columns == table.column_names and same_bits(back.data, data)
    assert back.meta == read_run_log(path).meta


def test_parquet_without_pyarrow(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "run.csv"
    with make_writer(path) as w:
        w.write_row(np.zeros(len(w.columns)))
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(OptionalDependencyError, match="pyarrow"):
        export_parquet(path, tmp_path / "run.parquet")
    assert issubclass(OptionalDependencyError, RuntimeError)


def test_to_pandas(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    with make_writer(path) as w:
        w.write_rows(np.arange(2.0 * len(w.columns)).reshape(2, -1))
    log = read_run_log(path)
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(OptionalDependencyError, match="pandas"):
            log.to_pandas()
        return
    df = log.to_pandas()
    assert list(df.columns) == log.columns
    assert np.array_equal(df.to_numpy(), log.data)
