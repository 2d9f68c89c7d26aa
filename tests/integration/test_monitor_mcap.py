"""MCAP recording: round trip, export, and a recording cut short by kill -9."""

from __future__ import annotations

import csv
import http.client
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.views import make_runs

pytest.importorskip("mcap")
pytest.importorskip("aiohttp")

from helpers.fake_source import FakeSource  # noqa: E402

from spacearm.errors import InputError  # noqa: E402
from spacearm.monitor.server import MonitorServer  # noqa: E402
from spacearm.telemetry.mcap import (  # noqa: E402
    PARAMS_TOPIC,
    STATUS_TOPIC,
    TELEMETRY_TOPIC,
    McapRecorder,
    export_mcap,
    read_mcap,
)


def _post(server: MonitorServer, changes: dict) -> dict:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
    conn.request("POST", "/api/params", body=json.dumps(changes).encode(),
                 headers={"Host": f"127.0.0.1:{server.port}",
                          "Authorization": f"Bearer {server.token}",
                          "Content-Type": "application/json"})
    r = conn.getresponse()
    body = json.loads(r.read())
    conn.close()
    assert r.status == 200, body
    return body


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, FakeSource]:
    """Record a FakeSource for ~1 s through the server, with two parameter changes."""
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    source = FakeSource()
    server = MonitorServer(source, record=path, robot_meta={"name": "fake7", "n_joints": 7})
    server.start_in_thread()
    try:
        time.sleep(0.4)
        _post(server, {"k_ee": 4.0})
        time.sleep(0.3)
        _post(server, {"nu": 30.0, "k_att": 2.5})
        time.sleep(0.4)
    finally:
        server.join()
    return path, source


def test_round_trip(recording):
    path, source = recording
    columns, rows, changes, meta = read_mcap(path)
    assert columns == source.columns
    assert rows.shape[1] == len(columns) and 80 <= len(rows) <= 200   # ~1.1 s at 100 Hz
    t = rows[:, 0]
    assert np.all(np.diff(t) > 0) and t[0] == 0.0
    assert np.allclose(np.diff(t), 0.01)                                 # no row lost
    assert [c["changes"] for c in changes] == [{"k_ee": 4.0}, {"nu": 30.0, "k_att": 2.5}]
    last = changes[-1]
    assert last["values"]["k_ee"] == 4.0 and last["values"]["nu"] == 30.0
    assert last["wall_time"] > changes[0]["wall_time"] > 1e9
    assert 0 < changes[0]["t"] < last["t"] < t[-1]
    assert meta["scenario"] == source.scenario()
    assert meta["robot"] == {"name": "fake7", "n_joints": 7}
    assert meta["params_initial"]["k_ee"]["value"] == 0.0
    assert json.loads(meta["spacearm"]["columns"]) == columns
    assert meta["_file"]["complete"] is True
    # the change shows in the data after it was made
    echo = rows[:, columns.index("echo_k_ee")]
    assert echo[0] == 0.0 and echo[-1] == 4.0
    assert np.all(t[echo == 4.0] >= changes[0]["t"] - 0.05)


def test_file_layout_with_the_mcap_reader(recording):
    from mcap.reader import make_reader

    path, _ = recording
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {ch.topic: ch for ch in summary.channels.values()}
        assert set(topics) == {TELEMETRY_TOPIC, PARAMS_TOPIC, STATUS_TOPIC}
        assert all(ch.message_encoding == "json" for ch in topics.values())
        assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        assert "param" in PARAMS_TOPIC
        counts = summary.statistics.channel_message_counts
        tel = topics[TELEMETRY_TOPIC].id
        assert 5 <= counts[tel] <= 30          # batches of ~0.1 s, not one message per row
        assert [m.name for m in reader.iter_metadata()][:1] == ["scenario"]
        for _schema, _channel, message in reader.iter_messages(topics=[TELEMETRY_TOPIC]):
            msg = json.loads(message.data)
            assert msg["n"] == len(msg["fields"]["t"]) and message.log_time > 1e18
            break


def test_recorder_nonfinite_and_close_idempotent(tmp_path):
    cols = ["t", "a", "b"]
    path = tmp_path / "x.mcap"
    with McapRecorder(path, cols, {"name": "unit"}, batch_seconds=0.0) as rec:
        rec.add_rows(np.array([[0.0, np.nan, np.inf], [0.1, 1.0, -np.inf]]))
        rec.add_params(0.05, {"k": 1.0}, {"k": 1.0, "other": 2})
        rec.add_rows(np.array([[0.2, 2.0, 3.0]]))
        with pytest.raises(ValueError):
            rec.add_rows(np.zeros((1, 2)))
    rec.close()
    columns, rows, changes, meta = read_mcap(path)
    assert columns == cols and rows.shape == (3, 3)
    assert np.isnan(rows[0, 1]) and np.isnan(rows[0, 2]) and np.isnan(rows[1, 2])
    assert rows[2].tolist() == [0.2, 2.0, 3.0]
    assert changes[0]["t"] == 0.05 and meta["scenario"] == {"name": "unit"}


def test_export_csv(recording, tmp_path):
    path, source = recording
    out = tmp_path / "t.csv"
    written = export_mcap(path, "csv", out)
    assert written == [out, tmp_path / "t_params.csv"]
    with open(out) as f:
        header = f.readline().strip().split(",")
    assert header == source.columns
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    _, rows, _, _ = read_mcap(path)
    assert np.array_equal(data, rows)
    with open(written[1]) as f:
        prow = list(csv.DictReader(f))
    assert [(r["name"], float(r["value"])) for r in prow] == [
        ("k_ee", 4.0), ("nu", 30.0), ("k_att", 2.5)]
    assert all(float(r["t"]) > 0 and float(r["wall_time"]) > 1e9 for r in prow)
    # default output path: beside the recording
    default = export_mcap(path, "csv")
    assert default[0] == path.with_suffix(".csv") and default[0].exists()


def test_export_parquet(recording, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    path, source = recording
    written = export_mcap(path, "parquet", tmp_path / "t.parquet")
    table = pq.read_table(written[0])
    assert table.column_names == source.columns
    _, rows, _, meta = read_mcap(path)
    assert np.array_equal(
        np.column_stack([table.column(c).to_numpy() for c in source.columns]), rows)
    assert json.loads(table.schema.metadata[b"spacearm.scenario"]) == meta["scenario"]
    ptable = pq.read_table(written[1])
    assert ptable.column("name").to_pylist() == ["k_ee", "nu", "k_att"]


def test_export_parquet_is_a_run_log(recording, tmp_path):
    """The export has the layout of the ``--parquet`` logs (runlog.write_parquet): each
    field's unit, a run-log sidecar under ``spacearm-runlog`` (read_parquet reads it back)."""
    pq = pytest.importorskip("pyarrow.parquet")
    from spacearm.telemetry.runlog import FORMAT, column_units, read_parquet

    path, source = recording
    dst = export_mcap(path, "parquet", tmp_path / "r.parquet")[0]
    schema = pq.read_schema(dst)
    units = column_units(source.columns)
    assert {c: schema.field(c).metadata[b"unit"].decode() for c in source.columns} == units
    log = read_parquet(dst)
    m = log.meta
    assert m["format"] == FORMAT and m["columns"] == units and m["rows"] == len(log)
    # the fake source never finishes: the recording ended with the run under way
    assert m["status"] == "interrupted" and "while the run was running" in m["reason"]
    assert m["recording"] == str(path)
    assert m["summary"]["rows"] == len(log) and "final_ee_error_mm" in m["summary"]
    assert m["scenario"] == read_mcap(path)[3]["scenario"]
    np.testing.assert_array_equal(log.data, read_mcap(path)[1])


def test_export_bad_input(tmp_path):
    missing = tmp_path / "missing.mcap"
    with pytest.raises(InputError, match="missing.mcap"):
        export_mcap(missing, "csv")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all\n" * 10)
    with pytest.raises(InputError, match="junk.mcap") as e:
        export_mcap(junk, "csv")
    assert "\n" not in str(e.value)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty.mcap"):
        read_mcap(empty)
    with pytest.raises(InputError, match="format"):
        export_mcap(junk, "xlsx")


@pytest.fixture(scope="module")
def played_log(tmp_path_factory) -> Path:
    """A 4 s kinematic run of example 1 (100 rows/s) for ``python -m spacearm.monitor --play``."""
    (path,) = make_runs(tmp_path_factory.mktemp("play"), ("tprns",), duration=4.0)
    return path


def _start_monitor(args: list[str], tmp_path: Path, log: Path) -> tuple[subprocess.Popen, str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "spacearm.monitor", "--play", str(log),
                             *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=tmp_path)
    line = proc.stdout.readline()
    assert line.startswith("monitor: http://127.0.0.1:"), (line, proc.stderr.read())
    return proc, line.split()[1]


def test_kill_9_keeps_complete_chunks(tmp_path, played_log):
    path = tmp_path / "killed.mcap"
    proc, _ = _start_monitor(["--record", str(path)], tmp_path, played_log)
    try:
        time.sleep(2.3)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    # an incomplete recording never reaches its final name: it stays FILE.mcap.TAG.part
    assert not path.exists()
    (part,) = path.parent.glob(path.name + ".*.part")
    assert part.stat().st_size > 0
    # the footer is missing: the seeking reader's summary can't be used ...
    columns, rows, changes, meta = read_mcap(part)
    assert meta["_file"]["complete"] is False
    assert meta["scenario"]["name"] == "paper-example1"
    # ... yet every complete chunk (flushed at least once a second) is there
    assert len(rows) >= 50 and rows.shape[1] == len(columns)
    assert np.all(np.diff(rows[:, 0]) > 0) and rows[0, 0] == 0.0
    assert rows[-1, 0] >= 0.5
    out = export_mcap(part, "csv", tmp_path / "killed.csv")
    assert out[0].exists()


def test_sigterm_finishes_the_file(tmp_path, played_log):
    path = tmp_path / "term.mcap"
    proc, _ = _start_monitor(["--record", str(path)], tmp_path, played_log)
    try:
        time.sleep(0.8)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        proc.stdout.close()
        proc.stderr.close()
    _, rows, _, meta = read_mcap(path)
    assert meta["_file"]["complete"] is True and len(rows) >= 40
