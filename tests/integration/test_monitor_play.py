"""``python -m spacearm.monitor --play RUN``: a finished run played through the live monitor
(:class:`spacearm.monitor.replay.PlaybackSource`), the users' demo without a real-time run."""

from __future__ import annotations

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

from spacearm.errors import InputError  # noqa: E402
from spacearm.monitor.replay import PlaybackSource, load_run  # noqa: E402
from spacearm.monitor.source import OVER_STATES, MonitorSource  # noqa: E402
from spacearm.telemetry.mcap import export_mcap, read_mcap, recording_sidecar  # noqa: E402
from spacearm.telemetry.runlog import read_run_log  # noqa: E402


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    """A 2 s kinematic run of example 1 (its own verdict in the sidecar)."""
    (path,) = make_runs(tmp_path_factory.mktemp("play"), ("tprns",), duration=2.0)
    return path


def _drain(source: PlaybackSource, timeout: float = 30.0) -> np.ndarray:
    chunks, t_end = [], time.monotonic() + timeout
    while source.status()["state"] not in OVER_STATES:
        assert time.monotonic() < t_end, "the playback never ended"
        chunks.append(source.read_new())
        time.sleep(0.01)
    chunks.append(source.read_new())
    return np.vstack(chunks)


def test_playback_hands_out_every_row_once_then_the_runs_verdict(log):
    run = load_run(log)
    source = PlaybackSource(run, speed=20.0)
    assert isinstance(source, MonitorSource)
    assert source.status()["state"] == "running" and source.status()["cycles"] == 0
    first = source.read_new()   # the clock starts at the first read: row 0 (t = 0) is due
    assert len(first) >= 1 and first[0, 0] == 0.0
    rows = np.vstack([first, _drain(source)])
    # all the log's rows, in order, none twice, unchanged (full resolution, not thinned)
    np.testing.assert_array_equal(rows, read_run_log(log).data)
    status = source.status()
    verdict = json.loads(log.with_suffix(".json").read_text())["status"]
    assert status["state"] == verdict and status["outcome"]["status"] == verdict
    assert status["cycles"] == len(rows) and status["t"] == rows[-1, 0]
    assert len(source.read_new()) == 0
    assert source.params() == {}
    with pytest.raises(ValueError, match="no parameter changes"):
        source.apply_params({"k_ee": 1.0})


def test_playback_refuses_a_bad_speed_and_a_log_out_of_order(log):
    run = load_run(log)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="--speed"):
            PlaybackSource(run, speed=bad)
    run.rows = run.rows[::-1].copy()
    with pytest.raises(InputError, match="'t' does not increase"):
        PlaybackSource(run)


def _monitor(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "spacearm.monitor", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def test_play_records_the_whole_run_and_its_verdict(tmp_path, log):
    """The command line: the recording of a played run holds the log's rows, its robot and,
    as its last status, the log's verdict; SIGTERM after the end exits 0."""
    rec = tmp_path / "played.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "spacearm.monitor", "--play", str(log),
                             "--speed", "10", "--record", str(rec)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        line = proc.stdout.readline()
        assert line.startswith("monitor: http://127.0.0.1:"), (line, proc.stderr.read())
        t_end = time.monotonic() + 60
        while not rec.exists():   # the file gets its name when the run is over
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < t_end, "the recording was never completed"
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        proc.stdout.close()
        proc.stderr.close()
    columns, rows, _, meta = read_mcap(rec)
    played = read_run_log(log)
    assert columns == list(played.columns)
    np.testing.assert_array_equal(rows, played.data)
    assert meta["scenario"] == played.meta["scenario"]
    assert meta["robot"]["joints"] == played.meta["joints"]
    assert meta["robot"]["ee_link"] == played.meta["ee_link"]
    # the run-log sidecar of the recording (what `spacearm export` writes): the log's verdict
    assert recording_sidecar(rec, columns, rows, meta)["status"] == played.meta["status"]
    exported = export_mcap(rec, "csv", tmp_path / "played.csv")[0]
    np.testing.assert_array_equal(np.loadtxt(exported, delimiter=",", skiprows=1), played.data)
    # the recording replays: its robot is the log's (joints from the metadata, URDF attached)
    assert load_run(rec).scene.data["n"] == load_run(log).scene.data["n"]


def test_play_bad_input_is_one_line_and_exit_2(tmp_path, log):
    cases = [
        (["--play", str(tmp_path / "missing.csv")], "missing.csv: no such file"),
        (["--play", str(log), "--speed", "0"], "--speed 0.0: must be a number > 0"),
        (["--play", str(log), "--record", str(tmp_path / "no" / "dir" / "r.mcap")],
         "cannot write the recording"),
        ([], "no source: use --play RUN"),
        (["--fake"], "--fake was removed"),
    ]
    for args, message in cases:
        r = _monitor(args, tmp_path)
        assert r.returncode == 2, (args, r.stderr)
        assert message in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr, (args, r.stderr)
    assert not list(tmp_path.rglob("*.mcap*"))
