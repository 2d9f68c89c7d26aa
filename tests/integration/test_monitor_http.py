"""The monitor's HTTP/WebSocket surface and its security model, against a FakeSource."""

from __future__ import annotations

import asyncio
import http.client
import json
import math
import socket
import time

import pytest

pytest.importorskip("aiohttp")
pytest.importorskip("mcap")

import aiohttp  # noqa: E402
import numpy as np  # noqa: E402
from helpers.fake_source import FakeSource  # noqa: E402

from spacearm.inputs import TUNABLES  # noqa: E402
from spacearm.maths.attitude import euler_zyx_from_quat  # noqa: E402
from spacearm.monitor.server import Limits, MonitorServer, run_monitor, validate_changes  # noqa: E402
from spacearm.telemetry import schema  # noqa: E402


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    """One server for the module; a generous POST bucket so the tests don't throttle each other."""
    source = FakeSource()
    rec = tmp_path_factory.mktemp("mon") / "http.mcap"
    server = MonitorServer(source, record=rec, limits=Limits(post_burst=1000, post_rate=1000))
    server.start_in_thread()
    yield server
    server.join()
    assert server.recorder is not None and server.recorder.closed


def request(srv, method, path, body=None, headers=None, token=True, host=None, port=None):
    conn = http.client.HTTPConnection("127.0.0.1", port or srv.port, timeout=5)
    h = {"Host": host if host is not None else f"127.0.0.1:{srv.port}"}
    if token:
        h["Authorization"] = f"Bearer {srv.token if token is True else token}"
    if body is not None and not isinstance(body, bytes):
        body = json.dumps(body).encode()
    if body is not None:
        h.setdefault("Content-Type", "application/json")
    h.update(headers or {})
    try:
        conn.request(method, path, body=body, headers=h)
        resp = conn.getresponse()
        data = resp.read()
        return resp.status, dict(resp.getheaders()), data
    finally:
        conn.close()


def get_params(srv):
    status, _, data = request(srv, "GET", "/api/params")
    assert status == 200
    return json.loads(data)


def post(srv, body, **kw):
    status, headers, data = request(srv, "POST", "/api/params", body=body, **kw)
    return status, (json.loads(data) if data.startswith(b"{") else data)


# -- page, auth, headers -----------------------------------------------------------------------

def test_page_with_token_has_csp_and_sets_cookie(srv):
    status, headers, body = request(srv, "GET", f"/?token={srv.token}", token=False)
    assert status == 200
    assert b"/static/app.js" in body and b"<script>" not in body and b"style=" not in body
    assert headers["Content-Security-Policy"].startswith("default-src 'self'")
    assert headers["X-Content-Type-Options"] == "nosniff"
    assert headers["Referrer-Policy"] == "no-referrer"
    cookie = headers["Set-Cookie"]
    assert f"{srv.cookie_name}={srv.token}" in cookie
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie


def test_no_page_may_frame_the_monitor_by_default(srv):
    for path in (f"/?token={srv.token}", "/api/params", "/static/app.js"):
        _, headers, _ = request(srv, "GET", path, token=path != f"/?token={srv.token}")
        assert "frame-ancestors 'none'" in headers["Content-Security-Policy"]
        assert headers["X-Frame-Options"] == "DENY"


def test_allow_embed_lets_localhost_pages_frame_it():
    """--allow-embed (a Jupyter notebook): pages of localhost origins, any port, may frame
    the page; no other origin; the token and every other guard stay."""
    server = MonitorServer(FakeSource(), allow_embed=True)
    server.start_in_thread()
    try:
        status, headers, _ = request(server, "GET", f"/?token={server.token}", token=False)
        assert status == 200 and "X-Frame-Options" not in headers
        csp = headers["Content-Security-Policy"]
        anc = csp.split("frame-ancestors ")[1].split(";")[0].split()
        assert anc == ["'self'", "http://127.0.0.1:*", "http://localhost:*",
                       "https://127.0.0.1:*", "https://localhost:*"]
        assert "default-src 'self'" in csp and "base-uri 'none'" in csp
        assert request(server, "GET", "/api/params", token=False)[0] == 401
        assert request(server, "GET", "/api/params", host="evil.example:80")[0] == 421
    finally:
        server.join()


@pytest.mark.parametrize("path", ["/", "/?token=wrong-token-wrong-token", "/api/params",
                                  "/api/status", "/static/app.js", "/static/vendor/uPlot.min.css",
                                  "/nonexistent"])
def test_no_or_wrong_token_401(srv, path):
    status, headers, body = request(srv, "GET", path, token=False)
    assert status == 401
    assert srv.token.encode() not in body
    assert headers["Content-Security-Policy"].startswith("default-src 'self'")
    assert request(srv, "GET", path, token="x" * 32)[0] == 401


def test_cookie_flow(srv):
    _, headers, _ = request(srv, "GET", f"/?token={srv.token}", token=False)
    cookie = headers["Set-Cookie"].split(";")[0]
    for path in ("/", "/api/params", "/api/status", "/static/app.js",
                 "/static/vendor/uPlot.iife.min.js", "/static/vendor/uPlot.min.css"):
        status, h, _ = request(srv, "GET", path, token=False, headers={"Cookie": cookie})
        assert status == 200, path
        assert h["Cache-Control"] == "no-store"
    bad = f"{srv.cookie_name}={'y' * len(srv.token)}"
    assert request(srv, "GET", "/api/params", token=False, headers={"Cookie": bad})[0] == 401
    status, h, _ = request(srv, "GET", "/static/app.js", token=False, headers={"Cookie": cookie})
    assert h["Content-Type"].startswith("text/javascript")
    # the cookie works for POST too (with a same-origin Origin, as a browser sends it)
    status, body = post(srv, {"lambda_b": 2.0}, token=False,
                        headers={"Cookie": cookie, "Origin": f"http://127.0.0.1:{srv.port}"})
    assert status == 200, body


@pytest.mark.parametrize("host", ["evil.example:{p}", "127.0.0.1:1", "localhost", "",
                                  "127.0.0.1.nip.io:{p}", "[::1]:{p}"])
def test_foreign_host_refused(srv, host):
    status, _, _ = request(srv, "GET", "/api/status", host=host.format(p=srv.port))
    assert status in (400, 403, 421)


def test_localhost_host_ok(srv):
    assert request(srv, "GET", "/api/status", host=f"localhost:{srv.port}")[0] == 200


def test_foreign_origin_on_post_403(srv):
    before = get_params(srv)["k_att"]["value"]
    for origin in ("http://evil.example", "null", f"http://127.0.0.1:{srv.port + 1}",
                   f"https://127.0.0.1:{srv.port}"):
        status, _ = post(srv, {"k_att": 9.0}, headers={"Origin": origin})
        assert status == 403, origin
    assert get_params(srv)["k_att"]["value"] == before
    for origin in (f"http://127.0.0.1:{srv.port}", f"http://localhost:{srv.port}"):
        assert post(srv, {"k_att": before}, headers={"Origin": origin})[0] == 200


def test_no_origin_with_token_ok(srv):
    status, body = post(srv, {"nu": 20.0})
    assert status == 200 and body["values"]["nu"] == 20.0


# -- parameters --------------------------------------------------------------------------------

def test_get_params_schema(srv):
    p = get_params(srv)
    for name in ("sigma0", "nu", "k_ee", "k_att", "lambda_b", "lambda_x", "servo_kp_scale",
                 "servo_kd_scale"):
        assert set(p[name]) >= {"value", "min", "max", "type", "description"}
        assert p[name]["type"] == "float"
        assert p[name]["min"] <= p[name]["value"] <= p[name]["max"]
    # one range for a scenario and a live change: the declaration's (spacearm.inputs)
    assert (p["sigma0"]["min"], p["sigma0"]["max"]) == (1e-12, 1e3)
    assert (p["nu"]["min"], p["nu"]["max"], p["k_ee"]["max"]) == (0.0, 1e4, 1e4)
    assert p["nu"]["min_exclusive"] and not p["k_ee"]["min_exclusive"]
    for t in TUNABLES:
        assert (p[t.name]["min"], p[t.name]["max"]) == (t.input.lo, t.input.hi), t.name


def test_post_valid_applied_and_recorded(srv):
    n_log = len(srv.param_log)
    status, body = post(srv, {"k_ee": 7.0, "sigma0": 1e-6})
    assert status == 200, body
    assert body["changes"] == {"k_ee": 7.0, "sigma0": 1e-6}
    assert body["values"]["k_ee"] == 7.0 and isinstance(body["t"], float)
    assert {"k_ee": 7.0, "sigma0": 1e-6} in srv.source.applied
    assert get_params(srv)["k_ee"]["value"] == 7.0
    assert len(srv.param_log) == n_log + 1
    entry = srv.param_log[-1]
    assert entry["changes"] == {"k_ee": 7.0, "sigma0": 1e-6} and entry["wall_time"] > 1e9
    # ... and shows in the data
    rows = asyncio.run(ws_collect(srv, until=lambda cols, r: r[cols.index("echo_k_ee")] == 7.0))
    assert rows


BAD_BODIES = [
    ({"no_such": 1.0}, "unknown"),
    ({"k_ee": True}, "expects a number"),
    ({"k_ee": "5"}, "expects a number"),
    ({"k_ee": None}, "expects a number"),
    ({"k_ee": [1]}, "expects a number"),
    (b'{"k_ee": NaN}', "finite"),
    (b'{"k_ee": Infinity}', "finite"),
    (b'{"k_ee": -Infinity}', "finite"),
    (b'{"k_ee": 1e999}', "finite"),
    ({"k_ee": 10000.001}, "above the maximum"),
    ({"nu": 0.0}, "not above the minimum"),      # nu > 0 (exclusive lower bound)
    ({"lambda_b": 0.0}, "not above the minimum"),
    ({"k_ee": -1e-9}, "below the minimum"),
    ({"sigma0": 0.0}, "below the minimum"),
    ({"k_ee": 3.0, "nu": 1e6}, "above the maximum"),    # all-or-nothing
    ({"k_ee": 3.0, "bogus": 1}, "unknown"),
    ({"log_every": 2.5}, "integer"),
    ({"inverse_enabled": 1}, "true or false"),
]


@pytest.mark.parametrize("body,msg", BAD_BODIES)
def test_post_invalid_rejected_nothing_applied(srv, body, msg):
    before = get_params(srv)
    n_applied = len(srv.source.applied)
    status, resp = post(srv, body)
    assert status in (400, 422), resp
    assert msg in resp["error"]
    assert get_params(srv) == before
    assert len(srv.source.applied) == n_applied


@pytest.mark.parametrize("body", [b"[1, 2]", b'"k_ee"', b"3", b"null", b"not json", b"{",
                                  b'{"k_ee": 1, "k_ee": 2}', b"{}", b"\xff\xfe"])
def test_post_not_an_object_400(srv, body):
    before = get_params(srv)
    status, _ = post(srv, body)
    assert status == 400
    assert get_params(srv) == before


def test_post_wrong_content_type_415(srv):
    status, _ = post(srv, b'{"k_ee": 1.0}', headers={"Content-Type": "text/plain"})
    assert status == 415


def test_oversized_body_413(srv):
    before = get_params(srv)
    body = json.dumps({"k_ee": 1.0, "pad": "x" * 20_000}).encode()
    status, _ = post(srv, body)
    assert status == 413
    assert get_params(srv) == before


def test_validate_changes_unit():
    table = FakeSource().params()
    ok, err = validate_changes(table, {"k_ee": 2, "nu": 0.1, "log_every": 3,
                                       "inverse_enabled": False})
    assert not err and ok == {"k_ee": 2.0, "nu": 0.1, "log_every": 3, "inverse_enabled": False}
    assert validate_changes(table, {"k_ee": math.nan})[1]
    assert validate_changes(table, {"k_ee": 10 ** 400})[1]
    assert validate_changes(table, [1])[1]


def test_burst_of_posts_is_rate_limited():
    server = MonitorServer(FakeSource())   # default limits: 20/s, burst 20
    server.start_in_thread()
    try:
        codes = []
        conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
        for i in range(100):
            conn.request("POST", "/api/params", body=json.dumps({"k_ee": i % 50}).encode(),
                         headers={"Host": f"127.0.0.1:{server.port}",
                                  "Authorization": f"Bearer {server.token}",
                                  "Content-Type": "application/json"})
            r = conn.getresponse()
            r.read()
            codes.append(r.status)
        conn.close()
        assert codes.count(429) > 0 and codes.count(200) >= 20
        assert set(codes) <= {200, 429}
        assert len(server.source.applied) == codes.count(200)
    finally:
        server.join()


# -- status and finished runs ------------------------------------------------------------------

def test_status(srv):
    import time

    deadline = time.time() + 10.0
    while True:  # the fake run may not have produced a cycle yet on a loaded machine
        status, _, data = request(srv, "GET", "/api/status")
        st = json.loads(data)
        if st["cycles"] > 0 or time.time() > deadline:
            break
        time.sleep(0.05)
    assert status == 200
    assert st["state"] == "running" and st["recording"].endswith("http.mcap")
    assert set(st["timing"]["servo"]) >= {"p50_us", "p99_us", "max_us", "misses"}
    assert st["cycles"] > 0 and st["t"] >= 0


def test_finished_run_keeps_serving():
    source = FakeSource(duration=0.3)
    server = MonitorServer(source)
    server.start_in_thread()
    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            st = json.loads(request(server, "GET", "/api/status")[2])
            if st["state"] == "finished":
                break
            time.sleep(0.05)
        assert st["state"] == "finished" and st["t"] == pytest.approx(0.3)
        assert request(server, "GET", f"/?token={server.token}", token=False)[0] == 200
        status, body = post(server, {"k_ee": 1.0})
        assert status == 409 and "finished" in body["error"]
        rows = asyncio.run(ws_collect(server, until=lambda c, r: r[0] >= 0.29))
        assert rows
    finally:
        server.join()


# -- WebSocket ---------------------------------------------------------------------------------

async def ws_collect(srv, until, timeout=5.0, headers=None, query=True):
    """Telemetry rows until ``until(columns, row)`` holds for one; returns the rows."""
    url = f"http://127.0.0.1:{srv.port}/ws" + (f"?token={srv.token}" if query else "")
    rows, columns = [], None
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(url, headers=headers or {}, timeout=aiohttp.ClientWSTimeout(
                ws_receive=timeout)) as ws:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                msg = await ws.receive(timeout=timeout)
                assert msg.type == aiohttp.WSMsgType.TEXT, msg
                m = json.loads(msg.data)
                if m["type"] == "telemetry":
                    if "columns" in m:
                        columns = m["columns"]
                    assert columns is not None, "the first telemetry message carries columns"
                    rows.extend(m["rows"])
                    if any(until(columns, r) for r in m["rows"]):
                        return rows
    raise AssertionError("condition not seen on the WebSocket")


def test_ws_with_token_receives_batches(srv):
    async def main():
        types, batches, hello = set(), [], None
        url = f"http://127.0.0.1:{srv.port}/ws?token={srv.token}"
        async with aiohttp.ClientSession() as s, s.ws_connect(url) as ws:
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                m = json.loads((await ws.receive(timeout=3)).data)
                types.add(m["type"])
                if m["type"] == "telemetry":
                    batches.append(m)
                elif m["type"] == "hello":
                    hello = m
        return types, batches, hello
    types, batches, hello = asyncio.run(main())
    assert {"hello", "telemetry", "status", "params"} <= types
    # the page's columns: the source's, then the display columns (telemetry.display)
    cols = batches[0]["columns"]
    assert cols == hello["columns"] == srv.page_columns
    assert cols[:len(srv.columns)] == srv.columns
    assert "base_euler_yaw" in cols and "cond_JMP" in cols
    # each column's unit and meaning, from the telemetry schema
    info = {e["name"]: e for e in hello["schema"]}
    assert [e["name"] for e in hello["schema"]] == cols
    assert info["dq3"]["unit"] == schema.unit_of("dq3") == "rad/s"
    assert info["base_euler_pitch"]["unit"] == "deg"
    assert info["echo_k_ee"]["group"] == "extra"
    assert {p["id"] for p in hello["plots"]} == {"attitude", "ee", "att_err", "ee_err", "dq",
                                                "sv", "cond"}
    # the Euler angles are maths.attitude's (the one ZYX conversion)
    c = {n: i for i, n in enumerate(cols)}
    for r in batches[0]["rows"][:20]:
        q = [r[c[f"base_q{a}"]] for a in "wxyz"]
        rpy = np.degrees(euler_zyx_from_quat(q))
        got = [r[c[f"base_euler_{a}"]] for a in ("roll", "pitch", "yaw")]
        np.testing.assert_allclose(got, rpy, rtol=0, atol=1e-12)
    assert all("columns" not in b for b in batches[1:])
    live = batches[1:]
    assert len(live) >= 10      # ~30 Hz batches
    ts = [r[0] for b in batches for r in b["rows"]]
    assert ts == sorted(ts) and len(set(ts)) == len(ts)


def test_ws_bearer_header_ok(srv):
    rows = asyncio.run(ws_collect(srv, until=lambda c, r: True, query=False,
                                  headers={"Authorization": f"Bearer {srv.token}"}))
    assert rows


@pytest.mark.parametrize("query", ["", "?token=wrong-wrong-wrong-wrong"])
def test_ws_without_token_refused(srv, query):
    async def main():
        async with aiohttp.ClientSession() as s:
            with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                await s.ws_connect(f"http://127.0.0.1:{srv.port}/ws{query}")
            return e.value.status
    assert asyncio.run(main()) == 401


def test_ws_foreign_origin_refused(srv):
    async def main(origin):
        async with aiohttp.ClientSession() as s:
            url = f"http://127.0.0.1:{srv.port}/ws?token={srv.token}"
            try:
                async with s.ws_connect(url, headers={"Origin": origin}):
                    return 101
            except aiohttp.WSServerHandshakeError as e:
                return e.status
    assert asyncio.run(main("http://evil.example")) == 403
    assert asyncio.run(main(f"http://localhost:{srv.port}")) == 101


def test_ws_oversized_client_message_closes(srv):
    async def main():
        async with aiohttp.ClientSession() as s:
            url = f"http://127.0.0.1:{srv.port}/ws?token={srv.token}"
            async with s.ws_connect(url) as ws:
                await ws.send_str("x" * 5000)
                deadline = time.monotonic() + 5
                while time.monotonic() < deadline:
                    msg = await ws.receive(timeout=5)
                    if msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED,
                                    aiohttp.WSMsgType.CLOSING):
                        return ws.close_code
        return None
    assert asyncio.run(main()) == 1009


def test_ws_client_limit():
    server = MonitorServer(FakeSource(), limits=Limits(max_clients=2))
    server.start_in_thread()

    async def main():
        url = f"http://127.0.0.1:{server.port}/ws?token={server.token}"
        async with aiohttp.ClientSession() as s:
            a = await s.ws_connect(url)
            b = await s.ws_connect(url)
            with pytest.raises(aiohttp.WSServerHandshakeError) as e:
                await s.ws_connect(url)
            await a.close()
            await b.close()
            return e.value.status
    try:
        assert asyncio.run(main()) == 503
    finally:
        server.join()


# -- binding -----------------------------------------------------------------------------------

def test_binds_only_loopback(srv):
    assert srv.host == "127.0.0.1" and srv.url.startswith(f"http://127.0.0.1:{srv.port}/?token=")
    with pytest.raises(OSError), socket.create_connection(("127.0.0.2", srv.port), timeout=2):
        pass
    for host in ("0.0.0.0", "::", "192.168.1.10", "example.com"):
        with pytest.raises(ValueError, match="127.0.0.1"):
            MonitorServer(FakeSource(), host=host)
        with pytest.raises(ValueError):
            run_monitor(FakeSource(), host=host)


def test_token_is_random_per_run():
    a, b = MonitorServer(FakeSource()), MonitorServer(FakeSource())
    assert a.token != b.token and len(a.token) >= 32
