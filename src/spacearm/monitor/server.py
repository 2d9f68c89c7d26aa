"""The monitor's web server (aiohttp): live page, JSON API, WebSocket telemetry, recording.

Security model (see ``docs/monitor.md``): bind 127.0.0.1 only; Host header allow-list (DNS
rebinding); Origin check on every state-changing request and on the WebSocket upgrade; a random
per-run token (header, or an HttpOnly SameSite=Strict cookie set by ``/?token=``) compared in
constant time; parameter changes validated all-or-nothing (known name, right type, finite, in
range; never clamped), rate-limited and recorded; request, message and client-count caps; CSP
``default-src 'self'`` on every response; no access log (URLs may carry the token).

The server runs the loop (bind, poll the source, downsample, fan out, stop); the state it
shares with the routes and middlewares (:mod:`.handlers`) is the hub's (:mod:`.hub`), the
rules are :mod:`.security`'s, the per-client queues :mod:`.fanout`'s and the MCAP file
:mod:`.recording`'s.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import secrets
import signal
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from aiohttp import web

from spacearm.monitor.foxglove import foxglove_channels
from spacearm.monitor.handlers import Handlers
from spacearm.monitor.hub import MonitorHub
from spacearm.monitor.recording import Recording
from spacearm.monitor.security import (
    LOCAL_HOSTS,
    ConnectionCap,
    Limits,
    validate_changes,
)
from spacearm.monitor.source import OVER_STATES, MonitorSource
from spacearm.telemetry.display import derive
from spacearm.telemetry.mcap import McapRecorder, dumps, dumps_clean, rows_to_lists

__all__ = ["Limits", "MonitorServer", "run_monitor", "validate_changes"]

log = logging.getLogger("spacearm.monitor")


class MonitorServer:
    """One monitor: serves ``source`` on ``host:port`` until :meth:`stop`.

    Use :meth:`serve` inside an event loop, :meth:`start_in_thread` to run it in a background
    thread, or :func:`run_monitor` to block. ``port=0`` picks a free port; ``token=None`` a
    random one (``secrets.token_urlsafe(24)``). Only 127.0.0.1/localhost is bound unless
    ``allow_remote=True``. ``allow_embed``: pages of localhost origins may show the page in a
    frame (a Jupyter notebook; :func:`~spacearm.monitor.security.frame_headers`).
    """

    def __init__(self, source: MonitorSource, host: str = "127.0.0.1", port: int = 0,
                 token: str | None = None, record: str | os.PathLike[str] | None = None, *,
                 allow_remote: bool = False, robot_meta: dict | None = None,
                 limits: Limits | None = None,
                 extra_allowed_hosts: tuple[str, ...] = (), view: Any = None,
                 allow_embed: bool = False) -> None:
        if host == "localhost":
            host = "127.0.0.1"
        if host != "127.0.0.1" and not allow_remote:
            raise ValueError(
                f"refusing to bind {host!r}: the monitor binds 127.0.0.1 only (use an SSH "
                "tunnel for remote use, or pass allow_remote=True deliberately)")
        if token is not None and len(token) < 16:
            raise ValueError("token must have at least 16 characters")
        self.host = host
        self.requested_port = int(port)
        #: the state the server and its handlers share (hub.py)
        self.hub = MonitorHub(source, token or secrets.token_urlsafe(24), limits or Limits(),
                              Path(record) if record is not None else None, bool(allow_embed))
        self.robot_meta = robot_meta
        self.view = view   # a ViewApi (view_api.py): the 3D view's routes, behind the guards
        self.allow_remote = allow_remote
        self.extra_allowed_hosts = tuple(extra_allowed_hosts)
        self._t_index = self.columns.index("t") if "t" in self.columns else None
        self._handlers = Handlers(self.hub)
        self._last_sent_t = -math.inf
        #: the run's first row: displacements on the page are measured from it (display.derive)
        self._origin: np.ndarray | None = None
        self._run_over = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_event: asyncio.Event | None = None
        self._runner: web.AppRunner | None = None
        self._listener: asyncio.base_events.Server | None = None
        self._cap: ConnectionCap | None = None
        self._poll_task: asyncio.Task | None = None
        self._thread: threading.Thread | None = None
        self._thread_error: BaseException | None = None

    # -- properties -------------------------------------------------------------------------------
    @property
    def source(self) -> MonitorSource:
        return self.hub.source

    @property
    def token(self) -> str:
        return self.hub.token

    @property
    def limits(self) -> Limits:
        return self.hub.limits

    @property
    def allow_embed(self) -> bool:
        return self.hub.allow_embed

    @property
    def port(self) -> int:
        """The bound port (0 before :meth:`start`)."""
        return self.hub.port

    @property
    def record_path(self) -> Path | None:
        return self.hub.record_path

    @property
    def recording(self) -> Recording:
        return self.hub.recording

    @property
    def columns(self) -> list[str]:
        """The source's (recorded) columns."""
        return self.hub.columns

    @property
    def page_columns(self) -> list[str]:
        """The columns the page gets: the source's with the display ones appended."""
        return self.hub.page_columns

    @property
    def schema(self) -> list[dict]:
        return self.hub.schema

    @property
    def plots(self) -> list[dict]:
        return self.hub.plots

    @property
    def param_log(self) -> list[dict]:
        """Accepted parameter changes (also recorded), newest last."""
        return self.hub.param_log

    @property
    def recorder(self) -> McapRecorder | None:
        """The MCAP recorder (``None`` without ``record``): :attr:`recording`'s."""
        return self.recording.recorder

    @property
    def record_error(self) -> str | None:
        """The recording's failure (one line), if it failed."""
        return self.recording.error

    @property
    def on_record_error(self) -> Callable[[str], None] | None:
        """Who to tell when the recording fails (e.g. the rt supervisor)."""
        return self.recording.on_error

    @on_record_error.setter
    def on_record_error(self, fn: Callable[[str], None] | None) -> None:
        self.recording.on_error = fn

    @property
    def url(self) -> str:
        """The URL to open (carries the token)."""
        return f"http://{self.host}:{self.port}/?token={self.token}"

    @property
    def base_url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def cookie_name(self) -> str:
        return self.hub.cookie_name

    # -- lifecycle -------------------------------------------------------------------------------
    async def start(self) -> str:
        """Bind, start the recorder and the poll task; returns :attr:`url`."""
        self._loop = asyncio.get_running_loop()
        self._stop_event = asyncio.Event()
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.host, self.requested_port))
            sock.listen(64)
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        hub = self.hub
        hub.port = sock.getsockname()[1]
        hosts = {f"{h}:{hub.port}" for h in LOCAL_HOSTS}
        if self.allow_remote and self.host != "127.0.0.1":
            hosts.add(f"{self.host}:{hub.port}")
        hosts.update(self.extra_allowed_hosts)
        hub.allowed_hosts = frozenset(hosts)
        hub.allowed_origins = frozenset(f"http://{h}" for h in hosts)
        hub.recording.open(hub.columns, hub.safe(hub.source.scenario, {}), self.robot_meta,
                           hub.safe(hub.source.params, {}),
                            foxglove_channels(self.view.robots[0])
                            if self.view and self.view.robots else None)
        app = web.Application(middlewares=self._handlers.middlewares,
                              client_max_size=self.limits.max_body)
        self._handlers.add_routes(app.router)
        from spacearm.monitor.view_api import (
            ViewApi,  # the 3D view's routes (an empty scene without a robot)
        )
        (self.view if self.view is not None else ViewApi([])).add_routes(app.router)
        # keepalive_timeout: aiohttp closes a connection whose request is not complete by
        # then (idle from the start, half-open, or a request trickling in), and an idle
        # keep-alive one; ConnectionCap bounds how many are open at once
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False,
                                     shutdown_timeout=1.0, keepalive_timeout=self.limits.idle_s)
        await self._runner.setup()
        assert self._runner.server is not None
        self._cap = ConnectionCap(self._runner.server, self.limits.max_connections)
        self._listener = await self._loop.create_server(self._cap, sock=sock)
        hub.last_params = hub.safe(hub.source.params, {})
        self._poll_task = asyncio.create_task(self._poll(), name="spacearm-monitor-poll")
        return self.url

    def stop(self) -> None:
        """Ask the server to stop (thread-safe, idempotent)."""
        loop, ev = self._loop, self._stop_event
        if loop is None or ev is None or loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(ev.set)

    async def wait_stopped(self) -> None:
        assert self._stop_event is not None, "start() first"
        await self._stop_event.wait()

    async def close(self) -> None:
        """Stop polling, close clients, finish the recording, release the port."""
        if self._poll_task is not None:
            self._poll_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._poll_task
            self._poll_task = None
        self._drain_final()
        for c in list(self.hub.clients):
            with contextlib.suppress(Exception):
                await c.ws.close(code=1001, message=b"monitor stopped")
        if self._listener is not None:
            self._listener.close()
            self._listener = None
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None
        self.recording.close()

    async def serve(self, on_ready: Callable[[str], None] | None = None,
                    handle_signals: bool = False, print_url: bool = True) -> None:
        """Start, announce the URL, run until :meth:`stop` (or SIGTERM/SIGINT), close."""
        url = await self.start()
        try:
            if handle_signals:
                loop = asyncio.get_running_loop()
                for sig in (signal.SIGTERM, signal.SIGINT):
                    with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                        loop.add_signal_handler(sig, self.stop)
            if print_url:
                print(f"monitor: {url}", flush=True)
            if on_ready is not None:
                on_ready(url)
            await self.wait_stopped()
        finally:
            await self.close()

    def start_in_thread(self, timeout: float = 10.0) -> str:
        """Run the server in a daemon thread with its own event loop; returns :attr:`url`."""
        ready = threading.Event()

        def main() -> None:
            try:
                asyncio.run(self.serve(on_ready=lambda _u: ready.set(), print_url=False))
            except BaseException as e:  # reported to the starting thread
                self._thread_error = e
                ready.set()

        self._thread = threading.Thread(target=main, name="spacearm-monitor", daemon=True)
        self._thread.start()
        if not ready.wait(timeout):
            raise TimeoutError("monitor did not start in time")
        if self._thread_error is not None:
            raise self._thread_error
        return self.url

    def join(self, timeout: float | None = 10.0) -> None:
        """Stop and wait for the thread started by :meth:`start_in_thread`."""
        self.stop()
        if self._thread is not None:
            self._thread.join(timeout)

    # -- the poll loop ---------------------------------------------------------------------------
    def _ingest(self) -> None:
        rows = self.hub.safe(self.source.read_new, None)
        if rows is None or len(rows) == 0:
            return
        self.recording.add_rows(rows)
        # downsample for the clients: at most max_rows_per_s rows per second of sim time
        min_dt = 0.999 / self.limits.max_rows_per_s
        ti = self._t_index
        if self._origin is None:
            self._origin = np.array(rows[0], dtype=float)
        # (origin, kept rows) per run: a new run on the same bus starts its own displacements
        parts: list[tuple[np.ndarray, list[int]]] = [(self._origin, [])]
        if ti is None:
            parts[0][1].extend(range(len(rows)))
        else:
            for i, t in enumerate(rows[:, ti].tolist()):
                if t < self._last_sent_t - 1.0:   # time went back: a new run on the same bus
                    self._last_sent_t = -math.inf
                    self._origin = np.array(rows[i], dtype=float)
                    parts.append((self._origin, []))
                if t >= self._last_sent_t + min_dt:
                    parts[-1][1].append(i)
                    self._last_sent_t = t
        out = [r for origin, keep in parts if keep
               for r in rows_to_lists(derive(self.columns, rows[keep], origin))]
        if not out:
            return
        self.hub.history.extend(out)
        if self.hub.clients:
            plain = dumps_clean({"type": "telemetry", "rows": out})
            for c in list(self.hub.clients):
                c.offer(plain if c.sent_columns else self.hub.telemetry_msg(c, out))

    def _drain_final(self) -> None:
        with contextlib.suppress(Exception):
            self._ingest()
        if self.recording.active:
            self.recording.add_status(self.hub.safe(self.source.status, {}))

    async def _poll(self) -> None:
        lim = self.limits
        period = 1.0 / lim.poll_hz
        next_tick = time.monotonic()
        next_status = next_params = next_record = 0.0
        while True:
            self._ingest()
            now = time.monotonic()
            if now >= next_status:
                next_status = now + 1.0 / lim.status_hz
                self.hub.last_status = dict(self.hub.safe(self.source.status, {"state": "unknown"}))
                self.hub.broadcast(dumps({"type": "status", **self.hub.status()}))
                state = self.hub.last_status.get("state")
                if self.recording.active and (now >= next_record or state != "running"):
                    next_record = now + lim.record_status_s
                    self.recording.add_status(self.hub.last_status)
                if state in OVER_STATES and not self._run_over:
                    self._run_over = True
                    self._drain_final()     # the last rows and status, then a complete file
                    self.recording.close()
                    log.info("monitor: run %s; recording closed", state)
            if now >= next_params:
                next_params = now + 1.0
                p = self.hub.safe(self.source.params, self.hub.last_params)
                if p != self.hub.last_params:
                    self.hub.last_params = p
                    self.hub.broadcast(dumps({"type": "params", "params": p}))
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay < -period:          # fell behind (a slow source): don't try to catch up
                next_tick = time.monotonic()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))



def run_monitor(source: MonitorSource, host: str = "127.0.0.1", port: int = 0,
                token: str | None = None, record: Path | None = None,
                on_ready: Callable[[str], None] | None = None, *, allow_remote: bool = False,
                stop_event: threading.Event | None = None, robot_meta: dict | None = None,
                limits: Limits | None = None, handle_signals: bool | None = None,
                view: Any = None,
                on_record_error: Callable[[str], None] | None = None,
                allow_embed: bool = False) -> None:
    """Serve ``source`` until stopped; blocks. Prints ``monitor: URL`` and calls ``on_ready(URL)``.

    Stops on SIGTERM/SIGINT (when called from the main thread) or when ``stop_event`` (a
    ``threading.Event``) is set from another thread. The page keeps serving after the run has
    finished, showing the final state, until stopped.
    """
    server = MonitorServer(source, host, port, token, record, allow_remote=allow_remote,
                           robot_meta=robot_meta, limits=limits, view=view,
                           allow_embed=allow_embed)
    server.on_record_error = on_record_error
    if handle_signals is None:
        handle_signals = threading.current_thread() is threading.main_thread()

    async def main() -> None:
        watcher = None
        if stop_event is not None:
            async def watch() -> None:
                while not stop_event.is_set():
                    await asyncio.sleep(0.1)
                server.stop()
            watcher = asyncio.create_task(watch())
        try:
            await server.serve(on_ready=on_ready, handle_signals=handle_signals)
        finally:
            if watcher is not None:
                watcher.cancel()

    asyncio.run(main())
