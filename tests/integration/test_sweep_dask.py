"""Sweeps on real Dask clusters: a scheduler and two workers started here as separate processes
(the ``dask`` command line, 127.0.0.1 only), the default LocalCluster, single ``spacearm plan``
runs of the same rows, a worker killed mid-sweep and resume after Ctrl-C (SIGINT)."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("pinocchio")
pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")

from spacearm.cli import main  # noqa: E402
from spacearm.experiments.sweep.spec import load_sweep  # noqa: E402
from spacearm.experiments.sweep.store import read_results  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "scenarios" / "paper-example1.toml"
BIN = Path(sys.executable).parent
DASK = str(BIN / "dask")
SPACEARM = [sys.executable, "-m", "spacearm"]

#: 8 short runs: two planners, a mass variant, kinematic and dynamic.
SMALL = f"""
[sweep]
name = "small"
base = "{EX1}"
map = ["attitude_angle_deg", "link_mass_factor"]
[axes]
planner = ["tprns", "ctp"]
duration_s = 2
link_mass_factor = [1, 3]
mode = ["kinematic", "dynamic"]
[axes.attitude]
axis = "z"
angle_deg = [1]
"""
#: 16 runs of about 0.3 s (10 s tasks), to be interrupted.
SLOW = f"""
[sweep]
name = "slow"
base = "{EX1}"
[axes]
planner = ["tprns", "ctp"]  # both complete every run (RNS stops at joint 7's limit in Ex1)
[axes.ee]
direction = "x"
distance_mm = {{start = 0, stop = 140, num = 8}}
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _kill(p: subprocess.Popen) -> None:
    if p.poll() is None:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    p.wait(timeout=30)


class Cluster:
    """``dask scheduler`` and ``dask worker`` processes, each in its own process group."""

    def __init__(self, log_dir: Path) -> None:
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen] = []
        self.scheduler = self._start("scheduler", [DASK, "scheduler", "--host", "127.0.0.1",
                                                   "--port", str(self.port), "--no-dashboard"])
        self.workers = [self.start_worker(f"w{i}") for i in (1, 2)]

    def _start(self, name: str, cmd: list[str]) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "ab")  # noqa: SIM115 (closed with the process)
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                             cwd=self.log_dir)
        log.close()
        self.procs.append(p)
        return p

    def start_worker(self, name: str) -> subprocess.Popen:
        return self._start(name, [DASK, "worker", self.address, "--name", name,
                                  "--nworkers", "1", "--nthreads", "1", "--host", "127.0.0.1",
                                  "--no-dashboard", "--death-timeout", "60"])

    def wait_for_workers(self, n: int, timeout: float = 90.0) -> None:
        from distributed import Client

        with Client(self.address, timeout="60s") as c:
            c.wait_for_workers(n, timeout=timeout)

    def close(self) -> None:
        for p in reversed(self.procs):
            _kill(p)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        c.wait_for_workers(2)
        yield c
    finally:
        c.close()


def _rows(out: Path) -> list[dict]:
    rows = read_results(out).to_pylist()
    for r in rows:
        r.pop("wall_time_s")
    return rows


def _sweep(args: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(SPACEARM + ["sweep", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_scheduler_rows_equal_localcluster_and_single_runs(cluster, tmp_path):
    f = tmp_path / "small.toml"
    f.write_text(SMALL)
    remote = _sweep([str(f), "--out", str(tmp_path / "remote"), "--scheduler",
                     cluster.address])
    assert remote.returncode == 0, remote.stderr
    local = _sweep([str(f), "--out", str(tmp_path / "local"), "--workers", "2"])
    assert local.returncode == 0, local.stderr
    a, b = _rows(tmp_path / "remote"), _rows(tmp_path / "local")
    plan = load_sweep(f)
    assert [r["key"] for r in a] == [r.key for r in plan.runs] and len(a) == 8
    assert a == b
    assert {r["status"] for r in a} <= {"met", "missed"}
    assert (tmp_path / "remote" / "maps" / "ctp.png").stat().st_size > 10_000
    assert "## tprns" in (tmp_path / "remote" / "summary.md").read_text()
    # every row re-runs alone with spacearm plan / simulate --dynamic and gives its numbers
    out = tmp_path / "remote"
    for r in a:
        scen = out / f"{r['key']}.toml"
        scen.write_text(r["scenario_toml"])
        csv = tmp_path / "single" / f"{r['key']}.csv"
        cmd = ["plan"] if r["mode"] == "kinematic" else ["simulate", "--dynamic"]
        main([*cmd, str(scen), "--out", str(csv)])
        s = json.loads(csv.with_suffix(".json").read_text())["summary"]
        # a row's final errors are the run's from its targets (what its verdict judges)
        assert s["target_attitude_error_deg"] == r["target_attitude_error_deg"]
        assert s["target_ee_error_mm"] == r["target_ee_error_mm"]
        assert s["status"] == r["status"]
        assert s["max_attitude_error_deg"] == r["max_attitude_error_deg"]
        assert s["max_ee_error_mm"] == r["max_ee_error_mm"]
        assert s["peak_joint_rate_rad_s"] == r["peak_joint_rate_rad_s"]
        assert s["singularity"] == r["singularity"]


def _wait_rows(out: Path, n: int, proc: subprocess.Popen, timeout: float = 120) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        d = out / "results"
        if d.is_dir() and len(list(d.glob("run-*.parquet"))) >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"no {n} rows in {timeout} s")


def test_worker_killed_mid_sweep_nothing_lost_or_twice(cluster, tmp_path):
    f = tmp_path / "slow.toml"
    f.write_text(SLOW)
    out = tmp_path / "out"
    p = subprocess.Popen(SPACEARM + ["sweep", str(f), "--out", str(out), "--scheduler",
                                     cluster.address, "--no-report"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_rows(out, 3, p)
        victim = cluster.workers[0]
        os.killpg(victim.pid, signal.SIGKILL)  # the worker and its nanny, mid-run
        stdout, stderr = p.communicate(timeout=240)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        cluster.workers[0] = cluster.start_worker("w1b")  # for any later test
    assert p.returncode == 0, stderr
    rows = read_results(out).to_pylist()
    keys = [r["key"] for r in rows]
    assert sorted(keys) == sorted(r.key for r in load_sweep(f).runs)
    assert len(set(keys)) == len(keys) == 16
    assert {r["status"] for r in rows} <= {"met", "missed"}
    m = re.search(r"16 run now \(([^)]*)\)", stdout)
    assert m and sum(int(n) for n, st in re.findall(r"(\d+) (\w+)", m.group(1))
                     if st in ("met", "missed")) == 16, stdout


def test_resume_after_ctrl_c(tmp_path):
    f = tmp_path / "slow.toml"
    f.write_text(SLOW)
    out = tmp_path / "out"
    p = subprocess.Popen(SPACEARM + ["sweep", str(f), "--out", str(out), "--workers", "1",
                                     "--no-report"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_rows(out, 2, p)
        children = psutil.Process(p.pid).children(recursive=True)
        assert children  # the LocalCluster's worker processes
        p.send_signal(signal.SIGINT)
        _, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, stderr
    assert "interrupted" in stderr and "--resume" in stderr
    gone, alive = psutil.wait_procs(children, timeout=30)
    assert not alive  # the cluster went with the sweep
    first = read_results(out).to_pylist()
    assert 2 <= len(first) < 16
    again = _sweep([str(f), "--out", str(out)], timeout=60)
    assert again.returncode == 2 and "--resume" in again.stderr  # never silently mixed
    res = _sweep([str(f), "--out", str(out), "--resume", "--workers", "1"])
    assert res.returncode == 0, res.stderr
    assert f"{len(first)} of 16 runs already in" in res.stderr
    rows = read_results(out).to_pylist()
    assert sorted(r["key"] for r in rows) == sorted(r.key for r in load_sweep(f).runs)
    old = {r["key"]: r for r in first}
    for r in rows:  # rows written before the interruption are kept as they were
        if r["key"] in old:
            assert r == old[r["key"]]
    assert (out / "summary.md").is_file()


def test_limit_runs_the_first_n_and_report_rewrites(tmp_path):
    f = tmp_path / "slow.toml"
    f.write_text(SLOW)
    out = tmp_path / "out"
    r = _sweep([str(f), "--out", str(out), "--workers", "1", "--limit", "2"])
    assert r.returncode == 0, r.stderr
    keys = [x["key"] for x in read_results(out).to_pylist()]
    assert keys == [x.key for x in load_sweep(f).runs[:2]]
    (out / "summary.md").unlink()
    assert main(["sweep-report", str(out)]) == 0
    assert "2 of 2 done" in (out / "summary.md").read_text()


def test_unreachable_scheduler_one_line_nothing_written(tmp_path, capsys):
    f = tmp_path / "small.toml"
    f.write_text(SMALL)
    out = tmp_path / "out"
    rc = main(["sweep", str(f), "--out", str(out), "--scheduler",
               f"tcp://127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot connect" in err.splitlines()[-1]
    assert not out.exists()


def test_crash_keeps_finished_rows(tmp_path):
    """SIGKILL of the sweep process (no clean-up at all): every finished run is a whole row."""
    f = tmp_path / "slow.toml"
    f.write_text(SLOW)
    out = tmp_path / "out"
    p = subprocess.Popen(SPACEARM + ["sweep", str(f), "--out", str(out), "--workers", "1",
                                     "--no-report"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    children = []
    try:
        _wait_rows(out, 2, p)
        children = psutil.Process(p.pid).children(recursive=True)
        p.kill()
        p.wait(timeout=30)
    finally:
        for c in children:  # the orphaned LocalCluster processes
            try:
                c.kill()
            except psutil.NoSuchProcess:
                pass
        psutil.wait_procs(children, timeout=30)
        if p.poll() is None:
            p.kill()
            p.wait()
    rows = read_results(out).to_pylist()
    assert len(rows) >= 2 and all(r["status"] in ("met", "missed") for r in rows)
    res = _sweep([str(f), "--out", str(out), "--resume", "--workers", "1", "--no-report"])
    assert res.returncode == 0, res.stderr
    assert f"{len(rows)} of 16 runs already in" in res.stderr
    assert len(read_results(out).to_pylist()) == 16
    assert not list((out / "results").glob(".*"))  # no temporary files left
