"""Issue 19 (reliability, third round): its reproductions, each ending as the deliverable says.

No overwrite through links or shared temporary files, no silent loss of rows, bounded sizes
everywhere, sweeps that cannot hang. The tests run the command line where the issue did.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "scenarios" / "paper-example1.toml"
SPACEARM = [sys.executable, "-m", "spacearm"]


def run(*args, timeout=300, env=None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([*SPACEARM, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, **kw)


def one_line(r: subprocess.CompletedProcess, code: int = 2) -> str:
    """The command's one error line (exit ``code``, no traceback)."""
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.startswith("spacearm:")]
    assert lines, r.stderr
    assert r.returncode == code, (r.returncode, r.stderr)
    return lines[-1]


def scenario(tmp_path: Path, duration: float = 1.0, extra: str = "", name: str = "s.toml",
             algorithm: str | None = None) -> Path:
    text = EX1.read_text().replace("duration_s = 10.0", f"duration_s = {duration}")
    text = text.replace("ramp_s = 2.0", f"ramp_s = {min(duration / 4, 2.0)}")
    if algorithm is not None:
        text = text.replace('algorithm = "tprns"', f'algorithm = "{algorithm}"')
    p = tmp_path / name
    p.write_text(text + extra)
    return p


# ------------------------------------------------------------------------------ item 8
@pytest.mark.parametrize("k", [11, 12])
def test_shape_terms_11_and_12_plan(tmp_path, k):
    """The documented range is 0-12; 11 and 12 used to end in LinAlgError."""
    s = scenario(tmp_path, 10.0, algorithm="optimal")
    s.write_text(s.read_text().replace('algorithm = "optimal"',
                                       f'algorithm = "optimal"\nshape_terms = {k}'))
    r = run("plan", s, "--out", tmp_path / "o.csv")
    assert r.returncode in (0, 3), r.stderr
    assert "optimal" in r.stdout and "Traceback" not in r.stderr


def test_sidecar_robot_urdf_outside_the_log_directory_is_one_line(tmp_path):
    out = tmp_path / "v" / "run.csv"
    assert run("plan", scenario(tmp_path), "--out", out).returncode in (0, 3)
    side = out.with_suffix(".json")
    for name in ("../../../etc/passwd", "/etc/passwd", ".."):
        meta = json.loads(side.read_text())
        meta["robot_urdf"] = name
        side.write_text(json.dumps(meta))
        r = run("view", out, timeout=60)
        line = one_line(r)
        assert "robot_urdf must name a file beside the log" in line, line


def test_view_refuses_a_log_of_a_million_columns_at_once(tmp_path):
    n = 1_000_000
    p = tmp_path / "wide.csv"
    with open(p, "w") as f:
        f.write(",".join(f"c{i}" for i in range(n)) + "\n")
        for _ in range(3):
            f.write(",".join(["1"] * n) + "\n")
    r = run("view", p, timeout=60)
    assert "more than 4096 columns" in one_line(r)


def test_view_refuses_a_wide_parquet_before_reading_it(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = tmp_path / "wide.parquet"
    pq.write_table(pa.table({f"c{i}": [1.0] for i in range(5000)}), p)
    r = run("view", p, timeout=60)
    assert "5000 columns, more than 4096" in one_line(r)


# ------------------------------------------------------------------------------ item 4
def test_reference_grid_is_bounded_and_as_accurate_at_every_duration(monkeypatch):
    """The global planner's reference has at most MAX_INTERVALS intervals; on a long task it
    agrees with the full half-cycle grid (the path's geometry in s = t/T does not depend on T)."""
    from spacearm.model.robot import SpaceRobot
    from spacearm.planners.optimal import OptimalOptions, reference, solve_task

    robot = SpaceRobot.builtin("zhou2017")
    T, step = 40.0, 0.005
    pr, sol, capped = solve_task(
        robot, ee_displacement_m=(-0.1, 0.1, 0.1), base_attitude_rad=(0.05, 0.05, 0.0),
        reactionless=False, duration_s=T, rate_limit=None, options=OptimalOptions(),
        step_s=step)
    assert sol.success
    assert len(capped.t) - 1 == reference.MAX_INTERVALS == 4096
    assert reference.reference_intervals(1e6, step) == 4096
    assert reference.reference_intervals(10.0, step) == 2000  # the paper's runs: unchanged
    monkeypatch.setattr(reference, "MAX_INTERVALS", 10**9)
    full = reference.OptimalTrajectory(pr, sol.C, step)
    assert len(full.t) - 1 == int(T / step)
    for t in np.linspace(0.0, T, 777):
        assert np.linalg.norm(capped.position(t) - full.position(t)) < 1e-9  # m
        dq = capped.attitude(t) @ full.attitude(t)
        assert 2 * np.arccos(min(1.0, abs(dq))) < 1e-7  # rad
        assert np.linalg.norm(capped.velocity(t) - full.velocity(t)) < 1e-6


def test_rt_of_a_legal_million_second_optimal_task_stays_small(tmp_path):
    """A 1e6 s task used 23.9 GB in its reference and was killed by the kernel (exit 137)."""
    s = scenario(tmp_path, 1e6, algorithm="optimal")
    r = run("rt", s, "--lockstep", "--duration", "0.3", timeout=600)
    assert r.returncode == 3, r.stderr
    assert "rt: missed" in r.stdout
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    assert peak_kib < 3 * 2**20, peak_kib


# ------------------------------------------------------------------------------ a tiny sweep
def _tiny_sweep(tmp_path: Path, name: str = "tiny.toml", body: str = "") -> Path:
    scenario(tmp_path, 0.5, name="short.toml")
    p = tmp_path / name
    p.write_text('[sweep]\nbase = "short.toml"\n[axes]\ngain = [0, 1]\n'
                 'planner = ["rns", "ctp"]\n' + body)
    return p


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> Path:
    """A finished sweep directory (4 runs, no report), copied by the tests that alter it."""
    d = tmp_path_factory.mktemp("swept")
    r = run("sweep", _tiny_sweep(d), "--out", d / "out", "--workers", "1", "--no-report")
    assert r.returncode == 0, r.stderr
    return d


def test_corrupt_parquet_on_resume_and_report_is_one_line(swept, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(swept / "out", out)
    shutil.copy(swept / "short.toml", tmp_path)
    shutil.copy(swept / "tiny.toml", tmp_path)
    bad = out / "results" / "run-0123456789abcdef.parquet"
    bad.write_bytes(os.urandom(300))
    r = run("sweep", tmp_path / "tiny.toml", "--out", out, "--resume", "--workers", "1")
    line = one_line(r)
    assert str(bad) in line and "not a readable file of sweep rows" in line
    r = run("sweep-report", out)
    assert str(bad) in one_line(r)
    bad.unlink()
    (out / "sweep.json").write_text('{"name": "x", "keys": 3}')
    r = run("sweep-report", out)
    assert "not a sweep description" in one_line(r)


def test_rows_with_the_old_metric_names_are_refused_on_resume_and_report(swept, tmp_path):
    """Issue 23: the metric columns carry the run summary's names; a directory of rows
    written with the old names (``final_att_err_deg``, ...) is one line (exit 2) for
    ``--resume`` and ``sweep-report``, never old and new rows mixed in one table."""
    import pyarrow.parquet as pq

    out = tmp_path / "out"
    shutil.copytree(swept / "out", out)
    shutil.copy(swept / "short.toml", tmp_path)
    shutil.copy(swept / "tiny.toml", tmp_path)
    f = sorted((out / "results").glob("*.parquet"))[0]
    t = pq.read_table(f)
    old = {"target_attitude_error_deg": "final_att_err_deg",
           "target_ee_error_mm": "final_ee_err_mm"}
    pq.write_table(t.rename_columns([old.get(c, c) for c in t.column_names]), f)
    for args in (["sweep", tmp_path / "tiny.toml", "--out", out, "--resume", "--workers", "1"],
                 ["sweep-report", out]):
        line = one_line(run(*args))
        assert str(f) in line and "target_attitude_error_deg, target_ee_error_mm" in line


# ------------------------------------------------------------------------------ item 2, 5, 9
def part_files(d: Path) -> list[Path]:
    return sorted(d.glob("*.part"))


def test_planted_part_links_are_never_followed(tmp_path):
    """``ln -s decoy sym.csv.part`` (and the sidecar's) used to make plan overwrite the decoy
    and leave sym.csv a link to it."""
    decoy = tmp_path / "decoy"
    decoy.write_text("decoy\n")
    for name in ("sym.csv.part", "sym.json.part", "sym.urdf.part"):
        (tmp_path / name).symlink_to(decoy)
    out = tmp_path / "sym.csv"
    out.symlink_to(decoy)  # the output's own name a link too: replaced, never followed
    r = run("plan", scenario(tmp_path), "--out", out)
    assert r.returncode in (0, 3), r.stderr
    assert decoy.read_text() == "decoy\n"
    assert not out.is_symlink() and out.is_file()
    from spacearm.telemetry.runlog import read_run_log

    assert read_run_log(out).meta["status"] in ("met", "missed")
    assert sorted(p.name for p in tmp_path.glob("sym.*.part")) == [
        "sym.csv.part", "sym.json.part", "sym.urdf.part"]  # the plants, untouched


def test_part_files_are_unique_and_exclusive(tmp_path):
    from spacearm.telemetry.outputs import atomic_file, create_part

    a, fa = create_part(tmp_path / "x.csv")
    b, fb = create_part(tmp_path / "x.csv")
    os.close(fa)
    os.close(fb)
    assert a != b and a.name.startswith("x.csv.") and a.suffix == ".part"
    (tmp_path / "x.csv.fixed.part").symlink_to(tmp_path / "target")
    with pytest.raises(FileExistsError):  # never through a link, never an existing file
        create_part(tmp_path / "x.csv", "fixed")
    assert not (tmp_path / "target").exists()
    with atomic_file(tmp_path / "y.txt", "a test", "w") as fh:
        fh.write("whole")
    assert (tmp_path / "y.txt").read_text() == "whole"


def test_two_writers_of_one_output_never_mix(tmp_path):
    """Two plans on one --out: one exited 0 with 3 malformed rows, the other 1; now the second
    is refused (exit 2, naming the first one's pid) and the file is the first one's, whole."""
    s = scenario(tmp_path, 200.0)
    out = tmp_path / "two.csv"
    first = subprocess.Popen([*SPACEARM, "plan", str(s), "--out", str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        import time

        t_end = time.time() + 120
        while not part_files(tmp_path) and time.time() < t_end:
            time.sleep(0.02)
        assert part_files(tmp_path), "the first run did not start"
        r = run("plan", s, "--out", out)
        line = one_line(r)
        assert "another spacearm process" in line and f"pid {first.pid}" in line, line
    finally:
        o, e = first.communicate(timeout=600)
    assert first.returncode in (0, 3), e
    from spacearm.telemetry.runlog import read_run_log

    log = read_run_log(out)
    assert log.meta["status"] in ("met", "missed") and len(log) == 20001
    assert not list(tmp_path.glob(".*.lock")) and not part_files(tmp_path)


def test_a_sweep_directory_has_one_writer(swept, tmp_path):
    """Two sweeps on one --out repeated every run and compacted each other's files."""
    import time

    body = "duration_s = [60.0]\n"
    slow = _tiny_sweep(tmp_path, "slow.toml", body)
    out = tmp_path / "out"
    first = subprocess.Popen([*SPACEARM, "sweep", str(slow), "--out", str(out), "--workers",
                              "1", "--no-report"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.time() + 120
        # the lock is taken before the sweep is planned, DIR made after: wait for both
        while not ((tmp_path / ".out.lock").exists() and out.is_dir()) and time.time() < t_end:
            time.sleep(0.05)
        r = run("sweep", slow, "--out", out, "--resume", "--workers", "1")
        assert "another spacearm process" in one_line(r)
        r = run("sweep-report", out)
        assert "another spacearm process" in one_line(r)
    finally:
        first.send_signal(2)
        first.communicate(timeout=120)


def test_outputs_are_checked_against_the_inputs_and_each_other(tmp_path):
    s = scenario(tmp_path)
    # rt --out c1.csv --stats c1.json: the statistics would replace the run's sidecar
    r = run("rt", s, "--lockstep", "--out", tmp_path / "c1.csv", "--stats", tmp_path / "c1.json")
    assert "named twice as an output" in one_line(r)
    assert not list(tmp_path.glob("c1.*"))
    rec = tmp_path / "rec.mcap"
    assert run("rt", s, "--lockstep", "--duration", "0.2", "--record", rec).returncode in (0, 3)
    before = rec.read_bytes()
    # export rec.mcap --out rec.mcap replaced the only copy of the recording
    r = run("export", rec, "--to", "csv", "--out", rec)
    assert "would overwrite" in one_line(r) and rec.read_bytes() == before
    os.link(rec, tmp_path / "hard.csv")  # another name of the input: a hard link
    r = run("export", rec, "--to", "csv", "--out", tmp_path / "hard.csv")
    assert "would overwrite" in one_line(r)
    # the run log's URDF copy (the tidied arm) would replace the robot's own URDF
    urdf = tmp_path / "arm.urdf"
    shutil.copy(ROOT / "src" / "spacearm" / "models" / "zhou2017_7dof.urdf", urdf)
    s2 = tmp_path / "arm.toml"
    s2.write_text(s.read_text().replace('builtin = "zhou2017"', 'urdf = "arm.urdf"'))
    for cmd in (["plan"], ["simulate", "--dynamic"], ["rt", "--lockstep"]):
        r = run(cmd[0], s2, *cmd[1:], "--out", tmp_path / "arm.csv")
        assert "would overwrite" in one_line(r) and "the robot's URDF" in one_line(r)
    # an output naming the scenario itself (through a link)
    (tmp_path / "link.csv").symlink_to(s2)
    r = run("plan", s2, "--out", tmp_path / "link.csv")
    assert "the scenario" in one_line(r)
    assert urdf.read_text() == (ROOT / "src/spacearm/models/zhou2017_7dof.urdf").read_text()


def _chattr(flag: str, path: Path) -> bool:
    return subprocess.run(["chattr", flag, str(path)], capture_output=True).returncode == 0


@pytest.mark.parametrize("flag", ["+i", "+a"])
def test_an_immutable_output_is_caught_before_the_run(tmp_path, flag):
    out = tmp_path / "imm.csv"
    out.write_text("old\n")
    side = tmp_path / "imm.json"
    side.write_text("{}\n")
    if os.geteuid() != 0 or not _chattr(flag, side):
        pytest.skip("chattr needs root and a file system with inode flags")
    try:
        for cmd in (["plan"], ["rt", "--lockstep"]):
            r = run(cmd[0], scenario(tmp_path), *cmd[1:], "--out", out)
            line = one_line(r)
            assert "imm.json" in line and ("immutable" in line or "append-only" in line), line
        assert out.read_text() == "old\n" and not part_files(tmp_path)
    finally:
        _chattr("-" + flag[1], side)


# ------------------------------------------------------------------------------ item 1
def _variant_payload(tmp_path: Path) -> tuple[dict, str]:
    """The payload of a sweep run whose robot is a variant (a cached robot file)."""
    from spacearm.experiments.sweep.spec import load_sweep

    scenario(tmp_path, 0.5, name="short.toml")
    f = tmp_path / "v.toml"
    f.write_text('[sweep]\nbase = "short.toml"\n[axes]\nlink_mass_factor = [2]\n')
    plan = load_sweep(f)
    run_ = plan.runs[0]
    return plan.payload(run_), run_.robot_files[0]


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """TMPDIR for the worker's cache in this process (run_inline; a runner process would keep
    the TMPDIR it started with)."""
    import tempfile

    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setenv("TMPDIR", str(d))
    monkeypatch.setattr(tempfile, "tempdir", None)
    return d


def test_the_robot_cache_is_private_and_verified(tmp_path, private_tmp):
    """A tampered cached URDF gave a row with target_ee_error_mm 3.5e-11 instead of 19.30 (exit
    0); planted links made the sweep overwrite a root-owned file."""
    from spacearm.experiments.sweep.worker import robot_cache, run_inline

    payload, rel = _variant_payload(tmp_path)
    clean = run_inline(payload)
    assert clean["status"] in ("met", "missed"), clean
    root = robot_cache()
    assert root.parent == private_tmp and stat_mode(root) == 0o700
    cached = root / rel
    # tampered: the masses changed under the same name -> verified, rewritten, same row
    cached.write_text(cached.read_text().replace('<mass value="', '<mass value="9', 1))
    again = run_inline(payload)
    assert again["target_ee_error_mm"] == clean["target_ee_error_mm"]
    # a link planted at the cached name and at old-style temporary names: never followed
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    cached.unlink()
    cached.symlink_to(victim)
    for pid in range(os.getpid() - 50, os.getpid() + 50):
        (cached.parent / f"{cached.name}.{pid}.tmp").symlink_to(victim)
    again = run_inline(payload)
    assert again["target_ee_error_mm"] == clean["target_ee_error_mm"]
    assert victim.read_text() == "precious\n" and not cached.is_symlink()
    # a cache that others may write into is refused (its files cannot be trusted)
    root.chmod(0o777)
    bad = run_inline(payload)
    assert bad["status"] == "error" and "writable by others" in bad["reason"]
    root.chmod(0o755)  # ours, closed to others: tightened and used
    assert run_inline(payload)["status"] in ("met", "missed") and stat_mode(root) == 0o700
    if os.geteuid() == 0:  # another user's directory
        os.chown(root, 65534, 65534)
        bad = run_inline(payload)
        assert bad["status"] == "error" and "owned by uid 65534" in bad["reason"]
        os.chown(root, 0, 0)
    shutil.rmtree(root)
    root.symlink_to(tmp_path)  # a link in its place
    bad = run_inline(payload)
    assert bad["status"] == "error" and "private cache" in bad["reason"]


def stat_mode(p: Path) -> int:
    return os.stat(p).st_mode & 0o777


def test_a_tampered_cache_cannot_change_a_sweeps_rows(tmp_path):
    """End to end, as the issue found it: a sweep, its cached robot file tampered, the sweep
    again into another directory: the same rows."""
    import pyarrow.parquet as pq

    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp")}
    (tmp_path / "tmp").mkdir()
    scenario(tmp_path, 0.5, name="short.toml")
    f = tmp_path / "v.toml"
    f.write_text('[sweep]\nbase = "short.toml"\n[axes]\nlink_mass_factor = [2, 3]\n')

    def rows(out: Path) -> list:
        r = run("sweep", f, "--out", out, "--workers", "1", "--no-report", env=env)
        assert r.returncode == 0, r.stderr
        t = pq.read_table(out / "results").sort_by("key").to_pylist()
        return [(x["key"], x["target_ee_error_mm"], x["target_attitude_error_deg"]) for x in t]

    first = rows(tmp_path / "a")
    for urdf in (tmp_path / "tmp").glob("spacearm-sweep-*/robots/*.urdf"):
        urdf.write_text(urdf.read_text().replace('<mass value="', '<mass value="9'))
    assert rows(tmp_path / "b") == first


# ------------------------------------------------------------------------------ item 7
def test_run_timeout_records_a_timeout_row_and_frees_the_worker(tmp_path):
    """A legal run of duration_s = 1e6 takes days; with --run-timeout it is a row with status
    timeout, and the other runs of the single worker still run."""
    import pyarrow.parquet as pq

    scenario(tmp_path, 0.5, name="short.toml")
    f = tmp_path / "t.toml"
    f.write_text('[sweep]\nbase = "short.toml"\n[axes]\nduration_s = [0.5, 1e6, 0.6]\n')
    out = tmp_path / "out"
    r = run("sweep", f, "--out", out, "--workers", "1", "--run-timeout", "20", "--no-report")
    assert r.returncode == 1, r.stderr
    assert "1 runs broke" in r.stderr and "Traceback" not in r.stderr
    rows = {x["duration_s"]: x for x in pq.read_table(out / "results").to_pylist()}
    assert rows[1e6]["status"] == "timeout"
    assert "longer than its timeout of 20 s (--run-timeout)" in rows[1e6]["reason"]
    assert {rows[0.5]["status"], rows[0.6]["status"]} <= {"met", "missed"}


def test_the_default_run_timeout_comes_from_the_estimated_cost():
    from spacearm.experiments.sweep.spec import load_sweep
    from spacearm.telemetry.budget import default_run_timeout

    plan = load_sweep(ROOT / "sweeps" / "zhou2017-feasibility.toml")
    run_ = plan.runs[0]
    p = plan.payload(run_)
    assert 2.0 < run_.estimate_s < 60.0  # a 10 s kinematic run: about a second here
    assert p["timeout_s"] == default_run_timeout(run_.estimate_s) and "10 x" in p["timeout_why"]
    assert plan.payload(run_, 5.0)["timeout_s"] == 5.0
    r = run("sweep", ROOT / "sweeps" / "zhou2017-feasibility.toml", "--out", "/nonexistent/x",
            "--run-timeout", "-1")
    assert "--run-timeout" in one_line(r)


def _server(mode: str):
    """A TCP server on a free port: ``silent`` accepts and never answers, ``http`` answers
    like a web server (at once), ``garbage`` sends a length-prefixed frame of junk."""
    import socket
    import threading

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(16)
    held: list = []

    def serve() -> None:
        while True:
            try:
                c, _ = s.accept()
            except OSError:
                return
            held.append(c)
            if mode == "http":
                c.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nok")
            elif mode == "garbage":
                c.sendall((16).to_bytes(8, "little") + b"x" * 16)

    threading.Thread(target=serve, daemon=True).start()
    return s, f"tcp://127.0.0.1:{s.getsockname()[1]}"


@pytest.mark.parametrize("form,expect", [
    ("tls://127.0.0.1:8786", "tls:// needs"),
    ("http://127.0.0.1:8786", "is not a Dask scheduler's"),
    ("tcp://[::1", "malformed address"),
    ("tcp://127.0.0.1:99999", "not in 1..65535"),
    ("127.0.0.1:8786", "expected an address like"),
    ("silent", "no Dask handshake within 10 s"),
    ("http", "not a Dask scheduler (it sent 'HTTP/1.1 200 OK'"),
    ("garbage", "not a Dask scheduler"),
])
def test_every_bad_scheduler_is_one_line_in_bounded_time(tmp_path, form, expect):
    """A silent server hung the sweep over 600 s, a web server gave 'Unable to allocate
    3.07 EiB', tls://, http:// and tcp://[::1 tracebacks."""
    sock = None
    if "://" not in form and form != "127.0.0.1:8786":
        sock, form = _server(form)
    try:
        r = run("sweep", _tiny_sweep(tmp_path), "--out", tmp_path / "out", "--scheduler", form,
                timeout=120)
    finally:
        if sock is not None:
            sock.close()
    assert expect in one_line(r), r.stderr
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".*.lock"))


# ------------------------------------------------------------------------------ item 3
def _rt_with_a_stopped_supervisor(tmp_path: Path, *extra: str, stop_s: float = 3.0):
    """rt with a 64-row ring (the testing hook), its supervisor SIGSTOPped for ``stop_s`` once
    the log has 100 rows on disk (the issue stopped it 95 s against the 8192-row ring)."""
    import signal
    import time

    out = tmp_path / "st.csv"
    env = {**os.environ, "SPACEARM_RT_RING_ROWS": "64"}
    proc = subprocess.Popen([*SPACEARM, "rt", str(scenario(tmp_path, 10.0)), "--duration", "8",
                             "--out", str(out), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        t_end = time.time() + 120
        while time.time() < t_end:
            parts = part_files(tmp_path)
            if parts and parts[0].read_text().count("\n") > 100:
                break
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(stop_s)
        os.kill(proc.pid, signal.SIGCONT)
        o, e = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, o, e), out


def test_rt_whose_supervisor_falls_behind_fails_with_the_rows_lost(tmp_path):
    from spacearm.telemetry.runlog import read_run_log

    r, out = _rt_with_a_stopped_supervisor(tmp_path)
    line = one_line(r, 1)
    assert "log rows lost" in line, line
    log = read_run_log(out)  # the rows before the gap, contiguous, and the reason
    assert log.meta["status"] == "failed" and "log rows lost" in log.meta["reason"]
    assert len(log) >= 100 and np.allclose(np.diff(log.t), 0.01)


def test_rt_lockstep_never_loses_a_row(tmp_path):
    """In --lockstep 12,433 of 30,001 rows were kept, exit 0; now the tasks wait for the
    supervisor (back-pressure) and every row is in the log."""
    from spacearm.telemetry.runlog import read_run_log

    r, out = _rt_with_a_stopped_supervisor(tmp_path, "--lockstep")
    assert r.returncode in (0, 3), r.stderr
    log = read_run_log(out)
    assert log.meta["status"] in ("met", "missed") and len(log) == 801
    assert np.allclose(np.diff(log.t), 0.01)


def test_a_killed_resource_tracker_is_replaced_quietly(tmp_path):
    """Killing the resource tracker gave ~20 KeyError tracebacks; the run's segments and
    semaphores must still be released, also when the supervisor is then killed."""
    import signal
    import time

    import psutil

    for kill_supervisor in (False, True):
        pidfile = tmp_path / f"pids{kill_supervisor}.json"
        out = tmp_path / f"k{kill_supervisor}.csv"
        env = {**os.environ, "SPACEARM_RT_PIDS": str(pidfile)}
        proc = subprocess.Popen([*SPACEARM, "rt", str(scenario(tmp_path, 10.0)), "--duration",
                                 "6", "--out", str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
        try:
            t_end = time.time() + 120
            while time.time() < t_end:  # every task attached, rows reaching the log
                parts = sorted(tmp_path.glob(out.name + ".*.part"))
                if parts and parts[0].read_text().count("\n") > 50:
                    break
                time.sleep(0.02)
            trackers = [c for c in psutil.Process(proc.pid).children()
                        if "resource_tracker" in " ".join(c.cmdline())]
            assert len(trackers) == 1
            trackers[0].kill()
            if kill_supervisor:
                time.sleep(3.0)  # the supervisor notices within 2 s and starts a new one
                os.kill(proc.pid, signal.SIGKILL)
            o, e = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert "Traceback" not in e and "KeyError" not in e, e
        if not kill_supervisor:
            assert proc.returncode in (0, 3), e
            assert "relaunching" not in e
        info = json.loads(pidfile.read_text())
        t_end = time.time() + 30
        names = [Path("/dev/shm") / n for n in info["segments"]] + [
            Path("/dev/shm") / ("sem." + s.lstrip("/")) for s in info["semaphores"] if s]
        while any(p.exists() for p in names) and time.time() < t_end:
            time.sleep(0.1)
        assert not [p for p in names if p.exists()]


# ------------------------------------------------------------------------------ item 9
def _mesh_robot(root: Path) -> Path:
    """A package ``root/ws/src/my_robot`` deep enough that ``root/outside`` is not under any
    directory the URDF's resolution allows (its directory and 4 ancestors)."""
    from helpers.views import write_stl

    pkg = root / "ws" / "src" / "deep" / "my_robot"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    tri = [[[0, 0, 0], [1, 0, 0], [0, 1, 0]]]
    write_stl(pkg / "meshes" / "base.stl", tri)
    write_stl(pkg / "meshes" / "arm.stl", tri)
    out = root / "outside"
    out.mkdir()
    write_stl(out / "secret.stl", tri)
    (pkg / "meshes" / "link.stl").symlink_to(out / "secret.stl")   # a link out of them
    inert = ('<inertial><mass value="2"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" '
             'izz="1"/></inertial>')
    vis = "".join(f'<visual><geometry><mesh filename="{f}"/></geometry></visual>' for f in (
        "../meshes/arm.stl", "../meshes/link.stl", str(out / "secret.stl"),
        f"file://{out / 'secret.stl'}", "../../../../../outside/secret.stl"))
    urdf = pkg / "urdf" / "r.urdf"
    urdf.write_text(
        f'<robot name="m"><link name="base">{inert}<visual><geometry>'
        '<mesh filename="package://my_robot/meshes/base.stl"/></geometry></visual></link>'
        f'<link name="arm">{inert}{vis}</link>'
        '<joint name="j" type="revolute"><parent link="base"/><child link="arm"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        '</robot>')
    return urdf


def test_mesh_files_come_only_from_the_robots_directories(tmp_path):
    """/api/mesh served any .stl/.dae the URDF named, absolute paths and links included."""
    import http.client

    from helpers.fake_source import FakeSource

    from spacearm.model.robot import SpaceRobot
    from spacearm.model.scene import scene_for_robot
    from spacearm.monitor.server import MonitorServer
    from spacearm.monitor.view_api import ViewApi

    urdf = _mesh_robot(tmp_path)
    scene = scene_for_robot(SpaceRobot.from_urdf(urdf))
    assert sorted(p.name for p in scene.meshes) == ["arm.stl", "base.stl"]
    assert sum("not found under the robot's directories" in n for n in scene.notes) == 4
    srv = MonitorServer(FakeSource(), view=ViewApi([scene]))
    srv.start_in_thread()
    try:
        def get(i: int) -> int:
            c = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
            c.request("GET", f"/api/mesh/0/{i}", headers={
                "Host": f"127.0.0.1:{srv.port}", "Authorization": f"Bearer {srv.token}"})
            resp = c.getresponse()
            resp.read()
            c.close()
            return resp.status
        assert [get(i) for i in range(2)] == [200, 200]
        # swapped for a link out of the package after the scene was built: not served
        arm = scene.meshes[[p.name for p in scene.meshes].index("arm.stl")]
        arm.unlink()
        arm.symlink_to(tmp_path / "outside" / "secret.stl")
        assert get(scene.meshes.index(arm)) == 404
        assert get(7) == 404
    finally:
        srv.join()


def test_idle_and_half_open_connections_time_out_under_a_cap():
    """19,990 half-open connections were held ("Too many open files")."""
    import socket
    import time

    from helpers.fake_source import FakeSource

    from spacearm.monitor.server import Limits, MonitorServer

    srv = MonitorServer(FakeSource(), limits=Limits(max_connections=8, idle_s=1.0, body_s=0.5))
    srv.start_in_thread()
    socks = []
    try:
        for _ in range(20):  # half-open: a request line and no end of the headers
            s = socket.create_connection(("127.0.0.1", srv.port), timeout=5)
            s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1")
            socks.append(s)

        def closed(s: socket.socket) -> bool:
            s.setblocking(False)
            try:
                return s.recv(64) == b""
            except BlockingIOError:
                return False
            except ConnectionResetError:
                return True

        time.sleep(0.3)
        assert sum(closed(s) for s in socks) >= 12  # over the cap: closed at once
        t_end = time.time() + 30
        while not all(closed(s) for s in socks) and time.time() < t_end:
            time.sleep(0.1)
        assert all(closed(s) for s in socks)  # the rest after the idle time
        # a body that trickles in: 408, not held
        s = socket.create_connection(("127.0.0.1", srv.port), timeout=10)
        s.sendall(f"POST /api/params HTTP/1.1\r\nHost: 127.0.0.1:{srv.port}\r\n"
                  f"Authorization: Bearer {srv.token}\r\nContent-Type: application/json\r\n"
                  f"Content-Length: 100\r\n\r\n{{".encode())
        assert b" 408 " in s.recv(4096).split(b"\r\n")[0] + b" "
        s.close()
        import http.client

        c = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=5)  # still serving
        c.request("GET", "/api/status", headers={"Host": f"127.0.0.1:{srv.port}",
                                                 "Authorization": f"Bearer {srv.token}"})
        assert c.getresponse().status == 200
        c.close()
    finally:
        for s in socks:
            s.close()
        srv.join()


def test_an_output_that_is_not_a_regular_file_is_refused(tmp_path):
    """``--stats /dev/null`` as root would have replaced the device node with a file: the
    same for a FIFO here (harmless to try)."""
    import stat

    fifo = tmp_path / "s.json"
    os.mkfifo(fifo)
    r = run("rt", scenario(tmp_path), "--lockstep", "--stats", fifo)
    assert "not a regular file" in one_line(r)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
