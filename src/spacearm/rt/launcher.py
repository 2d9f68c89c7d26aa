"""Where the processes of a real-time run come from: a pre-imported fork server.

``spacearm rt`` starts the clock, the task processes and the monitor as forks of a server
process (multiprocessing's ``forkserver`` context) that imported their code once
(:mod:`spacearm.rt.preload`): a child is ready in milliseconds instead of importing numpy,
Pinocchio and spacearm again (about a second each, and four of them at once on two cores).
The server is started as early as possible (:func:`start`, called by the command line before
it imports the executive), so that its imports run beside the supervisor's own start-up. It
lives as long as the supervisor, serves every run of it, and dies with it
(:mod:`spacearm.telemetry.lifeline`: its children die with it in turn). Where there is no
fork server (not POSIX), the processes are spawned.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading

from spacearm.telemetry import lifeline

#: what the fork server imports before forking (its first import arms the lifeline)
PRELOAD = ["spacearm.rt.preload"]


def start() -> None:
    """Start the fork server now if it is not running (returns at once: it imports in the
    background). Call it from the main thread: the kernel ties the server's death signal to
    the thread that started it."""
    try:
        ctx = mp.get_context("forkserver")
    except ValueError:  # pragma: no cover - no fork server here
        return
    from multiprocessing import forkserver

    if threading.current_thread() is not threading.main_thread():
        return  # started (or restarted) by the main thread's next run
    ctx.set_forkserver_preload(PRELOAD)
    os.environ[lifeline.SUPERVISOR_ENV] = str(os.getpid())
    try:
        forkserver.ensure_running()
    finally:
        os.environ.pop(lifeline.SUPERVISOR_ENV, None)


def context():
    """The multiprocessing context of a run's processes: the fork server's (started now if
    need be), else ``spawn``."""
    try:
        ctx = mp.get_context("forkserver")
    except ValueError:  # pragma: no cover
        return mp.get_context("spawn")
    start()
    return ctx


def server_pid() -> int | None:
    """The fork server's pid (None: not started, or no fork server here)."""
    try:
        from multiprocessing import forkserver

        return forkserver._forkserver._forkserver_pid
    except (ImportError, AttributeError):  # pragma: no cover
        return None


def stop() -> None:
    """Stop the fork server now (the command does, once its run is over, so that nothing of it
    outlives the command; a library caller keeps it for the next run). Its children are gone
    by then; it holds nothing to save, so it is killed, then reaped."""
    try:
        from multiprocessing import forkserver

        fs = forkserver._forkserver
        pid = fs._forkserver_pid
    except (ImportError, AttributeError):  # pragma: no cover
        return
    if pid is None:
        return
    import signal

    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    try:
        fs._stop()  # closes its pipe, reaps it, forgets it (a later run starts a new one)
    except (OSError, AttributeError):  # pragma: no cover - another Python's internals
        pass
