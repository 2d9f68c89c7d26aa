"""One sweep run, on whichever process (local or a Dask worker) executes it.

:func:`run_payload` parses the run's scenario TOML exactly as ``spacearm plan`` (or
``simulate --dynamic``) reads a file, runs it without a log and returns the result fields of
its row. It never raises: an exception becomes status ``error`` with the reason.

With a ``timeout_s`` in the payload (``spacearm sweep`` always gives one: ``--run-timeout``
or 10 x the run's estimated cost + 60 s) the run goes to a runner process of the calling
thread (started once, reused): a run that outlasts its timeout is killed with that process
and becomes a row with status ``timeout``; the worker is free for the next run at once (a
new runner starts then). A runner that dies (a crash in native code) makes an ``error`` row.

The robot files a run names (``robots/<name>-<sha>.urdf``, content-addressed) are kept in a
private cache, ``$TMPDIR/spacearm-sweep-<uid>``: created with mode 0700 and refused when
another user owns it or may write into it; each file is verified against its content key
(the sha in its name) on every use and rewritten from the run's own copy when it differs,
through a temporary file created ``O_CREAT | O_EXCL | O_NOFOLLOW`` (never through a link).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import pickle
import re
import secrets
import select
import signal
import stat
import struct
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path
from typing import Any

from spacearm.experiments.sweep.metrics import METRICS

#: Result columns a worker fills (besides the inputs the client knows).
RESULT_FIELDS: tuple[str, ...] = (
    "status", "reason", *(m.name for m in METRICS), "wall_time_s",
)

_DIR = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC
_NAME = re.compile(r"^[A-Za-z0-9_.+\-]+-([0-9a-f]{12})\.urdf$")


class CacheError(RuntimeError):
    """The private cache cannot be trusted or made (the run's row says why)."""


def robot_cache() -> Path:
    """Where a worker keeps the robot files of the runs it is given (content-addressed)."""
    return Path(tempfile.gettempdir()) / f"spacearm-sweep-{os.getuid()}"


def _check_dir(fd: int, where: Path) -> None:
    """A directory of the cache must be ours and writable by nobody else."""
    st = os.fstat(fd)
    if st.st_uid != os.getuid():
        raise CacheError(f"{where}: owned by uid {st.st_uid}, not by this user "
                         f"({os.getuid()}); remove it or set TMPDIR elsewhere")
    if st.st_mode & 0o022:
        raise CacheError(f"{where}: writable by others (mode {stat.S_IMODE(st.st_mode):04o}); "
                         f"its files cannot be trusted: remove it")
    if st.st_mode & 0o077:
        os.fchmod(fd, 0o700)  # ours and closed to others already: tighten it


def _open_dir(parent_fd: int | None, path: Path, name: str) -> int:
    """Open (creating with mode 0700) the directory ``name`` under ``parent_fd`` (or the
    absolute ``path``), never through a link, and check it."""
    kw = {} if parent_fd is None else {"dir_fd": parent_fd}
    target = str(path) if parent_fd is None else name
    with contextlib.suppress(FileExistsError):
        os.mkdir(target, 0o700, **kw)
    try:
        fd = os.open(target, _DIR, **kw)
    except OSError as exc:
        why = ("a link or not a directory" if exc.errno in (errno.ENOTDIR, errno.ELOOP)
               else exc.strerror)
        raise CacheError(f"{path}: cannot use it as the private cache ({why}); "
                         f"remove it") from None
    try:
        _check_dir(fd, path)
    except BaseException:
        os.close(fd)
        raise
    return fd


def _content_key(name: str) -> str:
    m = _NAME.match(name)
    if m is None:
        raise CacheError(f"robot file {name!r}: not a content-addressed name "
                         "(<name>-<12 hex digits>.urdf)")
    return m.group(1)


def _verified(dfd: int, name: str, key: str) -> bool:
    """Whether ``name`` (in ``dfd``) is a regular file of ours whose content has ``key``."""
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=dfd)
    except OSError:
        return False
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or st.st_nlink != 1:
            return False
        h = hashlib.sha256()
        while chunk := os.read(fd, 1 << 16):
            h.update(chunk)
        return h.hexdigest()[:12] == key
    finally:
        os.close(fd)


def _materialise(robots: dict[str, str]) -> Path:
    """The run's robot files in the private cache, verified; returns the cache's root."""
    root = robot_cache()
    rfd = _open_dir(None, root, root.name)
    try:
        for rel, text in robots.items():
            parts = Path(rel).parts
            if not parts or Path(rel).is_absolute() or any(p in ("", ".", "..")
                                                           for p in parts):
                raise CacheError(f"robot file {rel!r}: not a relative path inside the cache")
            data = text.encode("utf-8")
            key = _content_key(parts[-1])
            if hashlib.sha256(data).hexdigest()[:12] != key:
                raise CacheError(f"robot file {rel!r}: its text does not match its content key")
            fds = [rfd]
            try:
                where = root
                for p in parts[:-1]:
                    where = where / p
                    fds.append(_open_dir(fds[-1], where, p))
                dfd, name = fds[-1], parts[-1]
                if not _verified(dfd, name, key):  # missing, tampered, a link: (re)write it
                    tmp = f".{name}.{secrets.token_hex(6)}.tmp"
                    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
                                 | os.O_CLOEXEC, 0o600, dir_fd=dfd)
                    try:
                        with os.fdopen(fd, "wb") as fh:
                            fh.write(data)
                            fh.flush()
                            os.fsync(fh.fileno())
                        os.replace(tmp, name, src_dir_fd=dfd, dst_dir_fd=dfd)
                    except BaseException:
                        with contextlib.suppress(OSError):
                            os.unlink(tmp, dir_fd=dfd)
                        raise
                    if not _verified(dfd, name, key):
                        raise CacheError(f"{where / name}: changed while it was written")
            finally:
                for fd in fds[1:]:
                    os.close(fd)
    finally:
        os.close(rfd)
    return root


def summary_fields(summary: dict[str, Any]) -> dict[str, Any]:
    """The row's metric columns from a run summary (kinematic or dynamic; :data:`METRICS`)."""
    return {m.name: m.of(summary) for m in METRICS}


def run_scenario_text(mode: str, toml: str, base_dir: Path, source: str = "run"):
    """Parse and run a scenario TOML text; returns the runner's result (status, summary)."""
    from spacearm.config.scenario import parse_scenario

    scen = parse_scenario(tomllib.loads(toml), f"{source}.toml", base_dir)
    if mode == "dynamic":
        from spacearm.runners.dynamic import simulate_dynamic

        return simulate_dynamic(scen, None)
    from spacearm.runners.plan import plan_scenario

    return plan_scenario(scen, None)


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())[:500]


def run_inline(payload: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run in this process; the result fields of its row (never raises)."""
    t0 = time.perf_counter()
    out: dict[str, Any] = dict.fromkeys(RESULT_FIELDS)
    try:
        base = _materialise(payload["robots"])
        res = run_scenario_text(payload["mode"], payload["scenario_toml"], base,
                                payload["key"])
        out.update(summary_fields(res.summary))
        out["status"], out["reason"] = res.status, res.reason or ""
    except Exception as exc:  # a run's failure is its row, never the end of the sweep
        out["status"] = "error"
        out["reason"] = _one_line(exc)
    out["wall_time_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------ the runner
_HEAD = struct.Struct("<Q")
_MAX_MESSAGE = 256 * 2**20


def _send(fd: int, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_HEAD.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view):]


def _recv(fd: int, deadline: float | None = None) -> Any:
    """One message; EOFError when the other end is gone, TimeoutError at ``deadline``
    (``time.monotonic()``)."""
    def exact(n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([fd], [], [], left)[0]:
                    raise TimeoutError
            chunk = os.read(fd, min(n - len(buf), 1 << 20))
            if not chunk:
                raise EOFError
            buf += chunk
        return bytes(buf)

    (n,) = _HEAD.unpack(exact(_HEAD.size))
    if n > _MAX_MESSAGE:
        raise EOFError
    return pickle.loads(exact(n))


class _Runner:
    """A process of this thread that runs payloads one at a time (``--serve``)."""

    def __init__(self) -> None:
        req_r, self._req = os.pipe()
        self._res, res_w = os.pipe()
        for fd in (self._req, self._res):
            os.set_inheritable(fd, False)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "spacearm.experiments.sweep.worker", "--serve",
             str(req_r), str(res_w), str(os.getpid())],
            pass_fds=(req_r, res_w), stdin=subprocess.DEVNULL, close_fds=True)
        os.close(req_r)
        os.close(res_w)

    def run(self, payload: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        _send(self._req, payload)
        return _recv(self._res, time.monotonic() + timeout_s)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.proc.kill()
        with contextlib.suppress(Exception):
            self.proc.wait(10)
        for fd in (self._req, self._res):
            with contextlib.suppress(OSError):
                os.close(fd)


_local = threading.local()
_runners: list[_Runner] = []


def _stop_runners() -> None:
    for r in list(_runners):
        r.close()


def run_payload(payload: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run (see :meth:`SweepPlan.payload`); the result fields of its row.

    Without ``timeout_s`` in the payload it runs in this process (:func:`run_inline`);
    with it, in this thread's runner process, killed at the timeout (status ``timeout``)."""
    timeout = payload.get("timeout_s")
    if timeout is None:
        return run_inline(payload)
    t0 = time.perf_counter()
    runner: _Runner | None = getattr(_local, "runner", None)
    try:
        if runner is None or runner.proc.poll() is not None:
            if runner is not None:
                runner.close()
            if not _runners:
                import atexit

                atexit.register(_stop_runners)
            runner = _local.runner = _Runner()
            _runners.append(runner)
        return runner.run(payload, float(timeout))
    except (TimeoutError, EOFError, OSError, pickle.UnpicklingError) as exc:
        out: dict[str, Any] = dict.fromkeys(RESULT_FIELDS)
        code = None
        if runner is not None:
            if not isinstance(exc, TimeoutError):  # it died: how?
                with contextlib.suppress(subprocess.TimeoutExpired):
                    code = runner.proc.wait(5)
            runner.close()
            with contextlib.suppress(ValueError):
                _runners.remove(runner)
        _local.runner = None
        if isinstance(exc, TimeoutError):
            out["status"] = "timeout"
            out["reason"] = (f"ran longer than its timeout of {float(timeout):g} s "
                             f"({payload.get('timeout_why', '--run-timeout')}); stopped")
        else:
            died = (f"killed by {signal.Signals(-code).name}" if code is not None and code < 0
                    else f"exit code {code}" if code is not None else _one_line(exc))
            out["status"] = "error"
            out["reason"] = f"the run's process died ({died})"
        out["wall_time_s"] = time.perf_counter() - t0
        return out


def _serve(req_fd: int, res_fd: int, parent: int) -> None:
    """The runner's loop: a payload in, its row's fields out, until the worker is gone."""
    def watch() -> None:  # the worker died (kill -9): never outlive it
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="spacearm-runner-watch").start()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the sweep's Ctrl-C is the client's
    while True:
        try:
            payload = _recv(req_fd)
        except EOFError:
            return
        _send(res_fd, run_inline(payload))


__all__ = ["RESULT_FIELDS", "run_inline", "run_payload", "run_scenario_text", "summary_fields"]


if __name__ == "__main__":  # the runner process (see run_payload)
    if len(sys.argv) == 5 and sys.argv[1] == "--serve":
        _serve(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
