"""Who preempted the real-time processes: the kernel's ``sched_switch`` events of the run.

A task's involuntary context switches (``getrusage``) say how often it was preempted, not by
whom. For that the supervisor runs a helper process (``python -m spacearm.rt.preemption``,
standard library only) that traces the scheduler's switches away from the run's processes
while they were still runnable: with tracefs (root), in a trace instance of its own
(``instances/spacearm-<pid>``, removed at the end), filtered in the kernel to those events,
so the cost is a comparison per context switch of the machine. Where tracefs is not mounted
the helper mounts it in a mount namespace of its own (nothing changes for the rest of the
machine). Each event names the task the CPU went to: our own clock or another of our
processes, a kernel thread (``ksoftirqd``, ``kworker``, ``migration``), another real-time
program. Without root or tracefs the run goes on and the statistics say why there is no
attribution.

Protocol (lines on the helper's stdin / stdout): the helper prepares its trace instance as
soon as it starts; the supervisor writes the JSON ``{"pids": {pid: name}}`` once the run's
processes exist; the helper answers ``ready`` (or ``error: why``) once tracing; at
the end the supervisor writes ``{"windows": {pid: [t0_ns, t1_ns]}}`` (each process's loop, on
CLOCK_MONOTONIC, the trace's clock: start-up and tear-down are not the loop's) and closes
stdin; the helper prints ``{"by": {pid: {who: count}}, "lost": n}`` (``lost``: events the
trace buffer dropped).
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from collections import Counter

_TRACEFS = ("/sys/kernel/tracing", "/sys/kernel/debug/tracing")
#: prev_state of a task switched away while runnable: 0 ("R") or TASK_REPORT_MAX ("R+")
_PREEMPTED = "(prev_state == 0 || prev_state == 256)"
_EVENT = re.compile(r" (\d+)\.(\d+): sched_switch: .*?prev_pid=(\d+) .*?==> "
                    r"next_comm=(.*?) next_pid=(\d+) next_prio=(-?\d+)")
#: per-CPU kernel threads reported by their family ("kworker/1:2H" -> "kworker")
_FAMILY = re.compile(r"^(kworker|ksoftirqd|migration|rcu\w*|cpuhp|watchdog|irq)[/\-].*")


class Tracer:
    """The supervisor's end of the helper: :meth:`start` at once, :meth:`watch` with the run's
    processes, :meth:`stop` at the end (``{pid: {who: count}}`` or None, and :attr:`note`)."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.note = ""
        self.lost = 0
        self.names: dict[int, str] = {}

    def start(self) -> None:
        if not sys.platform.startswith("linux"):
            self.note = "no sched_switch tracing on this system"
            return
        if os.geteuid() != 0:
            self.note = "who preempted whom needs root (tracefs): counts only"
            return
        env = dict(os.environ, SPACEARM_RT_SUPERVISOR=str(os.getpid()))
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-S", "-m", "spacearm.rt.preemption"], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env,
                cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
        except OSError as exc:
            self.note = f"the tracing helper did not start ({exc})"
            self.proc = None

    def _line(self, timeout: float) -> str | None:
        assert self.proc is not None and self.proc.stdout is not None
        r, _, _ = select.select([self.proc.stdout], [], [], timeout)
        return self.proc.stdout.readline().strip() if r else None

    def watch(self, names: dict[int, str], timeout: float = 2.0) -> None:
        """Trace the switches away from the processes ``names`` ({pid: name}) from now on."""
        self.names = dict(names)
        if self.proc is None:
            return
        try:
            self.proc.stdin.write(json.dumps({"pids": names}) + "\n")
            self.proc.stdin.flush()
            line = self._line(timeout)
        except OSError:
            line = None
        if line != "ready":
            self.note = (line[len("error: "):] if line and line.startswith("error: ")
                         else "the tracing helper did not answer") + ": counts only"
            self._kill()

    def _kill(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait(5)
            self.proc = None

    def stop(self, windows: dict[int, tuple[float, float]] | None = None
             ) -> dict[int, dict[str, int]] | None:
        """Stop tracing; the counts per process of the switches inside its ``windows``
        ({pid: (t0_ns, t1_ns)} on CLOCK_MONOTONIC; a pid without one: all of them)."""
        if self.proc is None:
            return None
        try:
            self.proc.stdin.write(json.dumps({"windows": windows or {}}) + "\n")
            self.proc.stdin.close()
            line = self._line(10.0)
            out = json.loads(line) if line else None
        except (OSError, ValueError):
            out = None
        import threading

        threading.Thread(target=self.proc.wait, daemon=True).start()  # it cleans up, exits
        self.proc = None
        if not isinstance(out, dict):
            self.note = "the tracing helper gave no result: counts only"
            return None
        self.lost = int(out.get("lost", 0))
        by: dict[int, dict[str, int]] = {}
        for pid, counts in out.get("by", {}).items():
            by[int(pid)] = {self.names.get(int(k[1:]), k[1:]) if k.startswith("#") else k: v
                            for k, v in counts.items()}
        return by


def describe(who: str, prio: int) -> str:
    """'ksoftirqd (nice 0)', 'python3 (FIFO 70)': a task and its priority as the kernel
    reports it (0-99 real-time: FIFO 99 - prio; 100-139 normal: nice prio - 120)."""
    if prio < 100:
        return f"{who} (FIFO {99 - prio})"
    return f"{who} (nice {prio - 120})" if prio != 120 else who


# ------------------------------------------------------------------------------ the helper
def _write(path: str, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)


def _mount_private_tracefs() -> tuple[str, bool]:
    """A tracefs directory: the mounted one, else one mounted in this process's own mount
    namespace (root). Returns (path, mounted here)."""
    for p in _TRACEFS:
        if os.path.isdir(os.path.join(p, "instances")):
            return p, False
    import ctypes
    import tempfile

    libc = ctypes.CDLL(None, use_errno=True)
    clone_newns, ms_rec, ms_private = 0x00020000, 0x4000, 0x40000
    if libc.unshare(clone_newns) != 0:
        raise OSError(ctypes.get_errno(), "unshare(CLONE_NEWNS)")
    if libc.mount(b"none", b"/", None, ms_rec | ms_private, None) != 0:
        raise OSError(ctypes.get_errno(), "making the mounts private")
    where = tempfile.mkdtemp(prefix="spacearm-tracefs-")
    if libc.mount(b"nodev", where.encode(), b"tracefs", 0, None) != 0:
        err = ctypes.get_errno()
        os.rmdir(where)
        raise OSError(err, "mount tracefs")
    return where, True


class _Pump:
    """Reads the instance's ``trace_pipe`` as the events come (a thread), so that a long run
    never overflows the trace buffer: each event kept as (time ns, victim pid, who)."""

    def __init__(self, inst: str) -> None:
        import threading

        self.events: list[tuple[int, str, str]] = []
        self._fd = os.open(os.path.join(inst, "trace_pipe"), os.O_RDONLY | os.O_NONBLOCK)
        self._stop = threading.Event()
        self._rest = b""
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _read(self) -> bool:
        try:
            chunk = os.read(self._fd, 1 << 16)
        except BlockingIOError:
            return False
        if not chunk:
            return False
        lines = (self._rest + chunk).split(b"\n")
        self._rest = lines.pop()
        for raw in lines:
            m = _EVENT.search(raw.decode("utf-8", "replace"))
            if not m:
                continue
            t_ns = int(m.group(1)) * 1_000_000_000 + int(m.group(2).ljust(9, "0")[:9])
            nxt, prio = int(m.group(5)), int(m.group(6))
            who = f"#{nxt}" if nxt in _OURS else describe(
                _FAMILY.sub(r"\1", m.group(4).strip()), prio)
            self.events.append((t_ns, m.group(3), who))
        return True

    def _run(self) -> None:
        poll = select.poll()
        poll.register(self._fd, select.POLLIN)
        while not self._stop.is_set():
            if poll.poll(100):
                self._read()

    def stop(self) -> list[tuple[int, str, str]]:
        self._stop.set()
        self._thread.join(5)
        while self._read():  # what is still in the buffer
            pass
        self.close()
        return self.events

    def close(self) -> None:
        """Close the pipe (an instance with an open file cannot be removed)."""
        if self._fd >= 0:
            self._stop.set()
            self._thread.join(1)
            os.close(self._fd)
            self._fd = -1


def _result(inst: str, events: list[tuple[int, str, str]],
            windows: dict[str, list[float]]) -> dict:
    by: dict[str, Counter] = {}
    for t_ns, victim, who in events:
        w = windows.get(victim)
        if w and not w[0] <= t_ns <= w[1]:
            continue
        by.setdefault(victim, Counter())[who] += 1
    lost = 0
    cpus = os.path.join(inst, "per_cpu")
    for cpu in os.listdir(cpus) if os.path.isdir(cpus) else ():
        try:
            with open(os.path.join(cpus, cpu, "stats")) as f:
                for ln in f:
                    if ln.startswith("overrun:"):
                        lost += int(ln.split()[1])
        except (OSError, ValueError, IndexError):
            continue
    return {"by": {k: dict(v) for k, v in by.items()}, "lost": lost}


_OURS: set[int] = set()


def main() -> int:
    """The helper (see the module doc); dies with the supervisor (SIGTERM, cleaning up)."""
    import ctypes

    signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    ctypes.CDLL(None).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    sup = int(os.environ.get("SPACEARM_RT_SUPERVISOR", "0"))
    if sup and os.getppid() != sup:
        return 1
    root = inst = None
    pump: _Pump | None = None
    mounted = False
    failed = ""
    try:
        try:  # the instance first, while the supervisor starts its processes
            root, mounted = _mount_private_tracefs()
            inst = os.path.join(root, "instances", f"spacearm-{os.getpid()}-{int(time.time())}")
            os.mkdir(inst)
            _write(os.path.join(inst, "buffer_size_kb"), "1024")  # read as it comes: ample
            _write(os.path.join(inst, "trace_clock"), "mono")  # CLOCK_MONOTONIC, as ours
        except OSError as exc:
            failed = f"error: no sched_switch tracing ({exc.strerror or exc})"
        line = sys.stdin.readline()
        if not line:
            return 0
        if failed:
            print(failed, flush=True)
            return 0
        pids = json.loads(line)["pids"]
        _OURS.update(int(p) for p in pids)
        try:
            ev = os.path.join(inst, "events", "sched", "sched_switch")
            who = " || ".join(f"prev_pid == {int(p)}" for p in pids)
            _write(os.path.join(ev, "filter"), f"{_PREEMPTED} && ({who})")
            _write(os.path.join(ev, "enable"), "1")
            pump = _Pump(inst)
            _write(os.path.join(inst, "tracing_on"), "1")
        except OSError as exc:
            print(f"error: no sched_switch tracing ({exc.strerror or exc})", flush=True)
            return 0
        print("ready", flush=True)
        end = sys.stdin.readline()  # the loops' windows, then EOF
        _write(os.path.join(inst, "tracing_on"), "0")
        events = pump.stop()
        try:
            windows = json.loads(end).get("windows", {}) if end.strip() else {}
        except ValueError:
            windows = {}
        try:
            print(json.dumps(_result(inst, events, {str(k): v for k, v in windows.items()})),
                  flush=True)
        except (BrokenPipeError, OSError):  # the supervisor is gone: nobody to tell
            pass
        return 0
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the clean-up is not to be cut short
        if pump is not None:
            pump.close()
        if inst is not None and os.path.isdir(inst):
            for _ in range(50):  # a reader still closing its file keeps it busy a moment
                try:
                    _write(os.path.join(inst, "tracing_on"), "0")
                    _write(os.path.join(inst, "events", "sched", "sched_switch", "enable"), "0")
                    os.rmdir(inst)
                    break
                except OSError:
                    time.sleep(0.02)
        if mounted and root is not None:
            import ctypes as _c

            _c.CDLL(None).umount2(root.encode(), 2)  # MNT_DETACH
            try:
                os.rmdir(root)
            except OSError:
                pass


if __name__ == "__main__":
    sys.exit(main())
