"""The monitor's HTTP and WebSocket handlers and its two middlewares (security headers; the
Host, Origin and token guard), apart from the server's state and loop (:mod:`.server`).

:class:`Handlers` serves one monitor through its :class:`~spacearm.monitor.hub.MonitorHub`
(the state it shares with the server, never the server itself): the source, limits, allowed
hosts and origins, token, clients and history; it adds its routes with
:meth:`Handlers.add_routes`. The rules it applies are :mod:`.security`'s.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import importlib.resources
import logging
import os
import time
from collections.abc import Callable
from typing import Any

from aiohttp import WSMsgType, web

from spacearm.monitor.fanout import Client
from spacearm.monitor.hub import MonitorHub
from spacearm.monitor.security import frame_headers, strict_json, validate_changes
from spacearm.telemetry.mcap import dumps

__all__ = ["Handlers"]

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


class Handlers:
    """The routes and middlewares of one monitor, over the state in its ``hub``."""

    def __init__(self, hub: MonitorHub) -> None:
        self.hub = hub
        self._static = _load_static()

    @property
    def middlewares(self) -> list:
        return [self._headers_mw, self._guard_mw]

    def add_routes(self, router: web.UrlDispatcher) -> None:
        router.add_get("/", self._page)
        router.add_get("/static/{name:.+}", self._static_file)
        router.add_get("/favicon.ico", self._favicon)
        router.add_get("/api/params", self._get_params)
        router.add_post("/api/params", self._post_params)
        router.add_get("/api/status", self._get_status)
        router.add_get("/ws", self._ws)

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
            h.update(frame_headers(self.hub.allow_embed))
            h["X-Content-Type-Options"] = "nosniff"
            h["Referrer-Policy"] = "no-referrer"
            h["Cross-Origin-Resource-Policy"] = "same-origin"
            h["Cache-Control"] = "no-store"
            h["Server"] = "spacearm-monitor"
        return resp

    @web.middleware
    async def _guard_mw(self, request: web.Request, handler: Callable) -> web.StreamResponse:
        if request.headers.get("Host", "") not in self.hub.allowed_hosts:
            return _error(421, "unknown Host header (only 127.0.0.1:P and localhost:P)",
                          json_body=request.path.startswith("/api"))
        origin = request.headers.get("Origin")
        state_changing = request.method not in ("GET", "HEAD", "OPTIONS")
        if origin is not None and (state_changing or request.path == "/ws"):
            if origin not in self.hub.allowed_origins:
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
            resp.set_cookie(self.hub.cookie_name, self.hub.token, httponly=True, samesite="Strict",
                            path="/")
        return resp

    def _authorize(self, request: web.Request) -> tuple[bool, bool]:
        auth = request.headers.get("Authorization")
        if auth is not None:
            scheme, _, cred = auth.partition(" ")
            return (scheme.lower() == "bearer" and self._check_token(cred.strip()), False)
        if self._check_token(request.cookies.get(self.hub.cookie_name)):
            return True, False
        if request.path in ("/", "/ws") and "token" in request.query:
            ok = self._check_token(request.query.get("token"))
            return ok, ok
        return False, False


    def _check_token(self, candidate: str | None) -> bool:
        if not candidate:
            return False
        return hmac.compare_digest(candidate.encode("utf-8", "replace"), self.hub.token.encode())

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
        return _json(self.hub.safe(self.hub.source.params, {}))

    async def _get_status(self, request: web.Request) -> web.Response:
        return _json(self.hub.status())

    async def _post_params(self, request: web.Request) -> web.Response:
        if not self.hub.bucket.take(request.remote or "?"):
            resp = _error(429, "too many parameter changes; slow down", json_body=True)
            resp.headers["Retry-After"] = "1"
            return resp
        ctype = request.content_type
        if ctype != "application/json":
            return _error(415, "Content-Type must be application/json", json_body=True)
        if request.content_length is not None and request.content_length > self.hub.limits.max_body:
            return _error(413, f"body larger than {self.hub.limits.max_body} bytes", json_body=True)
        try:  # a body trickling in is not waited for beyond body_s
            body = await asyncio.wait_for(request.read(), self.hub.limits.body_s)
        except web.HTTPRequestEntityTooLarge:
            return _error(413, f"body larger than {self.hub.limits.max_body} bytes", json_body=True)
        except TimeoutError:
            return _error(408, f"the body did not arrive within {self.hub.limits.body_s:g} s",
                          json_body=True)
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
        status = self.hub.safe(self.hub.source.status, {})
        if status.get("state", "running") != "running":
            return _error(409, f"the run is {status.get('state')}: parameters can no longer "
                               "change", json_body=True)
        table = self.hub.safe(self.hub.source.params, {})
        accepted, errors = validate_changes(table, changes)
        if errors:
            return _json({"ok": False, "error": "; ".join(errors.values()), "errors": errors},
                         status=422)
        check = getattr(self.hub.source, "check_params", None)  # combinations with a known bound
        why = self.hub.safe(lambda: check(accepted), None) if check is not None else None
        if why:
            return _json({"ok": False, "error": why, "errors": {"": why}}, status=422)
        try:
            self.hub.source.apply_params(accepted)
        except Exception as e:
            log.exception("monitor: apply_params failed")
            return _error(503, f"the run did not take the change: {e}", json_body=True)
        values = {k: v.get("value")
                  for k, v in self.hub.safe(self.hub.source.params, table).items()}
        values.update(accepted)
        wall = time.time()
        t = status.get("t")
        entry = {"t": t, "wall_time": wall, "changes": accepted, "values": values}
        self.hub.param_log.append(entry)
        self.hub.recording.add_params(t, accepted, values, wall_time=wall)
        table = self.hub.safe(self.hub.source.params, table)
        for k, v in accepted.items():
            if k in table:
                table[k] = {**table[k], "value": v}
        self.hub.last_params = table
        self.hub.broadcast(dumps({"type": "params", "params": table}))
        return _json({"ok": True, **entry})

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        if len(self.hub.clients) >= self.hub.limits.max_clients:
            return _error(503, f"too many clients (max {self.hub.limits.max_clients})",
                          json_body=True)
        ws = web.WebSocketResponse(max_msg_size=self.hub.limits.max_ws_message, heartbeat=20.0)
        ws.headers["Content-Security-Policy"] = frame_headers(self.hub.allow_embed)[
            "Content-Security-Policy"]
        await ws.prepare(request)
        client = Client(ws, asyncio.Queue(self.hub.limits.client_queue))
        self.hub.clients.add(client)
        sender = asyncio.create_task(self._sender(client))
        try:
            client.offer(dumps({"type": "hello", "columns": self.hub.page_columns,
                                "schema": self.hub.schema, "plots": self.hub.plots,
                                "recording": self.hub.status()["recording"],
                                "max_rows_per_s": self.hub.limits.max_rows_per_s}))
            hist = list(self.hub.history)
            for i in range(0, len(hist), 1000):
                client.offer(self.hub.telemetry_msg(client, hist[i:i + 1000]))
            client.offer(dumps({"type": "status", **self.hub.status()}))
            client.offer(dumps({"type": "params", "params": self.hub.last_params}))
            async for msg in ws:   # clients have nothing to say; oversize -> closed (1009)
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.hub.clients.discard(client)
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



def _json(obj: Any, status: int = 200) -> web.Response:
    return web.Response(text=dumps(obj), status=status, content_type="application/json")


def _error(status: int, message: str, json_body: bool = False) -> web.Response:
    if json_body:
        return _json({"ok": False, "error": message}, status=status)
    return web.Response(status=status, text=message + "\n", content_type="text/plain")

