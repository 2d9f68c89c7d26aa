"""Issue 14: no false success, no orphans, no half-written files, bounded resources, a watchdog.

The disk-full tests mount a small tmpfs (root only; skipped with the reason otherwise) and
unmount it afterwards; where the size estimate would refuse the run up front, the disk is
filled by the test once the run has started writing.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from spacearm.errors import InputError
from spacearm.telemetry.outputs import OutputError, check_output, write_text
from spacearm.telemetry.runlog import read_run_log

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "scenarios" / "paper-example1.toml"
SPACEARM = [sys.executable, "-m", "spacearm"]


def scenario(tmp_path: Path, duration: float = 2.0, extra: str = "", name: str = "s.toml"
             ) -> Path:
    text = EX1.read_text().replace("duration_s = 10.0", f"duration_s = {duration}")
    text = text.replace("ramp_s = 2.0", f"ramp_s = {min(duration / 4, 2.0)}")
    p = tmp_path / name
    p.write_text(text + extra)
    return p


def run(*args, timeout=300, env=None, **kw):
    return subprocess.run([*SPACEARM, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, **kw)


def part_of(path: Path) -> Path:
    """The temporary file a writer of ``path`` has made (``NAME.TAG.part``, one per writer),
    or a name that does not exist while there is none."""
    found = sorted(path.parent.glob(path.name + ".*.part"))
    return found[0] if found else path.with_name(path.name + ".none.part")


def one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if ln.startswith("spacearm:")]
    assert "Traceback" not in stderr, stderr
    assert lines, stderr
    return lines[-1]


# ------------------------------------------------------------------------------ a small disk
@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of a given size at tmp_path/disk (root only), unmounted afterwards."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    mounted: list[Path] = []

    def make(size: str) -> Path:
        d = tmp_path / f"disk{len(mounted)}"
        d.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs: {r.stderr.strip()}")
        mounted.append(d)
        return d

    yield make
    for d in mounted:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


def fill(disk: Path) -> None:
    """Write a filler file until the disk is full."""
    with open(disk / "filler", "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError:
            pass


def fill_when(path: Path, disk: Path, timeout: float = 120,
              nonempty: bool = False, rows_in: Path | None = None) -> threading.Thread:
    """Fill ``disk`` as soon as the ``.part`` file of ``path`` exists (the run has started
    writing); ``nonempty``: once it has bytes on disk (a recording's header, flushed at its
    start: filling before that is a full disk at start, refused with exit 2, not the disk
    filling during the run); ``rows_in``: and once that run log's ``.part`` has data rows (the
    run itself is under way, so every output was opened before the disk fills)."""
    def ready() -> bool:
        try:
            if rows_in is not None and part_of(rows_in).read_text().count("\n") < 3:
                return False
            part = part_of(path)
            return part.stat().st_size > 0 if nonempty else part.exists()
        except OSError:
            return False

    def go() -> None:
        t_end = time.time() + timeout
        while not ready() and time.time() < t_end:
            time.sleep(0.01)
        fill(disk)
    th = threading.Thread(target=go, daemon=True)
    th.start()
    return th


# ------------------------------------------------------------------------------ item 3
@pytest.mark.parametrize("cmd", [["plan"], ["simulate", "--dynamic"]])
def test_run_on_a_disk_that_fills_keeps_the_part_files_and_fails(tmp_path, small_disk, cmd):
    disk = small_disk("16M")
    scen = scenario(tmp_path, 60.0)
    out = disk / "run.csv"
    th = fill_when(out, disk)
    r = run(*cmd, scen, "--out", out)
    th.join(5)
    assert r.returncode == 1, r.stderr
    line = one_line(r.stderr)
    assert "run.csv" in line and "No space left on device" in line
    assert not out.exists() and not out.with_suffix(".json").exists()
    assert part_of(out).exists() and str(part_of(out)) in line


def test_run_log_writer_on_a_full_disk(tmp_path, small_disk):
    from spacearm.config.scenario import load_scenario
    from spacearm.runners.plan import open_run_log

    disk = small_disk("64k")
    scen = load_scenario(scenario(tmp_path))
    robot = scen.build_robot()
    w = open_run_log(disk / "r.csv", robot, scen, dynamic=False, meta={})
    row = np.full(len(w.columns), 0.123456789012345678)
    with pytest.raises(OutputError, match="No space left on device"):
        for _ in range(100_000):
            w.write_row(row)
    with pytest.raises(OutputError, match=r"r\.csv\.[0-9a-f]{8}\.part"):
        w.close("completed")
    assert not (disk / "r.csv").exists() and part_of(disk / "r.csv").exists()


def test_write_text_and_mcap_and_export_on_a_full_disk(tmp_path, small_disk):
    from spacearm.telemetry.mcap import McapRecorder, export_mcap

    disk = small_disk("64k")
    fill(disk)
    with pytest.raises(OutputError, match=r"s\.json: cannot write the statistics"):
        write_text(disk / "s.json", "x" * 100_000, "the statistics")
    assert not (disk / "s.json").exists()
    (disk / "filler").unlink()
    rec = McapRecorder(disk / "r.mcap", ["t", "a"], {"name": "x"}, batch_seconds=0.0,
                       flush_interval=0.0)
    rng = np.random.default_rng(0)
    with pytest.raises(OutputError, match=r"r\.mcap: cannot write the recording"):
        for i in range(100_000):
            rec.add_rows(np.column_stack([np.full(50, float(i)), rng.normal(size=50)]))
    rec.close()  # nothing more happens
    assert not (disk / "r.mcap").exists() and part_of(disk / "r.mcap").exists()
    # a complete recording elsewhere, exported onto the full disk
    good = tmp_path / "g.mcap"
    with McapRecorder(good, ["t", "a"], {"name": "x"}) as rec:
        rec.add_rows(np.column_stack([np.arange(5000.0), rng.normal(size=5000)]))
    with pytest.raises(OutputError, match=r"x\.csv: cannot write the export"):
        export_mcap(good, "csv", disk / "x.csv")
    assert not (disk / "x.csv").exists()


def test_existing_log_is_never_replaced_by_an_empty_one(tmp_path):
    from spacearm.config.scenario import load_scenario
    from spacearm.runners.plan import open_run_log

    out = tmp_path / "rt.csv"
    out.write_text("old\n")
    scen = load_scenario(scenario(tmp_path))
    w = open_run_log(out, scen.build_robot(), scen, dynamic=True, meta={})
    w.close("failed", "died during start-up")
    assert w.discarded and out.read_text() == "old\n"
    assert not part_of(out).exists()


# ------------------------------------------------------------------------------ item 1
def test_rt_recording_on_a_disk_that_fills_fails_the_run(tmp_path, small_disk):
    disk = small_disk("3M")
    scen = scenario(tmp_path, 20.0)
    rec = disk / "run.mcap"
    th = fill_when(rec, disk, nonempty=True, rows_in=tmp_path / "r.csv")
    r = run("rt", scen, "--duration", 10, "--out", tmp_path / "r.csv", "--record", rec)
    th.join(5)
    assert r.returncode == 1, (r.stdout, r.stderr)
    line = one_line(r.stderr)
    assert "run.mcap" in line and "No space left on device" in line, line
    assert not rec.exists()
    lg = read_run_log(tmp_path / "r.csv")  # the log so far is kept, and says why
    assert lg.meta["status"] == "failed" and "run.mcap" in lg.meta["reason"]


def test_served_monitor_recording_on_a_disk_that_fills_fails_the_run(tmp_path, small_disk):
    disk = small_disk("3M")
    rec = disk / "run.mcap"
    th = fill_when(rec, disk, nonempty=True, rows_in=tmp_path / "r.csv")
    proc = subprocess.Popen([*SPACEARM, "rt", str(scenario(tmp_path, 20.0)), "--duration",
                             "10", "--monitor", "--record", str(rec),
                             "--out", str(tmp_path / "r.csv")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.time() + 120
        for line in proc.stdout:  # the run ends; the page keeps serving until SIGTERM
            if "keeps serving" in line or time.time() > t_end:
                break
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    th.join(5)
    assert proc.returncode == 1, err
    line = one_line(err)
    assert "run.mcap" in line and "No space left on device" in line, line
    assert not rec.exists()


def test_monitor_port_in_use_is_refused_before_the_run(tmp_path):
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(1)
    port = sock.getsockname()[1]
    out = tmp_path / "rt.csv"
    out.write_text("old\n")
    try:
        t0 = time.monotonic()
        r = run("rt", scenario(tmp_path), "--monitor", "--port", port, "--out", out,
                "--record", tmp_path / "r.mcap")
        elapsed = time.monotonic() - t0
    finally:
        sock.close()
    assert r.returncode == 2, r.stderr
    assert f"--port {port}" in one_line(r.stderr)
    assert out.read_text() == "old\n" and not (tmp_path / "r.mcap").exists()
    assert elapsed < 60  # nothing was started


# ------------------------------------------------------------------------------ item 2
def _session_pids(sid: int) -> list[int]:
    out = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            stat = (p / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[3]) == sid and fields[0] != "Z":
            out.append(int(p.name))
    return out


@pytest.mark.parametrize("monitor", [False, True])
def test_kill_9_of_the_supervisor_leaves_nothing(tmp_path, monitor):
    pidfile = tmp_path / "pids.json"
    env = {**os.environ, "SPACEARM_RT_PIDS": str(pidfile)}
    extra = ["--monitor", "--record", str(tmp_path / "r.mcap")] if monitor else []
    proc = subprocess.Popen([*SPACEARM, "rt", str(scenario(tmp_path, 30.0)), "--duration",
                             "30", "--out", str(tmp_path / "r.csv"), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    try:
        t_end = time.time() + 120
        while not pidfile.exists() and time.time() < t_end:
            time.sleep(0.05)
        assert pidfile.exists()
        time.sleep(1.0)
        pids = json.loads(pidfile.read_text())
        assert len(_session_pids(proc.pid)) >= 5
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        time.sleep(2.0)
        left = _session_pids(proc.pid)
        assert not left, [Path(f"/proc/{p}/cmdline").read_bytes() for p in left]
        shm = set(os.listdir("/dev/shm"))
        assert not {s for s in pids["segments"]} & shm
        assert not {f"sem.{s.lstrip('/')}" for s in pids["semaphores"] if s} & shm
    finally:
        for p in _session_pids(proc.pid):
            os.kill(p, signal.SIGKILL)


# ------------------------------------------------------------------------------ item 4
def test_absurd_durations_are_refused_at_once(tmp_path):
    r = run("plan", scenario(tmp_path, 1e9), "--out", tmp_path / "x.csv")
    assert r.returncode == 2 and "task.duration_s" in one_line(r.stderr)
    r = run("rt", scenario(tmp_path), "--duration", "1e9")
    assert r.returncode == 2 and "--duration" in one_line(r.stderr)
    # within every range, yet 1e10 rows: refused for its size, saying what it needs
    big = scenario(tmp_path, 1e5, name="big.toml").read_text().replace(
        "dt_s = 0.01", "dt_s = 1e-5")
    (tmp_path / "big.toml").write_text(big)
    r = run("plan", tmp_path / "big.toml", "--out", tmp_path / "x.csv")
    assert r.returncode == 2
    assert re.search(r"would need about .* of disk, .* is free there", one_line(r.stderr))
    assert not list(tmp_path.glob("x.*"))


def _vmlck_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(("VmLck:",)):
            return int(line.split()[1])
    return 0


def _task_memory(tmp_path: Path, duration: float) -> int:
    pidfile = tmp_path / f"pids{duration:g}.json"
    env = {**os.environ, "SPACEARM_RT_PIDS": str(pidfile)}
    proc = subprocess.Popen([*SPACEARM, "rt", str(scenario(tmp_path)), "--duration",
                             str(duration)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env)
    try:
        t_end = time.time() + 120
        while not pidfile.exists() and time.time() < t_end:
            time.sleep(0.05)
        time.sleep(1.0)
        pid = json.loads(pidfile.read_text())["dynamics"]
        return _vmlck_kb(pid)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(30)


def test_rt_task_memory_does_not_grow_with_the_duration(tmp_path):
    short = _task_memory(tmp_path, 2.0)
    if short == 0:
        pytest.skip("mlockall refused here: no locked memory to compare")
    long = _task_memory(tmp_path, 1e5)  # 1e8 ticks: 800 MB per array before the fix
    assert long - short < 16 * 1024, (short, long)


# ------------------------------------------------------------------------------ item 5, 6
def test_every_output_path_is_checked_before_the_run(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    scen = scenario(tmp_path, 1.0)
    for args in (["rt", scen, "--stats", f / "s.json"],
                 ["rt", scen, "--record", f / "r.mcap"],
                 ["plan", scen, "--out", f / "r.csv"],
                 ["plan", scen, "--out", tmp_path]):
        t0 = time.monotonic()
        r = run(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert "afile" in one_line(r.stderr) or str(tmp_path) in one_line(r.stderr)
        assert time.monotonic() - t0 < 120
    # a missing directory is created, as for --out
    r = run("rt", scen, "--lockstep", "--stats", tmp_path / "nodir" / "x" / "s.json")
    st = json.loads((tmp_path / "nodir" / "x" / "s.json").read_text())
    assert st["status"] in ("met", "missed") and r.returncode == {"met": 0, "missed": 3}[
        st["status"]], r.stderr


def test_export_to_an_impossible_path_is_one_line(tmp_path):
    from spacearm.telemetry.mcap import McapRecorder

    good = tmp_path / "g.mcap"
    with McapRecorder(good, ["t"], {"name": "x"}) as rec:
        rec.add_rows(np.arange(10.0).reshape(-1, 1))
    (tmp_path / "afile").write_text("x")
    r = run("export", good, "--to", "csv", "--out", tmp_path / "afile" / "dir" / "x.csv")
    assert r.returncode == 2 and "afile" in one_line(r.stderr)
    r = run("export", tmp_path / "missing.mcap", "--to", "csv")
    assert r.returncode == 2 and "missing.mcap" in one_line(r.stderr)


def test_parquet_without_pyarrow_is_refused_first(tmp_path):
    fake = tmp_path / "nopyarrow" / "pyarrow"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('no pyarrow here')\n")
    env = {**os.environ, "PYTHONPATH": str(fake.parent)}
    out = tmp_path / "r.csv"
    for cmd in (["plan", scenario(tmp_path), "--out", out, "--parquet"],
                ["rt", scenario(tmp_path), "--lockstep", "--out", out, "--parquet"]):
        r = run(*cmd, env=env)
        assert r.returncode == 2 and "pyarrow" in one_line(r.stderr), r.stderr
        assert not out.exists() and not part_of(out).exists()


def test_duplicate_joint_urdf_is_one_line(tmp_path):
    from helpers.robotgen import random_robot_urdf

    u = tmp_path / "dup.urdf"
    u.write_text(random_robot_urdf(1, 3).replace('name="joint2"', 'name="joint1"'))
    r = run("robot", "info", "--urdf", u)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "duplicate joint names ['joint1']" in r.stderr


def test_two_branch_urdf_locks_the_other_chain_with_a_note(tmp_path):
    """A second chain on the base no longer stops the load (issue 10): the longest chain is
    the arm, the other one's joint is locked at 0 and the note names it."""
    from helpers.robotgen import random_robot_urdf

    extra = ('<link name="b2"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" '
             'izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="bj" '
             'type="revolute"><parent link="base_link"/><child link="b2"/><axis xyz="0 0 1"/>'
             '<limit effort="10" velocity="1" lower="-1" upper="1"/></joint></robot>')
    u = tmp_path / "two.urdf"
    u.write_text(random_robot_urdf(1, 3).replace("</robot>", extra))
    r = run("robot", "info", "--urdf", u)
    assert r.returncode == 0, r.stderr
    assert "joint 'bj' (revolute) is off the arm's chain" in r.stdout and "dof             3" \
        in r.stdout


def test_few_joints_warn_with_the_rank(tmp_path):
    from helpers.robotgen import random_robot_urdf

    (tmp_path / "r3.urdf").write_text(random_robot_urdf(1, 3))
    s = scenario(tmp_path, 1.0).read_text().replace('builtin = "zhou2017"', 'urdf = "r3.urdf"')
    s = re.sub(r"q0_deg = \[.*\]\n", "", s)
    (tmp_path / "r3.toml").write_text(s)
    # (not --out r3.csv: its URDF copy, the tidied arm, would replace r3.urdf: refused)
    r = run("plan", tmp_path / "r3.toml", "--out", tmp_path / "run.csv")
    assert r.returncode in (0, 1, 3), r.stderr  # it runs (met, missed or failed)
    assert "warning:" in r.stderr and "rank at most 3 < 6" in r.stderr


# ------------------------------------------------------------------------------ item 7
@pytest.mark.parametrize("cmd", [["plan"], ["simulate", "--dynamic"]])
def test_sigterm_keeps_the_log_as_interrupted(tmp_path, cmd):
    out = tmp_path / "r.csv"
    proc = subprocess.Popen([*SPACEARM, cmd[0], str(scenario(tmp_path, 600.0)), *cmd[1:],
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    t_end = time.time() + 120
    while not (part_of(out).exists() and part_of(out).stat().st_size > 50_000) \
            and time.time() < t_end:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    lg = read_run_log(out)
    assert lg.meta["status"] == "interrupted" and "SIGTERM" in lg.meta["reason"]
    assert len(lg) > 10


# ------------------------------------------------------------------------------ item 8
@pytest.mark.parametrize("table,line,key", [
    ("task", "ee_displacement_mm = [1e300, 0.0, 0.0]", "task.ee_displacement_mm"),
    ("robot", "q0_deg = [1e300, -90, 0, 0, 0, 0, 0]", "robot.q0_deg"),
    ("robot", "ee_offset_m = [1e300, 0.0, 0.0]", "robot.ee_offset_m"),
    ("planner", "sigma0 = 1e300", "planner.sigma0"),
    ("planner", "dt_s = 1e-9", "planner.dt_s"),
])
def test_absurd_finite_values_are_refused(tmp_path, table, line, key):
    text = scenario(tmp_path).read_text()
    k = line.split(" = ")[0]
    text = re.sub(rf"(?m)^{k} = .*\n", "", text)
    text = text.replace(f"[{table}]\n", f"[{table}]\n{line}\n")
    p = tmp_path / "bad.toml"
    p.write_text(text)
    r = run("plan", p, "--out", tmp_path / "x.csv")
    assert r.returncode == 2, r.stderr
    assert key in one_line(r.stderr) and "physical range" in one_line(r.stderr)


def test_docs_list_the_ranges_of_the_code():
    from spacearm.config.ranges import markdown_table

    doc = (ROOT / "docs" / "scenario.md").read_text()
    m = re.search(r"<!-- ranges:begin -->\n(.*?)\n<!-- ranges:end -->", doc, re.S)
    assert m, "docs/scenario.md has no generated ranges table"
    assert m.group(1).strip() == markdown_table().strip(), \
        "docs/scenario.md ranges differ: paste spacearm.config.ranges.markdown_table()"


def test_every_scenario_number_has_a_range():
    from spacearm.config import scenario as S
    from spacearm.config.ranges import RANGES

    numeric = {"robot": S._ROBOT_KEYS, "task": S._TASK_KEYS, "planner": S._PLANNER_KEYS,
               "simulation": S._SIM_KEYS, "servo": S._SERVO_KEYS, "plant": S._PLANT_KEYS}
    not_numbers = {"plant.links", "robot.builtin", "robot.urdf", "robot.base_link", "robot.ee_link",
                   "robot.ee_links",
                   "task.reactionless", "planner.algorithm", "planner.inverse",
                   "simulation.integrator", "simulation.kinematic", "simulation.on_stall",
                   "robot.on_joint_limit", "robot.ignore_collisions", "planner.ee_path",
                   "planner.objective", "planner.collision_avoidance_keeps"}
    for table, keys in numeric.items():
        for k in keys:
            name = f"{table}.{k}"
            assert name in RANGES or name in not_numbers, name


# ------------------------------------------------------------------------------ item 9
def _bus_source():
    from spacearm.config.scenario import load_scenario
    from spacearm.control.servo_stability import effective_inertia
    from spacearm.rt.bus_source import BusSource
    from spacearm.runners.tasks import default_params
    from spacearm.telemetry.bus import PROC_NAMES, STATS_FIELDS, Bus, BusLayout

    scen = load_scenario(EX1)
    robot = scen.build_robot()
    bus = Bus(BusLayout.for_joints(robot.n, ring_rows=16))
    bus.set_params(default_params(scen))
    servo = {"kp": list(scen.servo.kp), "kd": list(scen.servo.kd),
             "inertia": list(effective_inertia(robot)), "dt": 1 / scen.servo.rate_hz,
             "lag_s": scen.servo.lag_s, "joints": list(robot.joint_names)}
    stats = np.zeros((len(PROC_NAMES), STATS_FIELDS))
    return BusSource(bus, stats, scen.to_dict(), 1e-3, servo=servo), bus


def test_fault_reason_reaches_the_monitor_status():
    from spacearm.runners.tasks import FAULT_NONFINITE
    from spacearm.telemetry.bus import FAULT, FAULT_TASK, STOP

    src, bus = _bus_source()
    assert src.status()["reason"] == ""
    bus.dyn_t[0] = 1.25
    bus.control[FAULT], bus.control[FAULT_TASK], bus.control[STOP] = FAULT_NONFINITE, 1, 1
    st = src.status()
    assert st["state"] == "failed"
    assert st["reason"] == "t=1.250 s: dynamics task: non-finite state (NaN or inf)"


def test_unstable_servo_gains_are_refused_with_why():
    src, _ = _bus_source()
    why = src.check_params({"servo_kp_scale": 10.0, "servo_kd_scale": 0.01})
    assert why and "discrete stability limit" in why and "spectral radius" in why
    assert src.check_params({"servo_kp_scale": 2.0}) is None
    assert src.check_params({"k_ee": 3.0}) is None


def test_unstable_servo_gains_422_and_nested_json_400():
    import urllib.error
    import urllib.request

    from spacearm.monitor.server import MonitorServer

    src, _ = _bus_source()
    srv = MonitorServer(src)
    srv.start_in_thread()
    try:
        def post(body: bytes) -> tuple[int, dict]:
            req = urllib.request.Request(
                srv.base_url + "/api/params", data=body, method="POST",
                headers={"Content-Type": "application/json",
                         "Authorization": f"Bearer {srv.token}"})
            try:
                with urllib.request.urlopen(req, timeout=10) as resp:
                    return resp.status, json.loads(resp.read())
            except urllib.error.HTTPError as e:
                return e.code, json.loads(e.read())
        code, body = post(b'{"servo_kp_scale": 10, "servo_kd_scale": 0.01}')
        assert code == 422 and "stability limit" in body["error"]
        code, body = post(b"[" * 5000 + b"]" * 5000)
        assert code == 400, body
        code, body = post(b'{"servo_kp_scale": 2}')
        assert code == 200 and body["ok"]
    finally:
        srv.join()


# ------------------------------------------------------------------------------ item 10, 11
def _rt_with_a_stopped_task(tmp_path: Path, *extra: str) -> tuple[subprocess.CompletedProcess,
                                                                    dict]:
    pidfile = tmp_path / "pids.json"
    stats = tmp_path / "s.json"
    env = {**os.environ, "SPACEARM_RT_PIDS": str(pidfile)}
    proc = subprocess.Popen([*SPACEARM, "rt", str(scenario(tmp_path, 8.0)), "--stats",
                             str(stats), "--out", str(tmp_path / "r.csv"), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    t_end = time.time() + 120
    def rows_on_disk() -> bool:
        try:
            return part_of(tmp_path / "r.csv").stat().st_size > 20_000
        except OSError:
            return False
    while not (pidfile.exists() and rows_on_disk()) \
            and time.time() < t_end:  # running, rows reaching the log
        time.sleep(0.05)
    victim = json.loads(pidfile.read_text())["central"]
    os.kill(victim, signal.SIGSTOP)
    time.sleep(3.0)
    with contextlib.suppress(ProcessLookupError):  # --on-stall stop: already killed
        os.kill(victim, signal.SIGCONT)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), \
        json.loads(stats.read_text())


def test_a_stalled_task_fails_the_run_naming_it(tmp_path):
    r, s = _rt_with_a_stopped_task(tmp_path)
    assert r.returncode == 1, (r.stdout, r.stderr)
    line = one_line(r.stderr)
    assert "central task" in line and "stalled" in line and re.search(r"t=\d+\.\d+ s", line)
    assert s["status"] == "failed" and s["stalls"] == 1
    assert s["stall_events"][0]["task"] == "central"
    assert read_run_log(tmp_path / "r.csv").meta["status"] == "failed"


def test_on_stall_continue_counts_and_reports(tmp_path):
    r, s = _rt_with_a_stopped_task(tmp_path, "--on-stall", "continue", "--stall-misses", "5")
    # the run goes on to its end, and a stalled run never exits 0 (issue 17)
    assert r.returncode == 1, r.stderr
    assert s["stalls"] >= 1 and s["stall_events"][0]["task"] == "central"
    assert s["status"] == "failed" and "stall(s) of 5 consecutive missed deadlines" in s["reason"]
    assert {e["task"] for e in s["stall_events"]} == {"central"}  # the clock was never late
    assert s["cycles"] >= 790  # it ran to its end (8 s at 100 Hz)
    assert "stall" in r.stdout
    # the machine's share of the lateness is in the statistics
    m = s["machine"]
    for key in ("steal_s", "cgroup_throttled_periods", "rt_runtime_us"):
        assert key in m
    for name in ("clock", "dynamics", "central", "joint"):
        assert "involuntary_switches" in s["tasks"][name]["machine"]


def test_check_output_refuses_a_path_under_a_file(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(InputError, match="is not a directory"):
        check_output(tmp_path / "f" / "x.json", "--stats")
    assert check_output(tmp_path / "a" / "b" / "x.json", "--stats") is not None
    assert (tmp_path / "a" / "b").is_dir()


def test_another_real_time_run_is_named_in_the_machine_statistics(tmp_path):
    """Two runs on one CPU at one priority delay each other without steal or preemption:
    the statistics name the other run's real-time processes."""
    stats = tmp_path / "a.json"
    a = subprocess.Popen([*SPACEARM, "rt", str(scenario(tmp_path, 10.0)), "--duration", "8",
                          "--stats", str(stats), "--on-stall", "continue"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.0)
    b = run("rt", scenario(tmp_path, 3.0, name="b.toml"), "--duration", "3", "--on-stall",
            "continue")
    # each ends with its verdict (the competition may stall them: never exit 0 then)
    assert a.wait(120) in (0, 1, 3) and b.returncode in (0, 1, 3), b.stderr
    s = json.loads(stats.read_text())
    if s["policy"] != "SCHED_FIFO":
        pytest.skip("SCHED_FIFO not granted here: no real-time competitor to see")
    m = s["machine"]
    assert m["foreign_rt_processes"] >= 3, m
    assert {e["policy"] for e in m["foreign_rt"]} == {"SCHED_FIFO"}
