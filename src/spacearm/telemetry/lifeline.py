"""Children die with their parent: ``PR_SET_PDEATHSIG`` and a parent check, from their first
instruction.

``spacearm rt`` starts its processes (the clock, the task processes, the monitor) from a fork
server (:mod:`spacearm.rt.launcher`), a process it starts itself, which imports the code once so
that each child is a fork that imports nothing. The chain holds at every instant:

* the fork server, at the start of its first import (before the heavy ones), asks the kernel
  for SIGKILL when the supervisor dies (``prctl(PR_SET_PDEATHSIG, SIGKILL)``, Linux) and checks
  that the supervisor (``SPACEARM_RT_SUPERVISOR`` in its environment) is still its parent (it
  may have died before the request): :func:`arm_fork_server`;
* every process it forks does the same towards the fork server in an ``os.register_at_fork``
  hook, i.e. before any code of its own runs: :func:`_after_fork`;

so a kill -9 of the supervisor kills the fork server at once, and that kills the children.
The clock also checks its parent every period (:func:`parent_alive`), so even without the
prctl (another OS) the run stops within a period. The shared-memory segments and semaphores
are then released by multiprocessing's resource tracker, which unlinks whatever the dead
supervisor had registered once the last process holding its pipe has gone.

If the resource tracker itself is killed, :func:`restore_resource_tracker` (the supervisor
calls it while it supervises and before it releases its resources) starts a new one quietly
and registers with it the segments and semaphores this process still holds: the kill -9
protection goes on, and the supervisor's own unlinking at the end does not make the new
tracker print a ``KeyError`` for every name it never heard of.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import warnings

PR_SET_PDEATHSIG = 1
#: the environment variable naming the supervisor to the fork server (pid)
SUPERVISOR_ENV = "SPACEARM_RT_SUPERVISOR"

try:  # the process's own symbols include libc's prctl (no ctypes.util: it imports a lot)
    _libc = ctypes.CDLL(None, use_errno=True)
    _prctl = _libc.prctl
except (OSError, AttributeError):  # pragma: no cover - not Linux
    _prctl = None

#: the pid of the process that forked this one, recorded by the at-fork hook (None: not a
#: child of the fork server)
_forked_from: int | None = None


def _pdeathsig(sig: int = signal.SIGKILL) -> bool:
    if _prctl is None:
        return False
    try:
        return _prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except OSError:  # pragma: no cover
        return False


def die_with_parent(parent_pid: int) -> bool:
    """Request SIGKILL on the parent's death; exit now if the parent is already gone.
    Returns whether the kernel took the request."""
    ok = _pdeathsig()
    if not parent_alive(parent_pid):
        os._exit(1)
    return ok


def parent_alive(parent_pid: int) -> bool:
    """Whether ``parent_pid`` is still this process's parent (a re-parented orphan's parent is
    init or a subreaper)."""
    return os.getppid() == parent_pid


def _tracker_alive(tracker) -> bool | None:
    """Whether this process's resource tracker answers (None: it never started here)."""
    fd = getattr(tracker, "_fd", None)
    if fd is None:
        return None
    try:
        os.write(fd, b"PROBE:0:noop\n")
    except OSError:
        return False
    return True


def restore_resource_tracker() -> bool:
    """Start a new resource tracker if this process's has died, quietly, and register with it
    every shared-memory segment and semaphore this process holds; returns whether it had to.
    """
    import gc
    from multiprocessing import resource_tracker, shared_memory, synchronize

    tracker = resource_tracker._resource_tracker
    if _tracker_alive(tracker) is not False:
        return False
    with warnings.catch_warnings():  # "process died unexpectedly, relaunching": we know
        warnings.simplefilter("ignore")
        tracker.ensure_running()
    for obj in gc.get_objects():
        with contextlib.suppress(Exception):
            if isinstance(obj, shared_memory.SharedMemory):
                resource_tracker.register(obj._name, "shared_memory")
            elif isinstance(obj, synchronize.SemLock):
                name = getattr(obj._semlock, "name", None)
                if name is not None:
                    resource_tracker.register(name, "semaphore")
    return True


def supervisor_alive(supervisor_pid: int) -> bool:
    """Whether the supervisor is alive, seen from one of its run's processes: the parent is
    the supervisor itself or, for a child of the fork server, the fork server (which dies
    with the supervisor), and it has not changed since the fork."""
    parent = os.getppid()
    if _forked_from is not None:
        return parent == _forked_from
    return parent == supervisor_pid


def hold(supervisor_pid: int) -> None:
    """At the start of a run's process: die with the supervisor from now on. A child of the
    fork server was armed at its fork (checked here again); a process started otherwise
    (spawned) asks for it now. Exits at once if the supervisor is already gone."""
    if _forked_from is None:
        die_with_parent(supervisor_pid)
    elif not supervisor_alive(supervisor_pid):
        os._exit(1)


def _after_fork() -> None:
    """In every child of the fork server, before anything else: die with the fork server."""
    global _forked_from, _server_pid
    server = _server_pid
    if server is None:  # a fork of a child (the hook is inherited): nothing to arm
        return
    _server_pid = None  # this child is no fork server
    _pdeathsig()
    _forked_from = server
    if os.getppid() != server:  # the fork server died between the fork and the prctl
        os._exit(1)


_server_pid: int | None = None


def arm_fork_server() -> bool:
    """Called first in the fork server (before its imports): die with the supervisor named in
    ``SPACEARM_RT_SUPERVISOR``, and make every child it forks die with it. Returns whether
    this process is such a fork server (the variable is set)."""
    global _server_pid
    raw = os.environ.get(SUPERVISOR_ENV)
    if not raw or _server_pid is not None:
        return _server_pid is not None
    _pdeathsig()
    if os.getppid() != int(raw):  # the supervisor is already gone
        os._exit(1)
    _server_pid = os.getpid()
    os.register_at_fork(after_in_child=_after_fork)
    return True
