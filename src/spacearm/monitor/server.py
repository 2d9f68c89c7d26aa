"""The monitor's web server (aiohttp): live page, JSON API, WebSocket telemetry, recording.

Security model (see ``docs/monitor.md``): bind 127.0.0.1 only; Host header allow-list (DNS
rebinding); Origin check on every state-changing request and on the WebSocket upgrade; a random
per-run token (header, or an HttpOnly SameSite=Strict cookie set by ``/?token=``) compared in
constant time; parameter changes validated all-or-nothing (known name, right type, finite, in
range; never clamped), rate-limited and recorded; request, message and client-count caps; CSP
``default-src 'self'`` on every response; no access log (URLs may carry the token).
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import importlib.resources
import logging
import math
import os
import secrets
import signal
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from spacearm.monitor.fanout import Client
from spacearm.monitor.foxglove import foxglove_channels
from spacearm.monitor.security import (
    CSP,
    LOCAL_HOSTS,
    Limits,
    TokenBucket,
    strict_json,
    validate_changes,
)
from spacearm.monitor.source import MonitorSource
from spacearm.telemetry.display import derive, describe, display_columns, plots_for
from spacearm.telemetry.mcap import McapRecorder, dumps, dumps_clean, rows_to_lists
from spacearm.telemetry.outputs import OutputError

__all__ = ["Limits", "MonitorServer", "run_monitor", "validate_changes"]

log = logging.getLogger("spacearm.monitor")

_STATIC_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css",
                 ".txt": "text/plain", ".svg": "image/svg+xml"}


def _load_static() -> dict[str, tuple[bytes, str]]:
    """The page's files, read once: ``{url path: (bytes, content type)}`` (a fixed allow-list)."""
    root = importlib.resources.files("spacearm.monitor") / "static"
    out: dict[str, tuple[bytes, str]] = {}

    def walk(node: Any, prefix: str) -> None:
        for child in node.iterdir():
            if child.is_dir():
                walk(child, f"{prefix}{child.name}/")
            else:
                ext = os.path.splitext(child.name)[1]
                if ext in _STATIC_TYPES:
                    ctype = _STATIC_TYPES[ext]
                    out[f"{prefix}{child.name}"] = (child.read_bytes(), ctype)
            if child.name.endswith("LICENSE"):
                out[f"{prefix}{child.name}"] = (child.read_bytes(), "text/plain")
    walk(root, "")
    return out


class MonitorServer:
    """One monitor: serves ``source`` on ``host:port`` until :meth:`stop`.

    Use :meth:`serve` inside an event loop, :meth:`start_in_thread` to run it in a background
    thread, or :func:`run_monitor` to block. ``port=0`` picks a free port; ``token=None`` a
    random one (``secrets.token_urlsafe(24)``). Only 127.0.0.1/localhost is bound unless
    ``allow_remote=True``.
    """

    def __init__(self, source: MonitorSource, host: str = "127.0.0.1", port: int = 0,
                 token: str | None = None, record: str | os.PathLike[str] | None = None, *,
                 allow_remote: bool = False, robot_meta: dict | None = None,
                 limits: Limits | None = None,
                 extra_allowed_hosts: tuple[str, ...] = (), view: Any = None) -> None:
        if host == "localhost":
            host = "127.0.0.1"
        if host != "127.0.0.1" and not allow_remote:
            raise ValueError(
                f"refusing to bind {host!r}: the monitor binds 127.0.0.1 only (use an SSH "
                "tunnel for remote use, or pass allow_remote=True deliberately)")
        if token is not None and len(token) < 16:
            raise ValueError("token must have at least 16 characters")
        self.source = source
        self.host = host
        self.requested_port = int(port)
        self.port = 0
        self.token = token or secrets.token_urlsafe(24)
        self.record_path = Path(record) if record is not None else None
        self.robot_meta = robot_meta
        self.view = view   # a ViewApi (view_api.py): the 3D view's routes, behind the guards
        self.limits = limits or Limits()
        self.allow_remote = allow_remote
        self.extra_allowed_hosts = tuple(extra_allowed_hosts)
        self.allowed_hosts: frozenset[str] = frozenset()
        self.allowed_origins: frozenset[str] = frozenset()
        self.recorder: McapRecorder | None = None
        #: the recording's failure (one line), and who to tell (e.g. the rt supervisor)
        self.record_error: str | None = None
        self.on_record_error: Callable[[str], None] | None = None
        self.columns = list(source.columns)   # the source's (recorded) columns
        #: what the page gets: the columns with the display ones appended, their schema
        #: entries and the plots (spacearm.telemetry.display)
        self.page_columns = display_columns(self.columns)
        self.schema = describe(self.page_columns)
        self.plots = plots_for(self.page_columns)
        self._t_index = self.columns.index("t") if "t" in self.columns else None
        self._static = _load_static()
        self._clients: set[Client] = set()
        self._bucket = TokenBucket(self.limits.post_rate, self.limits.post_burst)
        self._history: deque[list] = deque(
            maxlen=max(1, int(self.limits.history_s * self.limits.max_rows_per_s)))
        self._last_sent_t = -math.inf
        self._last_status: dict = {}
        self._last_params: dict = {}
        self._run_over = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_event: asyncio.Event | None = None
        self._runner: web.AppRunner | None = None
        self._poll_task: asyncio.Task | None = None
        self._thread: threading.Thread | None = None
        self._thread_error: BaseException | None = None
        self.param_log: list[dict] = []   # accepted changes (also recorded), newest last

    # -- properties -------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The URL to open (carries the token)."""
        return f"http://{self.host}:{self.port}/?token={self.token}"

    @property
    def base_url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def cookie_name(self) -> str:
        # Cookies are not port-scoped: name per port so two monitors don't overwrite each other.
        return f"spacearm_monitor_{self.port}"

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
        self.port = sock.getsockname()[1]
        hosts = {f"{h}:{self.port}" for h in LOCAL_HOSTS}
        if self.allow_remote and self.host != "127.0.0.1":
            hosts.add(f"{self.host}:{self.port}")
        hosts.update(self.extra_allowed_hosts)
        self.allowed_hosts = frozenset(hosts)
        self.allowed_origins = frozenset(f"http://{h}" for h in hosts)
        if self.record_path is not None:
            params = self._safe(self.source.params, {})
            self.recorder = McapRecorder(self.record_path, self.columns,
                                         self._safe(self.source.scenario, {}), self.robot_meta,
                                         params=params,
                                         extra_channels=foxglove_channels(self.view.robots[0])
                                         if self.view and self.view.robots else None)
        app = web.Application(middlewares=[self._headers_mw, self._guard_mw],
                              client_max_size=self.limits.max_body)
        app.router.add_get("/", self._page)
        app.router.add_get("/static/{name:.+}", self._static_file)
        app.router.add_get("/favicon.ico", self._favicon)
        app.router.add_get("/api/params", self._get_params)
        app.router.add_post("/api/params", self._post_params)
        app.router.add_get("/api/status", self._get_status)
        app.router.add_get("/ws", self._ws)
        from spacearm.monitor.view_api import (
            ViewApi,  # the 3D view's routes (an empty scene without a robot)
        )
        (self.view if self.view is not None else ViewApi([])).add_routes(app.router)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False,
                                     shutdown_timeout=1.0)
        await self._runner.setup()
        await web.SockSite(self._runner, sock).start()
        self._last_params = self._safe(self.source.params, {})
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
        for c in list(self._clients):
            with contextlib.suppress(Exception):
                await c.ws.close(code=1001, message=b"monitor stopped")
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None
        self._close_recorder()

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

    # -- helpers ---------------------------------------------------------------------------------
    def _safe(self, fn: Callable[[], Any], default: Any) -> Any:
        try:
            return fn()
        except Exception:  # the source must never take the monitor down
            log.exception("monitor: source call %s failed", getattr(fn, "__name__", fn))
            return default

    def _check_token(self, candidate: str | None) -> bool:
        if not candidate:
            return False
        return hmac.compare_digest(candidate.encode("utf-8", "replace"), self.token.encode())

    def _status(self) -> dict:
        st = dict(self._last_status) if self._last_status else dict(
            self._safe(self.source.status, {"state": "unknown"}))
        st["recording"] = str(self.record_path) if self.record_path else None
        st["recording_closed"] = bool(self.recorder is None or self.recorder.closed)
        if self.record_error:
            st["recording_error"] = self.record_error
        st["clients"] = len(self._clients)
        return st

    def _close_recorder(self) -> None:
        if self.recorder is not None and not self.recorder.closed:
            try:
                self.recorder.close()
            except OutputError as e:
                self._record_failed(e)
            except Exception:
                log.exception("monitor: closing the recording failed")

    def _record_failed(self, exc: OutputError) -> None:
        """The recording cannot go on (disk full): say so once, in the status and upwards."""
        if self.record_error is None:
            self.record_error = str(exc)
            if self.on_record_error is not None:  # the rt supervisor says it, in one line
                self.on_record_error(str(exc))
            else:
                log.error("monitor: %s", exc)

    def _broadcast(self, msg: str) -> None:
        for c in list(self._clients):
            c.offer(msg)

    # -- middlewares -----------------------------------------------------------------------------
    @web.middleware
    async def _headers_mw(self, request: web.Request, handler: Callable) -> web.StreamResponse:
        try:
            resp = await handler(request)
        except web.HTTPException as e:
            resp = web.Response(status=e.status, text=e.text or e.reason,
                                content_type="text/plain")
        if not resp.prepared:
            h = resp.headers
            h["Content-Security-Policy"] = CSP
            h["X-Content-Type-Options"] = "nosniff"
            h["Referrer-Policy"] = "no-referrer"
            h["X-Frame-Options"] = "DENY"
            h["Cross-Origin-Resource-Policy"] = "same-origin"
            h["Cache-Control"] = "no-store"
            h["Server"] = "spacearm-monitor"
        return resp

    @web.middleware
    async def _guard_mw(self, request: web.Request, handler: Callable) -> web.StreamResponse:
        if request.headers.get("Host", "") not in self.allowed_hosts:
            return _error(421, "unknown Host header (only 127.0.0.1:P and localhost:P)",
                          json_body=request.path.startswith("/api"))
        origin = request.headers.get("Origin")
        state_changing = request.method not in ("GET", "HEAD", "OPTIONS")
        if origin is not None and (state_changing or request.path == "/ws"):
            if origin not in self.allowed_origins:
                return _error(403, f"foreign Origin {origin!r} refused",
                              json_body=request.path.startswith("/api"))
        authorized, via_query = self._authorize(request)
        if not authorized:
            if request.path == "/":
                return web.Response(
                    status=401, content_type="text/plain",
                    text="401 Unauthorized: open the URL the monitor printed "
                         "(http://127.0.0.1:PORT/?token=...).\n")
            return _error(401, "missing or wrong token", json_body=True)
        resp = await handler(request)
        if via_query and request.path == "/" and isinstance(resp, web.Response):
            resp.set_cookie(self.cookie_name, self.token, httponly=True, samesite="Strict",
                            path="/")
        return resp

    def _authorize(self, request: web.Request) -> tuple[bool, bool]:
        auth = request.headers.get("Authorization")
        if auth is not None:
            scheme, _, cred = auth.partition(" ")
            return (scheme.lower() == "bearer" and self._check_token(cred.strip()), False)
        if self._check_token(request.cookies.get(self.cookie_name)):
            return True, False
        if request.path in ("/", "/ws") and "token" in request.query:
            ok = self._check_token(request.query.get("token"))
            return ok, ok
        return False, False

    # -- handlers --------------------------------------------------------------------------------
    async def _page(self, request: web.Request) -> web.Response:
        body, ctype = self._static["index.html"]
        return web.Response(body=body, content_type=ctype, charset="utf-8")

    async def _static_file(self, request: web.Request) -> web.Response:
        item = self._static.get(request.match_info["name"])
        if item is None:
            raise web.HTTPNotFound(text="not found")
        body, ctype = item
        return web.Response(body=body, content_type=ctype, charset="utf-8")

    async def _favicon(self, request: web.Request) -> web.Response:
        raise web.HTTPMovedPermanently("/static/favicon.svg")

    async def _get_params(self, request: web.Request) -> web.Response:
        return _json(self._safe(self.source.params, {}))

    async def _get_status(self, request: web.Request) -> web.Response:
        return _json(self._status())

    async def _post_params(self, request: web.Request) -> web.Response:
        if not self._bucket.take(request.remote or "?"):
            resp = _error(429, "too many parameter changes; slow down", json_body=True)
            resp.headers["Retry-After"] = "1"
            return resp
        ctype = request.content_type
        if ctype != "application/json":
            return _error(415, "Content-Type must be application/json", json_body=True)
        if request.content_length is not None and request.content_length > self.limits.max_body:
            return _error(413, f"body larger than {self.limits.max_body} bytes", json_body=True)
        try:
            body = await request.read()
        except web.HTTPRequestEntityTooLarge:
            return _error(413, f"body larger than {self.limits.max_body} bytes", json_body=True)
        try:
            changes = strict_json(body)
        except RecursionError:  # e.g. 10 000 nested arrays: not a parameter object anyway
            return _error(400, "body is not a flat JSON object (nested too deeply)",
                          json_body=True)
        except (ValueError, UnicodeDecodeError) as e:
            return _error(400, f"body is not valid JSON: {e}", json_body=True)
        if not isinstance(changes, dict):
            return _error(400, "the body must be a JSON object {NAME: value, ...}",
                          json_body=True)
        if not changes:
            return _error(400, "no parameters given", json_body=True)
        status = self._safe(self.source.status, {})
        if status.get("state", "running") != "running":
            return _error(409, f"the run is {status.get('state')}: parameters can no longer "
                               "change", json_body=True)
        table = self._safe(self.source.params, {})
        accepted, errors = validate_changes(table, changes)
        if errors:
            return _json({"ok": False, "error": "; ".join(errors.values()), "errors": errors},
                         status=422)
        check = getattr(self.source, "check_params", None)  # combinations with a known bound
        why = self._safe(lambda: check(accepted), None) if check is not None else None
        if why:
            return _json({"ok": False, "error": why, "errors": {"": why}}, status=422)
        try:
            self.source.apply_params(accepted)
        except Exception as e:
            log.exception("monitor: apply_params failed")
            return _error(503, f"the run did not take the change: {e}", json_body=True)
        values = {k: v.get("value") for k, v in self._safe(self.source.params, table).items()}
        values.update(accepted)
        wall = time.time()
        t = status.get("t")
        entry = {"t": t, "wall_time": wall, "changes": accepted, "values": values}
        self.param_log.append(entry)
        if self.recorder is not None:
            try:
                self.recorder.add_params(t, accepted, values, wall_time=wall)
            except OutputError as e:
                self._record_failed(e)
            except Exception:
                log.exception("monitor: recording a parameter change failed")
        table = self._safe(self.source.params, table)
        for k, v in accepted.items():
            if k in table:
                table[k] = {**table[k], "value": v}
        self._last_params = table
        self._broadcast(dumps({"type": "params", "params": table}))
        return _json({"ok": True, **entry})

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        if len(self._clients) >= self.limits.max_clients:
            return _error(503, f"too many clients (max {self.limits.max_clients})",
                          json_body=True)
        ws = web.WebSocketResponse(max_msg_size=self.limits.max_ws_message, heartbeat=20.0)
        ws.headers["Content-Security-Policy"] = CSP
        await ws.prepare(request)
        client = Client(ws, asyncio.Queue(self.limits.client_queue))
        self._clients.add(client)
        sender = asyncio.create_task(self._sender(client))
        try:
            client.offer(dumps({"type": "hello", "columns": self.page_columns,
                                "schema": self.schema, "plots": self.plots,
                                "recording": self._status()["recording"],
                                "max_rows_per_s": self.limits.max_rows_per_s}))
            hist = list(self._history)
            for i in range(0, len(hist), 1000):
                client.offer(self._telemetry_msg(client, hist[i:i + 1000]))
            client.offer(dumps({"type": "status", **self._status()}))
            client.offer(dumps({"type": "params", "params": self._last_params}))
            async for msg in ws:   # clients have nothing to say; oversize -> closed (1009)
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self._clients.discard(client)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender
        return ws

    async def _sender(self, client: Client) -> None:
        while True:
            msg = await client.queue.get()
            try:
                await client.ws.send_str(msg)
            except (ConnectionError, RuntimeError):
                return

    def _telemetry_msg(self, client: Client, rows: list) -> str:
        if not client.sent_columns:
            client.sent_columns = True
            return dumps_clean({"type": "telemetry", "columns": self.page_columns,
                                "rows": rows})
        return dumps_clean({"type": "telemetry", "rows": rows})

    # -- the poll loop ---------------------------------------------------------------------------
    def _ingest(self) -> None:
        rows = self._safe(self.source.read_new, None)
        if rows is None or len(rows) == 0:
            return
        if self.recorder is not None and not self.recorder.closed:
            try:
                self.recorder.add_rows(rows)
            except OutputError as e:
                self._record_failed(e)
            except Exception:
                log.exception("monitor: recording telemetry failed")
        # downsample for the clients: at most max_rows_per_s rows per second of sim time
        min_dt = 0.999 / self.limits.max_rows_per_s
        ti = self._t_index
        if ti is None:
            keep = list(range(len(rows)))
        else:
            keep = []
            for i, t in enumerate(rows[:, ti].tolist()):
                if t < self._last_sent_t - 1.0:   # time went back: a new run on the same bus
                    self._last_sent_t = -math.inf
                if t >= self._last_sent_t + min_dt:
                    keep.append(i)
                    self._last_sent_t = t
        if not keep:
            return
        out = rows_to_lists(derive(self.columns, rows[keep]))
        self._history.extend(out)
        if self._clients:
            plain = dumps_clean({"type": "telemetry", "rows": out})
            for c in list(self._clients):
                c.offer(plain if c.sent_columns else self._telemetry_msg(c, out))

    def _drain_final(self) -> None:
        with contextlib.suppress(Exception):
            self._ingest()
        if self.recorder is not None and not self.recorder.closed:
            try:
                self.recorder.add_status(self._safe(self.source.status, {}))
            except OutputError as e:
                self._record_failed(e)
            except Exception:
                pass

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
                self._last_status = dict(self._safe(self.source.status, {"state": "unknown"}))
                self._broadcast(dumps({"type": "status", **self._status()}))
                state = self._last_status.get("state")
                if self.recorder is not None and not self.recorder.closed and (
                        now >= next_record or state != "running"):
                    next_record = now + lim.record_status_s
                    try:
                        self.recorder.add_status(self._last_status)
                    except OutputError as e:
                        self._record_failed(e)
                    except Exception:
                        pass
                if state in ("finished", "failed") and not self._run_over:
                    self._run_over = True
                    self._drain_final()     # the last rows and status, then a complete file
                    self._close_recorder()
                    log.info("monitor: run %s; recording closed", state)
            if now >= next_params:
                next_params = now + 1.0
                p = self._safe(self.source.params, self._last_params)
                if p != self._last_params:
                    self._last_params = p
                    self._broadcast(dumps({"type": "params", "params": p}))
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay < -period:          # fell behind (a slow source): don't try to catch up
                next_tick = time.monotonic()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))


def _json(obj: Any, status: int = 200) -> web.Response:
    return web.Response(text=dumps(obj), status=status, content_type="application/json")


def _error(status: int, message: str, json_body: bool = False) -> web.Response:
    if json_body:
        return _json({"ok": False, "error": message}, status=status)
    return web.Response(status=status, text=message + "\n", content_type="text/plain")


def run_monitor(source: MonitorSource, host: str = "127.0.0.1", port: int = 0,
                token: str | None = None, record: Path | None = None,
                on_ready: Callable[[str], None] | None = None, *, allow_remote: bool = False,
                stop_event: threading.Event | None = None, robot_meta: dict | None = None,
                limits: Limits | None = None, handle_signals: bool | None = None,
                view: Any = None,
                on_record_error: Callable[[str], None] | None = None) -> None:
    """Serve ``source`` until stopped; blocks. Prints ``monitor: URL`` and calls ``on_ready(URL)``.

    Stops on SIGTERM/SIGINT (when called from the main thread) or when ``stop_event`` (a
    ``threading.Event``) is set from another thread. The page keeps serving after the run has
    finished, showing the final state, until stopped.
    """
    server = MonitorServer(source, host, port, token, record, allow_remote=allow_remote,
                           robot_meta=robot_meta, limits=limits, view=view)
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
