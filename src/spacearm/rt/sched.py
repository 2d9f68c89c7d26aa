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


def configure(priority: int | None, cpu: int | None, lock_memory: bool = True) -> dict:
    """Request SCHED_FIFO at ``priority`` (None: leave SCHED_OTHER), pin to ``cpu``, lock
    memory and shrink the timer slack. Returns what was obtained and the warnings."""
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
    return got
