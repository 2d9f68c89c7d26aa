"""The monitor page in headless Chromium (Debian's /usr/bin/chromium, driven by Playwright)."""

from __future__ import annotations

import json
import os
import re
import urllib.request

import pytest

CHROMIUM = "/usr/bin/chromium"
if not os.path.exists(CHROMIUM):
    if os.environ.get("CI"):
        pytest.fail(f"{CHROMIUM} missing in CI (.ci/run installs it)", pytrace=False)
    pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)", allow_module_level=True)
pytest.importorskip("aiohttp")
sync_api = pytest.importorskip("playwright.sync_api")
expect = sync_api.expect

from helpers.fake_source import FakeSource  # noqa: E402

from spacearm.monitor.server import MonitorServer  # noqa: E402
from spacearm.telemetry.schema import unit_of  # noqa: E402

ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
        "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = MonitorServer(FakeSource(), record=tmp_path_factory.mktemp("b") / "browser.mcap")
    srv.start_in_thread()
    yield srv
    srv.join()


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


@pytest.fixture()
def page(browser, server):
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    pg = context.new_page()
    pg.set_default_timeout(10_000)
    problems: list[str] = []
    pg.on("console", lambda m: problems.append(f"console.{m.type}: {m.text}")
          if m.type in ("error", "warning") else None)
    pg.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
    pg.problems = problems
    pg.goto(server.url)
    yield pg
    context.close()


def api_params(server) -> dict:
    req = urllib.request.Request(f"{server.base_url}/api/params",
                                 headers={"Authorization": f"Bearer {server.token}"})
    with urllib.request.urlopen(req, timeout=5) as r:
        return json.loads(r.read())


def test_page_loads_and_plots_update(page, server):
    expect(page.locator("#st-state")).to_have_text("running")
    expect(page.locator("#st-conn")).to_have_text("live")
    expect(page.locator("#st-rec")).to_contain_text("browser.mcap")
    assert "token" not in page.url                      # stripped from the address bar
    expect(page.locator(".plot canvas")).to_have_count(8)   # seven telemetry plots + timing
    for title in ("Base attitude, ZYX", "End-effector displacement", "Base attitude error",
                  "End-effector error", "Joint rates",
                  "Singular values", "Condition numbers", "Task timing"):
        expect(page.locator(".u-title", has_text=title)).to_have_count(1)
    # titles end with the schema's unit
    expect(page.locator("#plot-dq .u-title")).to_have_text(f"Joint rates ({unit_of('dq1')})")
    count = page.locator("#rows-count")
    expect(count).not_to_have_attribute("data-count", "0")
    n0 = int(count.get_attribute("data-count"))
    expect(count).not_to_have_attribute("data-count", str(n0))
    assert int(count.get_attribute("data-count")) > n0
    expect(page.locator("#timing tbody tr")).to_have_count(3)
    expect(page.locator("#params input")).to_have_count(len(api_params(server)))
    page.screenshot(path=str(server.record_path.with_suffix(".png")), full_page=True)
    assert page.problems == []


def test_parameter_change_takes_effect(page, server):
    expect(page.locator("#param-k_ee")).to_have_value("0")
    page.fill("#param-k_ee", "7.5")
    page.click("#params-apply")
    result = page.locator("#params-result")
    expect(result).to_have_attribute("data-state", "accepted")
    expect(result).to_contain_text("k_ee = 7.5")
    assert api_params(server)["k_ee"]["value"] == 7.5
    # ... and in the data: FakeSource echoes k_ee in column echo_k_ee
    page.click("#latest-box summary")
    expect(page.locator('#latest td[data-col="echo_k_ee"]')).to_have_text("7.5")
    assert page.problems == []


def test_invalid_value_shows_rejection(page, server):
    before = api_params(server)["k_ee"]["value"]
    page.fill("#param-k_ee", "20000")
    page.click("#params-apply")
    result = page.locator("#params-result")
    expect(result).to_have_attribute("data-state", "rejected")
    expect(result).to_contain_text(re.compile(r"422.*k_ee: 20000 is above the maximum 10000"))
    page.fill("#param-k_ee", "")
    page.click("#params-apply")
    expect(result).to_contain_text("expects a number, got null")
    assert api_params(server)["k_ee"]["value"] == before
    # Chromium logs the expected 422 responses; nothing else (no CSP violation) may appear
    assert [m for m in page.problems if "status of 422" not in m] == []


def test_no_token_page_is_refused(browser, server):
    context = browser.new_context()
    pg = context.new_page()
    resp = pg.goto(server.base_url + "/")
    assert resp.status == 401
    assert "app.js" not in pg.content()
    context.close()


def test_plot_labels_and_units_come_from_the_schema(browser, tmp_path, monkeypatch):
    """The page knows no units: change a field's unit and meaning in the telemetry schema and
    its plot title, legend, latest-row unit and tooltip all follow."""
    from dataclasses import replace

    from spacearm.telemetry import display

    dq = display._BY_NAME["dq"]
    monkeypatch.setitem(display._BY_NAME, "dq", replace(dq, unit="furlong/s",
                                                        meaning="rates, in the test's unit"))
    srv = MonitorServer(FakeSource())
    srv.start_in_thread()
    try:
        context = browser.new_context(viewport={"width": 1400, "height": 1000})
        pg = context.new_page()
        pg.set_default_timeout(10_000)
        pg.goto(srv.url)
        title = pg.locator("#plot-dq .u-title")
        expect(title).to_have_text("Joint rates (furlong/s)")
        expect(pg.locator("#plot-dq")).to_have_attribute("data-unit", "furlong/s")
        expect(pg.locator("#plot-dq .u-legend .u-series .u-label").nth(1)).to_have_text("dq1")
        assert "rates, in the test's unit" in pg.locator("#plot-dq").get_attribute("title")
        pg.click("#latest-box summary")
        expect(pg.locator('#latest td[data-unit-of="dq1"]')).to_have_text("furlong/s")
        # every other unit as the schema says (the unpatched fields)
        expect(pg.locator('#latest td[data-unit-of="base_wz"]')).to_have_text("rad/s")
        expect(pg.locator("#plot-ee .u-title")).to_have_text(
            "End-effector displacement from its start (mm)")
        expect(pg.locator("#plot-attitude .u-title")).to_have_text(
            "Base attitude, ZYX Euler (deg)")
        context.close()
    finally:
        srv.join()


def test_a_played_run_runs_on_the_live_page_to_its_verdict(browser, tmp_path):
    """``python -m spacearm.monitor --play``'s source on the live page: every row arrives, the
    state ends at the log's verdict, the parameter panel is empty, no console error."""
    from helpers.views import make_runs

    from spacearm.monitor.replay import PlaybackSource, load_run
    from spacearm.monitor.view_api import ViewApi

    (log,) = make_runs(tmp_path, ("tprns",), duration=2.0)
    run = load_run(log)
    verdict = json.loads(log.with_suffix(".json").read_text())["status"]
    srv = MonitorServer(PlaybackSource(run, speed=4.0), view=ViewApi([run.scene]))
    srv.start_in_thread()
    try:
        context = browser.new_context(viewport={"width": 1400, "height": 1000})
        pg = context.new_page()
        pg.set_default_timeout(20_000)
        problems: list[str] = []
        # (software WebGL's "GPU stall" notes of the 3D view are not the page's problems)
        pg.on("console", lambda m: problems.append(f"console.{m.type}: {m.text}")
              if m.type == "error" or (m.type == "warning" and "GPU stall" not in m.text)
              else None)
        pg.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
        pg.goto(srv.url)
        expect(pg.locator("#st-state")).to_have_text(verdict)
        expect(pg.locator("#rows-count")).to_have_attribute("data-count", str(len(run.rows)))
        assert pg.locator("#params tbody tr").count() == 0
        context.close()
        assert problems == []
    finally:
        srv.join()
