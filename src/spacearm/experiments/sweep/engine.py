"""Run a sweep on Dask: a ``distributed.LocalCluster`` of worker processes by default, or an
existing cluster (``--scheduler tcp://HOST:8786``). Rows are written as runs finish.

Each run is one task whose Dask key is the run's key: a worker that dies has its tasks re-run
elsewhere by the scheduler, and the client takes each key's result once. A task that keeps
killing its workers (Dask's ``allowed-failures``) becomes a row with status ``lost``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from spacearm.errors import InputError, RunFailure
from spacearm.experiments.sweep.spec import Run, SweepPlan
from spacearm.experiments.sweep.store import ResultStore, schema
from spacearm.experiments.sweep.worker import run_payload
from spacearm.telemetry.outputs import check_output_dir, write_text

#: Statuses that are not a physics outcome (the run did not run to its end): an exception,
#: workers that died, a run stopped at its timeout.
BROKEN = ("error", "lost", "timeout")


class Progress:
    """Runs done, succeeded (the sweep's [success]), failed (did not complete), rate and ETA:
    a bar redrawn in place on a terminal, plain lines (every 5 % or 10 s) otherwise."""

    def __init__(self, total: int, stream: TextIO | None = None, *, label: str = "sweep",
                 tty: bool | None = None) -> None:
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.done = self.failed = self.succeeded = 0
        self.t0 = time.monotonic()
        self._last_line = -math.inf
        self._last_pct = -1

    def update(self, failed: bool, succeeded: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        self.succeeded += int(succeeded)
        now = time.monotonic()
        pct = 100 * self.done // max(1, self.total)
        if self.tty:
            if now - self._last_line > 0.1 or self.done == self.total:
                self._last_line = now
                self.stream.write("\r" + self.line(now) + "\x1b[K")
                self.stream.flush()
        elif (pct // 5 > self._last_pct // 5 or now - self._last_line >= 10.0
              or self.done == self.total):
            self._last_line, self._last_pct = now, pct
            print(self.line(now), file=self.stream, flush=True)

    def line(self, now: float | None = None) -> str:
        el = (now or time.monotonic()) - self.t0
        rate = self.done / el if el > 0 else 0.0
        left = self.total - self.done
        eta = _hms(left / rate) if rate > 0 else "?"
        frac = self.done / max(1, self.total)
        bar = "#" * int(24 * frac) + "." * (24 - int(24 * frac))
        return (f"[{self.label}] [{bar}] {self.done}/{self.total} runs, {self.succeeded} succeed, "
                f"{self.failed} failed, "
                f"{rate:.2f} runs/s, elapsed {_hms(el)}, ETA {eta}")

    def close(self) -> None:
        if self.tty and self.done:
            self.stream.write("\n")
            self.stream.flush()


def _hms(s: float) -> str:
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


@dataclass
class SweepOutcome:
    """What a sweep did: runs in the set, skipped (already in DIR), run now, per status."""

    total: int
    skipped: int
    ran: int
    statuses: dict[str, int]
    interrupted: bool = False


def row_of(plan: SweepPlan, run: Run, result: dict[str, Any]) -> dict[str, Any]:
    """The Parquet row of a run: inputs, scenario, the worker's result and the success flag."""
    row: dict[str, Any] = {"key": run.key, "index": run.index, "stage": run.stage}
    row.update(run.inputs)
    row.update(mode=run.mode, planner=run.planner, robot=run.robot,
               scenario_toml=run.scenario_toml)
    row.update(result)
    row["success"] = plan.tolerances.success(result["status"],
                                             result.get("rate_limit_engaged_rows"))
    return row


def check_out(out: Path, resume: bool) -> None:
    """DIR is a directory to start a sweep in (or, with ``resume``, to continue one)."""
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: --out must be a directory")
    meta = out / "sweep.json"
    has = (out / "results").is_dir() and any((out / "results").glob("*.parquet"))
    if has and not resume:
        raise InputError(f"{out}: already holds sweep results; pass --resume to continue "
                         f"(runs already there are skipped) or choose another --out")
    if out.is_dir() and any(out.iterdir()) and not meta.is_file() and not has:
        raise InputError(f"{out}: not empty and not a sweep directory; choose another --out")
    anc = out
    while not anc.exists() and anc.parent != anc:
        anc = anc.parent
    if not anc.is_dir() or not os.access(anc, os.W_OK | os.X_OK):
        raise InputError(f"{out}: --out: {anc} is not a writable directory")
    if anc != out:
        out.parent.mkdir(parents=True, exist_ok=True)
    check_output_dir(out, "--out")  # one sweep at a time writes into DIR (a lock)


def prepare_out(plan: SweepPlan, out: Path, resume: bool, runs: list[Run] | None = None,
                limit: int | None = None) -> None:
    """Check DIR, then write its sweep description and robot files (before any run)."""
    check_out(out, resume)
    meta = out / "sweep.json"
    out.mkdir(parents=True, exist_ok=True)
    for rel, text in plan.robot_texts.items():
        f = out / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        if not f.is_file():
            write_text(f, text, "a robot file")
    doc = {
        "name": plan.name, "description": plan.description, "source": str(plan.path),
        "map": list(plan.map_axes) if plan.map_axes else None, "facet": plan.facet,
        "columns": [{"name": c.name, "kind": c.kind, "label": c.label} for c in plan.columns],
        "tolerances": {"attitude_tol_deg": plan.tolerances.attitude_tol_deg,
                       "ee_tol_mm": plan.tolerances.ee_tol_mm,
                       "allow_rate_limit": plan.tolerances.allow_rate_limit},
        "claims": plan.claims, "product_size": plan.product_size,
        "duplicates": plan.duplicates, "plan_size": len(plan.runs), "limit": limit,
        "keys": [r.key for r in (plan.runs if runs is None else runs)],
        "aliases": [{"key": k, "inputs": inp} for k, inp in plan.aliases],
    }
    write_text(meta, json.dumps(doc, indent=1), "the sweep description")
    write_text(out / "sweep.toml", plan.text, "the sweep file")


def default_workers() -> int:
    """LocalCluster size by default: one worker process per core."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)


#: Seconds the scheduler has to accept the connection, and then to send its handshake.
CONNECT_TIMEOUT_S = 10.0
_ADDRESS = re.compile(r"tcp://(\[[0-9A-Fa-f:.%a-z]+\]|[A-Za-z0-9_.\-]+):([0-9]{1,5})")


def scheduler_address(address: str) -> tuple[str, int]:
    """``(host, port)`` of a ``tcp://HOST:PORT`` address (``[IPv6]`` in brackets); InputError
    with one line for every other form."""
    where = f"--scheduler {address}"
    scheme, sep, _ = address.partition("://")
    if not sep:
        raise InputError(f"{where}: expected an address like tcp://HOST:8786")
    if scheme == "tls":
        raise InputError(f"{where}: tls:// needs Dask's TLS certificates, which spacearm sweep "
                         f"does not take; use tcp:// (on a private network or an SSH tunnel)")
    if scheme != "tcp":
        raise InputError(f"{where}: a {scheme}:// address is not a Dask scheduler's; expected "
                         f"tcp://HOST:8786")
    m = _ADDRESS.fullmatch(address)
    if m is None:
        raise InputError(f"{where}: malformed address; expected tcp://HOST:PORT "
                         f"(an IPv6 host in brackets: tcp://[::1]:8786)")
    host, port = m.group(1).strip("[]"), int(m.group(2))
    if not 0 < port < 65536:
        raise InputError(f"{where}: port {port} is not in 1..65535")
    return host, port


def probe_scheduler(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Connect to ``address`` and read the Dask handshake every scheduler sends first, each
    within ``timeout`` s; InputError (one line) for a server that cannot be reached, never
    answers, or answers something else (a web server). The handshake is returned (echoed)
    and the connection closed, as a client that leaves."""
    import socket

    host, port = scheduler_address(address)
    where = f"--scheduler {address}"
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise InputError(f"{where}: cannot connect ({why})") from None
    got = b""
    try:
        sock.settimeout(timeout)
        deadline = time.monotonic() + timeout
        need = 8
        while len(got) < need:
            sock.settimeout(max(0.001, deadline - time.monotonic()))
            chunk = sock.recv(need - len(got))
            if not chunk:
                raise ConnectionError("closed the connection")
            got += chunk
            if len(got) == 8:
                (n,) = struct.unpack("<Q", got)
                if got[:4].isalpha() or not 16 <= n <= 64 * 1024:
                    raise ValueError
                need = 8 + n
        _check_handshake(got[8:])
        sock.settimeout(1.0)
        sock.sendall(got)  # our handshake: the same fields
    except TimeoutError:
        raise InputError(f"{where}: no Dask handshake within {timeout:g} s (the server "
                         f"accepts connections but does not answer: not a Dask "
                         f"scheduler?)") from None
    except (ValueError, ConnectionError, OSError) as exc:
        with contextlib.suppress(OSError):  # a little more of what it sent, to name it
            sock.settimeout(0.5)
            got += sock.recv(64)
        shown = got[:32].decode("ascii", "replace").split("\r")[0]
        what = f"it sent {shown!r}" if got else str(exc) or "no answer"
        raise InputError(f"{where}: not a Dask scheduler ({what}: not the Dask "
                         f"protocol)") from None
    finally:
        sock.close()


def _check_handshake(body: bytes) -> None:
    """The frames of a Dask comm message holding the handshake map (ValueError otherwise)."""
    import msgpack

    if len(body) < 16:
        raise ValueError
    (k,) = struct.unpack_from("<Q", body)
    if not 1 <= k <= 16 or len(body) < 8 * (1 + k):
        raise ValueError
    lengths = struct.unpack_from(f"<{k}Q", body, 8)
    start = 8 * (1 + k)
    if start + sum(lengths) != len(body):
        raise ValueError
    try:
        msg = msgpack.loads(body[start:start + lengths[0]])
    except Exception:  # noqa: BLE001 (any decoding error: not a handshake)
        raise ValueError from None
    if not isinstance(msg, dict) or "python" not in msg or "pickle-protocol" not in msg:
        raise ValueError


def make_client(scheduler: str | None, workers: int | None):
    """A Dask client: on ``scheduler`` if given (its handshake checked first, bounded in
    time: :func:`probe_scheduler`), else on a new LocalCluster of processes."""
    from distributed import Client, LocalCluster

    if scheduler:
        probe_scheduler(scheduler)
        try:
            return Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s"), None
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            why = " ".join(str(exc).split())[:200] or f"{type(exc).__name__}: no answer to the "\
                f"client's registration within {CONNECT_TIMEOUT_S:g} s"
            raise InputError(f"--scheduler {scheduler}: cannot connect ({why})") from None
    n = workers or default_workers()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                           host="127.0.0.1")
    return Client(cluster), cluster


def run_sweep(plan: SweepPlan, out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, limit: int | None = None, resume: bool = False,
              stream: TextIO | None = None, tty: bool | None = None,
              run_timeout: float | None = None) -> SweepOutcome:
    """Run the plan's runs not yet in ``out``; rows stream to ``out/results``. Each run has
    ``run_timeout`` seconds (default: from its estimated cost, :meth:`SweepPlan.payload`);
    one that overruns is a row with status ``timeout``."""
    out = Path(out)
    runs = list(plan.runs[:limit] if limit is not None else plan.runs)
    check_out(out, resume)
    store = ResultStore(out, schema(plan.columns))
    store.clean()
    done = store.keys()
    todo = [r for r in runs if r.key not in done]
    skipped = len(runs) - len(todo)
    stream = stream or sys.stderr
    statuses: dict[str, int] = {}
    outcome = SweepOutcome(len(runs), skipped, 0, statuses)
    if skipped:
        print(f"[{plan.name}] {skipped} of {len(runs)} runs already in {out}: skipped",
              file=stream)
    if not todo:
        prepare_out(plan, out, resume, runs, limit)
        return outcome
    from distributed import as_completed
    from distributed.client import FutureCancelledError

    try:
        from distributed.scheduler import KilledWorker
    except ImportError:  # pragma: no cover
        KilledWorker = RuntimeError  # noqa: N806

    client, cluster = make_client(scheduler, workers)  # before writing: a bad address
    prog = Progress(len(todo), stream, label=plan.name, tty=tty)  # leaves DIR untouched
    by_key = {f"spacearm-run-{r.key}": r for r in todo}
    try:
        prepare_out(plan, out, resume, runs, limit)
        futures = [client.submit(run_payload, plan.payload(r, run_timeout), key=k, pure=False)
                   for k, r in by_key.items()]
        for fut in as_completed(futures):
            run = by_key[fut.key]
            try:
                result = fut.result()
            except KilledWorker as exc:
                result = _broken("lost", f"the workers running it died ({exc})")
            except FutureCancelledError as exc:
                raise RunFailure(f"the Dask scheduler cancelled run {run.key} ({exc}); "
                                 f"{outcome.ran} rows written to {out}/results") from None
            except Exception as exc:  # noqa: BLE001 (the worker function never raises)
                result = _broken("error", f"{type(exc).__name__}: {exc}")
            row = row_of(plan, run, result)
            store.write(row)
            fut.release()
            outcome.ran += 1
            statuses[result["status"]] = statuses.get(result["status"], 0) + 1
            prog.update(result["status"] not in ("met", "missed"), row["success"])
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        prog.close()
        _close(client, cluster)
        store.compact()
    return outcome


def _broken(status: str, reason: str) -> dict[str, Any]:
    from spacearm.experiments.sweep.worker import RESULT_FIELDS

    r: dict[str, Any] = dict.fromkeys(RESULT_FIELDS)
    r["status"], r["reason"] = status, " ".join(reason.split())[:500]
    return r


def _close(client, cluster) -> None:
    try:
        client.close(timeout=5)
    except Exception:  # noqa: BLE001 (closing after an interrupt: best effort)
        pass
    if cluster is not None:
        try:
            cluster.close(timeout=10)
        except Exception:  # noqa: BLE001
            pass


__all__ = ["BROKEN", "Progress", "SweepOutcome", "check_out", "prepare_out", "row_of", "run_sweep"]
