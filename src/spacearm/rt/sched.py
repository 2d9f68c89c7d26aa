"""Real-time scheduling on Linux: absolute-deadline sleeps, SCHED_FIFO, mlockall, affinity.

Each request is tried and, where the system refuses (no CAP_SYS_NICE, RLIMIT_RTPRIO = 0,
RLIMIT_MEMLOCK too small), reported and skipped: the run goes on with the policy obtained.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import time

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
MCL_CURRENT, MCL_FUTURE = 1, 2
PR_SET_TIMERSLACK = 29
M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4  # glibc mallopt parameters


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
_libc.clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                                  ctypes.c_void_p]
_ts = _Timespec()


def now_ns() -> int:
    """CLOCK_MONOTONIC in ns (the clock the deadlines use)."""
    return time.monotonic_ns()


def sleep_until_ns(deadline_ns: int) -> None:
    """Absolute-deadline sleep on CLOCK_MONOTONIC (clock_nanosleep with TIMER_ABSTIME)."""
    _ts.tv_sec, _ts.tv_nsec = divmod(deadline_ns, 1_000_000_000)
    while True:
        rc = _libc.clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(_ts), None)
        if rc != 4:  # EINTR: sleep again to the same absolute deadline
            return


def wait_until_ns(deadline_ns: int, spin_ns: int = 0) -> None:
    """Sleep to ``spin_ns`` before the deadline, then spin on the clock (the last stretch of a
    sleep is where the wake-up latency is; spinning it trades CPU for sub-microsecond jitter)."""
    if spin_ns > 0:
        sleep_until_ns(deadline_ns - spin_ns)
        while time.monotonic_ns() < deadline_ns:
            pass
    else:
        sleep_until_ns(deadline_ns)


PR_SET_NAME = 15


def set_name(name: str) -> None:
    """The process's name as ``ps``, ``top`` and the scheduler's trace show it (15 bytes)."""
    try:
        _libc.prctl(PR_SET_NAME, name.encode()[:15], 0, 0, 0)
    except Exception:  # pragma: no cover
        pass


def hold_cpu_latency(us: int = 0):
    """Ask the kernel's PM QoS for an idle-exit latency of ``us`` (0: no deep idle states, as
    cyclictest does) for as long as the returned file stays open; None where refused."""
    try:
        fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
    except OSError:
        return None
    try:
        os.write(fd, int(us).to_bytes(4, "little", signed=True))
    except OSError:
        os.close(fd)
        return None
    return fd


#: Rate-monotonic priorities (SCHED_FIFO, 1..99): the higher the rate, the higher the
#: priority. The clock releases the periods (above every task); the process of the two tasks
#: at the servo rate (dynamics, joint: 1 kHz) above the central controller's (the planning
#: rate, 100 Hz), which runs only while the first waits for it; nothing of a lower rate can
#: preempt the servo-rate tasks. Without SCHED_FIFO: the nice values (a lower value wins).
PRIORITIES = {"clock": 80, "servo": 70, "central": 60}
NICE = {"clock": -20, "servo": -15, "central": -10}


def _cpu_list(text: str | None) -> set[int]:
    """A kernel CPU list ("0-2,5") as a set."""
    out: set[int] = set()
    for part in (text or "").strip().split(","):
        part = part.strip()
        if not part:
            continue
        a, _, b = part.partition("-")
        try:
            out.update(range(int(a), int(b or a) + 1))
        except ValueError:
            continue
    return out


def device_interrupts(text: str | None = None) -> dict[int, int]:
    """Device interrupts handled so far per CPU (the numbered lines of /proc/interrupts; not
    the timer and the inter-processor ones, which every CPU takes)."""
    if text is None:
        try:
            with open("/proc/interrupts") as f:
                text = f.read()
        except OSError:
            return {}
    lines = text.splitlines()
    if not lines:
        return {}
    cpus = [int(c[3:]) for c in lines[0].split() if c.startswith("CPU") and c[3:].isdigit()]
    out = dict.fromkeys(cpus, 0)
    for line in lines[1:]:
        head, _, rest = line.partition(":")
        if not head.strip().isdigit():
            continue
        for cpu, field in zip(cpus, rest.split(), strict=False):
            if field.isdigit():
                out[cpu] += int(field)
    return out


def placement(allowed: set[int] | None = None) -> dict:
    """The CPU of the real-time processes, chosen from the machine among those this process
    may use: an isolated CPU (``isolcpus``) if there is one, else the one that has handled the
    fewest device interrupts (an interrupt preempts whatever runs on its CPU, real-time or
    not), the last one on a tie. ``others``: the CPUs left to the supervisor and the monitor.
    ``{"cpu", "others", "why"}``; ``cpu`` None on a single CPU (nothing to separate)."""
    try:
        allowed = set(os.sched_getaffinity(0)) if allowed is None else set(allowed)
    except OSError:  # pragma: no cover
        allowed = set()
    if len(allowed) < 2:
        return {"cpu": None, "others": allowed, "why": "one CPU: nothing to set apart"}
    try:
        with open("/sys/devices/system/cpu/isolated") as f:
            isolated = _cpu_list(f.read()) & allowed
    except OSError:
        isolated = set()
    if isolated:
        cpu = min(isolated)
        why = f"CPU {cpu} is isolated (isolcpus)"
    else:
        irq = device_interrupts()
        cpu = min(allowed, key=lambda c: (irq.get(c, 0), -c))
        why = (f"CPU {cpu} has handled the fewest device interrupts ("
               + ", ".join(f"CPU {c}: {irq.get(c, 0)}" for c in sorted(allowed)) + ")"
               if irq else f"CPU {cpu}, the last one (no /proc/interrupts)")
    return {"cpu": cpu, "others": allowed - {cpu}, "why": why}


def configure(priority: int | None, cpu: int | None, lock_memory: bool = True,
              nice: int | None = None) -> dict:
    """Request SCHED_FIFO at ``priority`` (None: leave SCHED_OTHER), pin to ``cpu``, lock
    memory and shrink the timer slack; where SCHED_FIFO is refused, the ``nice`` value
    instead (if allowed). Returns what was obtained and the warnings."""
    got: dict = {"policy": "SCHED_OTHER", "priority": 0, "cpu": None, "mlockall": False,
                 "warnings": []}
    try:
        _libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
    except Exception:  # pragma: no cover
        pass
    if cpu is not None:
        try:
            if cpu in os.sched_getaffinity(0):
                os.sched_setaffinity(0, {cpu})
                got["cpu"] = cpu
        except OSError as exc:
            got["warnings"].append(f"CPU affinity refused ({exc.strerror})")
    if lock_memory:
        # keep freed memory in the heap: with MCL_FUTURE every trim and re-grow (and every
        # mmap'ed allocation) would fault and lock pages again inside the loop
        _libc.mallopt(M_TRIM_THRESHOLD, -1)
        _libc.mallopt(M_MMAP_MAX, 0)
        if _libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            got["mlockall"] = True
        else:
            got["warnings"].append(f"mlockall refused ({os.strerror(ctypes.get_errno())})")
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            got["policy"] = "SCHED_FIFO"
            got["priority"] = priority
        except (OSError, AttributeError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc)
            got["warnings"].append(f"SCHED_FIFO refused ({reason}); running SCHED_OTHER")
            if nice is not None:
                try:
                    os.setpriority(os.PRIO_PROCESS, 0, nice)
                    got["nice"] = nice
                except (OSError, AttributeError):
                    got["warnings"].append(f"nice {nice} refused too")
    return got
