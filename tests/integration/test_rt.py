"""The real-time executive: lock-step equals offline, faults, signals, stats, bus layout."""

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

from spacearm.telemetry.bus import PARAM_NAMES, Bus, BusLayout
from spacearm.telemetry.runlog import read_run_log

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "scenarios" / "paper-example1.toml"
SPACEARM = [sys.executable, "-m", "spacearm"]


def shm_entries(supervisor: int | None = None) -> set[str]:
    """spacearm's shared-memory segments: of one supervisor's run (by the pid in their names),
    else those whose creating process is gone (left behind).

    Names are ``spacearm-<pid>-<token>-<what>``; a segment of a live process (another run on
    a shared machine, say) is not a leak."""
    if supervisor is not None:
        tag = f"spacearm-{supervisor}-"
        return {p.name for p in Path("/dev/shm").iterdir() if p.name.startswith(tag)}
    out = set()
    for p in Path("/dev/shm").iterdir():
        if "spacearm" not in p.name:
            continue
        parts = p.name.split("-")
        if len(parts) > 1 and parts[1].isdigit() and Path(f"/proc/{parts[1]}").exists():
            continue
        out.add(p.name)
    return out


def short_scenario(tmp_path: Path, duration: float = 2.0) -> Path:
    text = EX1.read_text().replace("duration_s = 10.0", f"duration_s = {duration}")
    text = text.replace("ramp_s = 2.0", f"ramp_s = {duration / 4}")
    p = tmp_path / "short.toml"
    p.write_text(text)
    assert f"duration_s = {duration}" in text
    return p


@pytest.mark.parametrize("alg", (None, "optimal"))
def test_lockstep_equals_offline_value_for_value(tmp_path, alg):
    scen = short_scenario(tmp_path)
    off, lock = tmp_path / "off.csv", tmp_path / "lock.csv"
    over = [] if alg is None else ["--algorithm", alg]
    o = subprocess.run([*SPACEARM, "simulate", str(scen), "--dynamic", "--out", str(off),
                        *over], capture_output=True, timeout=300)
    r = subprocess.run([*SPACEARM, "rt", str(scen), "--lockstep", "--out", str(lock),
                        "--stats", str(tmp_path / "s.json"), *over], capture_output=True,
                       text=True, timeout=300)
    a, b = read_run_log(off), read_run_log(lock)
    # the same verdict and exit status (TP-RNS misses Example 1's end-effector target: 3)
    assert a.meta["status"] == b.meta["status"] and a.meta["reason"] == b.meta["reason"]
    assert r.returncode == o.returncode == {"met": 0, "missed": 3}[b.meta["status"]], r.stderr
    assert a.columns == b.columns
    assert a.data.shape == b.data.shape
    assert np.array_equal(a.data, b.data)  # bit for bit
    assert b.meta["status"] in ("met", "missed")
    if alg == "optimal":  # the solve is recorded, and the run meets both targets
        assert b.meta["optimal"]["success"] is True
        assert b.meta["summary"]["target_attitude_error_deg"] < 0.1
        assert b.meta["summary"]["target_ee_error_mm"] < 2.0


def test_clocked_run_stats_schema_and_log(tmp_path):
    scen = short_scenario(tmp_path, 1.0)
    stats, out = tmp_path / "s.json", tmp_path / "rt.csv"
    pidfile = tmp_path / "pids.json"
    r = subprocess.run([*SPACEARM, "rt", str(scen), "--stats", str(stats), "--out", str(out)],
                       capture_output=True, text=True, timeout=300,
                       env={**os.environ, "SPACEARM_RT_PIDS": str(pidfile)})
    pids = json.loads(pidfile.read_text())
    s = json.loads(stats.read_text())
    assert r.returncode == {"met": 0, "missed": 3, "failed": 1}[s["status"]], r.stderr
    assert s["status"] in ("met", "missed") or "stall" in s["reason"]  # a loaded machine
    for key in ("rate_hz", "cycles", "misses", "policy", "tasks"):
        assert key in s
    assert s["rate_hz"] == 100.0 and s["cycles"] == 101
    assert set(s["tasks"]) == {"clock", "dynamics", "central", "joint"}
    for name in ("dynamics", "central", "joint"):
        t = s["tasks"][name]
        for key in ("p50_us", "p99_us", "max_us", "lateness_p50_us", "lateness_p99_us",
                    "lateness_max_us"):
            assert np.isfinite(t[key]) and t[key] >= 0 or key.startswith("lateness")
        assert t["p50_us"] <= t["p99_us"] <= t["max_us"]
    assert "lateness_p99_us" in s["tasks"]["clock"]
    assert s["policy"] in ("SCHED_FIFO", "SCHED_OTHER", "mixed")
    lg = read_run_log(out)
    assert len(lg.t) == 101 and lg.meta["status"] in ("met", "missed")
    # the momentum check of the offline logs: zero total momentum on every row, relative to
    # the momentum the arm's motion carries (MuJoCo's measure, at the fastest row)
    import mujoco
    from helpers.mjharness import arm_momentum_scale, mujoco_model_from_urdf, set_state

    mj = mujoco_model_from_urdf((out.parent / lg.meta["robot_urdf"]).read_text())
    data = mujoco.MjData(mj)
    k = int(np.argmax(np.abs(lg.dq).max(axis=1)))
    set_state(mj, data, {"base_pos_world": lg.base_pos[k], "base_quat_wxyz": lg.base_quat[k],
                         "base_vel_world": lg.base_vel[k], "base_omega_world": lg.base_omega[k],
                         "q": lg.q[k], "dq": lg.dq[k]})
    scale = arm_momentum_scale(mj, data)
    mom = np.column_stack([lg.col(f"mom_{a}_{x}") for a in "PL" for x in "xyz"])
    assert np.abs(mom).max() <= 1e-9 * scale, (np.abs(mom).max(), scale)
    # same data as the offline run: the hand-offs fix the order
    off = tmp_path / "off.csv"
    o = subprocess.run([*SPACEARM, "simulate", str(scen), "--dynamic", "--out", str(off)],
                       capture_output=True, timeout=300)
    assert o.returncode == {"met": 0, "missed": 3}[lg.meta["status"]]
    assert np.array_equal(read_run_log(off).data, lg.data)
    assert not shm_entries(pids["supervisor"])


def _start_and_wait_for_pids(tmp_path: Path, extra=()):
    scen = short_scenario(tmp_path, 20.0)
    pids = tmp_path / "pids.json"
    out = tmp_path / "rt.csv"
    env = {**os.environ, "SPACEARM_RT_PIDS": str(pids)}
    proc = subprocess.Popen([*SPACEARM, "rt", str(scen), "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    t_end = time.time() + 120
    while not pids.exists() and time.time() < t_end:
        time.sleep(0.05)
    assert pids.exists()
    while time.time() < t_end:  # let it run until rows reach the log file
        parts = list(out.parent.glob(out.name + ".*.part"))
        if parts and parts[0].stat().st_size > 20_000:
            break
        time.sleep(0.05)
    return proc, json.loads(pids.read_text()), out


@pytest.mark.parametrize("victim", ["central", "dynamics"])
def test_killed_task_stops_the_run_and_keeps_the_log(tmp_path, victim):
    proc, pids, out = _start_and_wait_for_pids(tmp_path)
    t_kill = time.time()
    os.kill(pids[victim], signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode not in (0, None)
    assert f"{victim} task" in stderr, stderr
    for name, pid in pids.items():  # every other task is gone too
        assert not Path(f"/proc/{pid}").exists() or _zombie(pid), name
    assert time.time() - t_kill < 10
    lg = read_run_log(out)
    assert lg.meta["status"] == "failed" and victim in lg.meta["reason"]
    assert len(lg.t) > 10
    assert not shm_entries(pids["supervisor"])


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"
    except OSError:
        return True


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_shuts_down_cleanly(tmp_path, sig):
    proc, pids, out = _start_and_wait_for_pids(tmp_path)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode != 0
    lg = read_run_log(out)
    assert lg.meta["status"] == "interrupted"
    assert len(lg.t) > 10
    assert not shm_entries(pids["supervisor"])
    for pid in pids.values():
        assert not Path(f"/proc/{pid}").exists() or _zombie(pid)


def test_bus_layout_round_trips():
    layout = BusLayout.for_joints(7, ring_rows=16)
    bus = Bus(layout)
    bus.x[:] = np.arange(layout.state_size)
    bus.tau[:] = -np.arange(7)
    bus.set_params({k: i + 0.5 for i, k in enumerate(PARAM_NAMES)})
    for i in range(20):
        bus.push_row(np.full(layout.row_width, float(i)))
    other = Bus(layout, bus.a.data, create=False)  # a second view of the same memory
    np.testing.assert_array_equal(other.x, np.arange(layout.state_size))
    np.testing.assert_array_equal(other.tau, -np.arange(7))
    assert other.get_params() == {k: i + 0.5 for i, k in enumerate(PARAM_NAMES)}
    rows, head, lost = other.rows_since(0)
    assert head == 20 and lost == 4 and rows[:, 0].tolist() == list(range(4, 20))
    rows, head, lost = other.rows_since(18)
    assert rows[:, 0].tolist() == [18.0, 19.0] and lost == 0
    # offsets are contiguous and the size is what the layout says
    offs = layout.offsets
    assert offs["total"][0] * 8 == layout.nbytes
    bad = BusLayout(n=3, row_width=10, ring_rows=2, central_row=33)
    with pytest.raises(RuntimeError):
        Bus(bad, Bus(bad).a.copy().data if False else np.zeros(bad.offsets["total"][0]).data,
            create=False)


def test_bad_rate_is_refused(tmp_path):
    r = subprocess.run([*SPACEARM, "rt", str(EX1), "--rate", "300", "--duration", "1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "whole multiple" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def _session(sid: int) -> list[int]:
    """The live (not zombie) processes of session ``sid``."""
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


def _tracefs_left(since: float) -> list[str]:
    """Mount points the preemption-tracing helper made (rt/preemption.py) and left behind."""
    import tempfile

    return [p.name for p in Path(tempfile.gettempdir()).glob("spacearm-tracefs-*")
            if p.stat().st_mtime >= since - 1]


@pytest.mark.parametrize("procs", [3, 4, 5, 6])
def test_kill_9_during_start_up_leaves_no_process(tmp_path, procs):
    """Issue 19: the children die with the supervisor from their first instruction (the fork
    server at the start of its imports, each child at its fork), at whatever moment of the
    start-up the supervisor is killed: here as soon as its session has ``procs`` processes
    (the supervisor, the resource tracker, the fork server, then the children as they start,
    still building their tasks)."""
    scen = short_scenario(tmp_path, 30.0)
    t0 = time.time()
    proc = subprocess.Popen([*SPACEARM, "rt", str(scen), "--duration", "30"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        t_end = time.time() + 60
        while len(_session(proc.pid)) < procs and time.time() < t_end:
            time.sleep(0.002)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        t_end = time.time() + 1.0  # before: 2.7-3.5 s idle, 10-15 s loaded (issue 19)
        while _session(proc.pid) and time.time() < t_end:
            time.sleep(0.02)
        left = _session(proc.pid)
        assert not left, [Path(f"/proc/{p}/cmdline").read_bytes() for p in left]
        time.sleep(0.5)  # the resource tracker unlinks what the supervisor registered
        assert not shm_entries(proc.pid)
        assert not _tracefs_left(t0), "the tracing helper left its mount point"
    finally:
        for p in _session(proc.pid):
            os.kill(p, signal.SIGKILL)


def test_start_up_progress_and_fork_server(tmp_path):
    """`rt` says what it is doing while it starts and stops; its processes are forks of one
    pre-imported server (none of them imports anything), rate-monotonic priorities, the two
    servo-rate tasks in one process."""
    scen = short_scenario(tmp_path, 1.0)
    pidfile, stats = tmp_path / "pids.json", tmp_path / "s.json"
    t0 = time.time()
    r = subprocess.run([*SPACEARM, "rt", str(scen), "--stats", str(stats)],
                       capture_output=True, text=True, timeout=300,
                       env={**os.environ, "SPACEARM_RT_PIDS": str(pidfile)})
    # a 1 s task is too short for example 1's targets: missed (exit 3), run to its end
    assert r.returncode in (0, 3), r.stderr
    lines = r.stdout.splitlines()
    for i, what in enumerate(("rt: loading", "rt: starting the task processes",
                              "rt: running after", "rt: stopped in",
                              "rt: met" if r.returncode == 0 else "rt: missed")):
        assert lines[i].startswith(what), lines
    pids = json.loads(pidfile.read_text())
    assert pids["dynamics"] == pids["joint"] != pids["central"]
    assert pids["forkserver"] not in (pids["supervisor"], pids["clock"])
    s = json.loads(stats.read_text())
    t = s["tasks"]
    assert t["dynamics"]["process"] == t["joint"]["process"] == "servo"
    assert t["central"]["process"] == "central"
    if s["policy"] == "SCHED_FIFO":
        prio = {k: t[k]["priority"] for k in t}
        assert prio["clock"] > prio["dynamics"] == prio["joint"] > prio["central"] > 0
        cpu = s["machine"]["rt_cpu"]
        assert {t[k]["cpu"] for k in t} == {cpu}
        assert s["machine"]["rt_cpu_why"]
    if os.geteuid() == 0 and s["machine"]["preemption_trace"] == "sched_switch (tracefs)":
        # who preempted whom: the central task hands each cycle back to the servo process,
        # which (higher priority, same CPU) takes the CPU at once - one per cycle, by design
        assert all(isinstance(t[k]["preempted_by"], dict) for k in t)
        if s["policy"] == "SCHED_FIFO":
            assert t["central"]["preempted_by"].get("servo", 0) >= s["cycles"] // 2
    else:
        assert all(t[k]["preempted_by"] is None for k in t)
        assert s["machine"]["preemption_trace"]  # why there is none
    time.sleep(0.5)  # the helper cleans up once the command has its result
    assert not _tracefs_left(t0)


def _supervise_then(exc: BaseException, rows: int):
    """A stand-in for the supervisor's loop that drains until ``rows`` rows are in, then
    raises ``exc`` (a bug in the supervisor, or Ctrl-C once the signals are not the run's)."""
    def supervise(bus, procs, drain, period_s, *args, **kwargs):
        t_end = time.monotonic() + 120
        while drain.rows < rows and time.monotonic() < t_end:
            time.sleep(0.005)
            drain()
        raise exc
    return supervise


@pytest.mark.parametrize("exc, status, code", [
    (ValueError("injected"), "failed", None), (KeyboardInterrupt(), "interrupted", 130)])
def test_an_exception_in_the_supervisor_keeps_the_log_so_far(tmp_path, monkeypatch, exc,
                                                             status, code):
    """An exception out of the supervisor (a bug) or Ctrl-C arriving as KeyboardInterrupt
    ends the run with the log so far, ``failed`` / ``interrupted`` (never the verdict of a
    completed run, which the finished part of Example 1 would give), a failing exit status
    (the exception goes on; Ctrl-C: 130), the shared memory released, the signals restored."""
    from spacearm import cli
    from spacearm.rt import executive

    scen, out = short_scenario(tmp_path), tmp_path / "rt.csv"
    monkeypatch.setattr(executive, "supervise", _supervise_then(exc, 50))
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    argv = ["rt", str(scen), "--lockstep", "--out", str(out), "--stats", str(tmp_path / "s")]
    if code is None:
        with pytest.raises(type(exc), match="injected"):
            cli.main(argv)
    else:
        assert cli.main(argv) == code
    lg = read_run_log(out)
    assert lg.meta["status"] == status, lg.meta["reason"]
    if status == "failed":
        assert "ValueError: injected" in lg.meta["reason"]
    assert 50 <= len(lg.t) < 201  # the rows drained, not the whole 2 s at 100 Hz
    assert not shm_entries(os.getpid())
    assert {s: signal.getsignal(s) for s in before} == before


def test_an_exception_in_the_verdict_keeps_the_log_and_cleans_up(tmp_path, monkeypatch):
    """The verdict's step raising (a bug) after the run: the run log is still published with
    every row, as ``failed`` with the error, and the cleanup (the children, the shared
    memory, the signal handlers) still happens."""
    from spacearm import cli
    from spacearm.rt import executive

    def broken(*args, **kwargs):
        raise ZeroDivisionError("injected")

    scen, out = short_scenario(tmp_path), tmp_path / "rt.csv"
    monkeypatch.setattr(executive, "verdict", broken)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with pytest.raises(ZeroDivisionError):
        cli.main(["rt", str(scen), "--lockstep", "--out", str(out)])
    lg = read_run_log(out)
    assert lg.meta["status"] == "failed"
    assert "ZeroDivisionError: injected" in lg.meta["reason"]
    assert len(lg.t) == 201  # 2 s at 100 Hz, both ends
    assert not shm_entries(os.getpid())
    assert {s: signal.getsignal(s) for s in before} == before
    assert not list(tmp_path.glob("*.part"))
