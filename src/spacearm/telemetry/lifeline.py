"""Children die with their parent: ``PR_SET_PDEATHSIG`` and a parent check.

Every process ``spacearm rt`` starts (the clock, the three tasks, the monitor) asks the kernel
for SIGKILL when the supervisor dies (``prctl(PR_SET_PDEATHSIG, SIGKILL)``, Linux), and checks
at once that the supervisor is still its parent (it may have died before the request). The
clock also checks its parent every period (:func:`parent_alive`), so even without the prctl
(another OS) the run stops within a period. The shared-memory segments and semaphores are
then released by multiprocessing's resource tracker, which unlinks whatever the dead
supervisor had registered once the last child holding its pipe has gone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal

PR_SET_PDEATHSIG = 1

_libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def die_with_parent(parent_pid: int) -> bool:
    """Request SIGKILL on the parent's death; exit now if the parent is already gone.
    Returns whether the kernel took the request."""
    ok = False
    try:
        ok = _libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        ok = False
    if not parent_alive(parent_pid):
        os._exit(1)
    return ok


def parent_alive(parent_pid: int) -> bool:
    """Whether ``parent_pid`` is still this process's parent (a re-parented orphan's parent is
    init or a subreaper)."""
    return os.getppid() == parent_pid
