"""The live page and the replay page fit every screen width from 1024 to 2560 px.

At each width (headless Chromium, Debian's /usr/bin/chromium driven by Playwright): nothing
sticks out to the right of the window (no horizontal scrolling), no two plot cards overlap, each
chart lies inside its own card and is wide enough to read, and the 3D view fits. The page is
also resized in place (the charts must follow their cards). Screenshots of every width go to
``$SPACEARM_TEST_ARTIFACTS`` (default ``test-artifacts/``): ``page-live-W.png``,
``page-replay-W.png``.
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
from pathlib import Path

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
from helpers.views import make_runs  # noqa: E402

from spacearm.model import SpaceRobot  # noqa: E402
from spacearm.model.scene import scene_for_robot  # noqa: E402
from spacearm.monitor.server import MonitorServer  # noqa: E402
from spacearm.monitor.view_api import ViewApi  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("SPACEARM_TEST_ARTIFACTS", ROOT / "test-artifacts"))
ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
        "--no-first-run", "--disable-background-networking", "--disable-component-update",
        "--disable-sync"]
WIDTHS = (1024, 1280, 1600, 1920, 2560)
MIN_CHART_PX = 300      # narrower than this a chart's ticks and legend crowd
WAIT_MS = 60_000        # for the page to connect and draw on a loaded machine (never a timing test)

# every box the checks need, in page coordinates (CSS px)
GEOMETRY = """() => {
  const box = (e) => { const r = e.getBoundingClientRect();
    return {x: r.left + scrollX, y: r.top + scrollY, w: r.width, h: r.height}; };
  const cards = [...document.querySelectorAll('#plots .plot')];
  const view = document.querySelector('#view');
  const aside = document.querySelector('aside');
  return {
    inner: innerWidth,
    scroll: document.documentElement.scrollWidth,
    body: document.body.scrollWidth,
    cards: cards.map((c) => ({id: c.id, card: box(c),
      chart: box(c.querySelector('.uplot')), canvas: box(c.querySelector('canvas'))})),
    view: view && view.offsetParent !== null ? box(view) : null,
    aside: aside && aside.offsetParent !== null ? box(aside) : null,
  };
}"""


def overlap(a: dict, b: dict) -> bool:
    return (min(a["x"] + a["w"], b["x"] + b["w"]) - max(a["x"], b["x"]) > 0.5
            and min(a["y"] + a["h"], b["y"] + b["h"]) - max(a["y"], b["y"]) > 0.5)


def inside(inner: dict, outer: dict, tol: float = 0.5) -> bool:
    return (inner["x"] >= outer["x"] - tol and inner["y"] >= outer["y"] - tol
            and inner["x"] + inner["w"] <= outer["x"] + outer["w"] + tol
            and inner["y"] + inner["h"] <= outer["y"] + outer["h"] + tol)


# every chart has followed its card (the ResizeObserver of app.js has run): on a loaded
# machine that can take more than a frame after a resize, so wait for it (a chart that never
# follows fails by the timeout, and the checks below measure what it settled at)
SETTLED = """() => [...document.querySelectorAll('#plots .plot')].every((c) => {
  const u = c.querySelector('.uplot');
  return u && Math.abs(c.clientWidth - u.getBoundingClientRect().width) <= 16; })"""


def check_fits(pg, width: int, n_cards: int) -> dict:
    """The geometry checks at the page's present width; returns the geometry."""
    pg.wait_for_function(SETTLED, timeout=WAIT_MS)
    pg.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    g = pg.evaluate(GEOMETRY)
    where = f"at {width} px"
    assert g["inner"] == width
    assert g["scroll"] <= width and g["body"] <= width, \
        f"{where}: the page is {max(g['scroll'], g['body'])} px wide (horizontal overflow)"
    cards = g["cards"]
    assert len(cards) == n_cards, f"{where}: {len(cards)} plot cards, expected {n_cards}"
    for c in cards:
        assert c["card"]["x"] >= 0 and c["card"]["x"] + c["card"]["w"] <= width + 0.5, \
            f"{where}: {c['id']} leaves the window"
        assert inside(c["chart"], c["card"]), \
            f"{where}: the chart of {c['id']} ({c['chart']}) sticks out of its card {c['card']}"
        assert inside(c["canvas"], c["card"]), f"{where}: {c['id']}'s canvas leaves its card"
        assert c["chart"]["w"] >= MIN_CHART_PX, f"{where}: {c['id']} is {c['chart']['w']} px"
        # the chart fills its card (no half-empty cards): within the card's padding
        assert c["card"]["w"] - c["chart"]["w"] <= 16, \
            f"{where}: {c['id']} is {c['chart']['w']} px in a {c['card']['w']} px card"
    for i, a in enumerate(cards):
        for b in cards[i + 1:]:
            assert not overlap(a["card"], b["card"]), f"{where}: {a['id']} overlaps {b['id']}"
            assert not overlap(a["chart"], b["chart"]), \
                f"{where}: the charts of {a['id']} and {b['id']} overlap"
    if g["view"] is not None:
        v = g["view"]
        assert v["x"] >= 0 and v["x"] + v["w"] <= width + 0.5, f"{where}: the 3D view leaves"
        assert all(not overlap(v, c["card"]) for c in cards), f"{where}: 3D view over a plot"
    if g["aside"] is not None:
        a = g["aside"]
        assert a["x"] + a["w"] <= width + 0.5, f"{where}: the side panel leaves the window"
        assert all(not overlap(a, c["card"]) for c in cards), f"{where}: side panel over a plot"
        if g["view"] is not None:
            assert not overlap(a, g["view"]), f"{where}: the side panel covers the 3D view"
    return g


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


@contextlib.contextmanager
def open_page(browser, url: str, width: int):
    """A page at ``width`` px; its context is closed however the test ends (a page left open
    keeps drawing and slows every test after it)."""
    context = browser.new_context(viewport={"width": width, "height": 1000})
    try:
        pg = context.new_page()
        pg.set_default_timeout(WAIT_MS)
        problems: list[str] = []
        pg.on("console", lambda m: problems.append(f"console.{m.type}: {m.text}")
              if m.type == "error" or (m.type == "warning" and "GPU stall" not in m.text)
              else None)
        pg.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
        pg.problems = problems
        pg.goto(url, wait_until="domcontentloaded")
        yield pg
    finally:
        context.close()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    srv = MonitorServer(FakeSource(rate_hz=100.0),
                        record=tmp_path_factory.mktemp("w") / "widths.mcap",
                        view=ViewApi([scene_for_robot(SpaceRobot.builtin("zhou2017"))]))
    srv.start_in_thread()
    yield srv
    srv.join()


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    runs = make_runs(tmp_path_factory.mktemp("w") / "example1", ("rns", "ej", "tprns", "ctp"),
                     duration=6.0)
    proc = subprocess.Popen([sys.executable, "-m", "spacearm", "view", *map(str, runs)],
                            stdout=subprocess.PIPE, text=True)
    m = re.match(r"view: (\S+)", proc.stdout.readline())
    assert m
    yield m.group(1)
    proc.terminate()
    assert proc.wait(timeout=20) == 0


def n_live_cards(server) -> int:
    return len(server.plots) + 1          # the telemetry plots and the task timing plot


@pytest.mark.parametrize("width", WIDTHS)
def test_live_page_fits(browser, live, width):
    with open_page(browser, live.url, width) as pg:
        _live_fits(pg, live, width)


def _live_fits(pg, live, width):
    expect(pg.locator("#st-state")).to_have_text("running", timeout=WAIT_MS)
    expect(pg.locator("#plots .plot canvas")).to_have_count(n_live_cards(live), timeout=WAIT_MS)
    pg.wait_for_function("() => window.spacearmView && window.spacearmView.view"
                         " && window.spacearmView.view.latest", timeout=WAIT_MS)
    check_fits(pg, width, n_live_cards(live))
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    pg.screenshot(path=str(ARTIFACTS / f"page-live-{width}.png"), full_page=True)
    assert pg.problems == []


@pytest.mark.parametrize("width", WIDTHS)
def test_replay_page_fits(browser, replay, width):
    with open_page(browser, replay, width) as pg:
        _replay_fits(pg, width)


def _replay_fits(pg, width):
    expect(pg.locator("#st-state")).to_have_text("replay", timeout=WAIT_MS)
    n = pg.evaluate("() => window.spacearmReplay.state.plots.length")
    assert n >= 7
    expect(pg.locator("#plots .plot canvas")).to_have_count(n, timeout=WAIT_MS)
    check_fits(pg, width, n)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    pg.screenshot(path=str(ARTIFACTS / f"page-replay-{width}.png"), full_page=True)
    assert pg.problems == []


def test_charts_follow_a_resized_window(browser, live, replay):
    for url, n in ((live.url, n_live_cards(live)), (replay, None)):
        with open_page(browser, url, 1920) as pg:
            expect(pg.locator("#st-state")).to_have_text(re.compile("running|replay"),
                                                         timeout=WAIT_MS)
            if n is None:
                n = pg.evaluate("() => window.spacearmReplay.state.plots.length")
            expect(pg.locator("#plots .plot canvas")).to_have_count(n, timeout=WAIT_MS)
            widths = []
            for w in (1920, 1024, 2560, 1280):
                pg.set_viewport_size({"width": w, "height": 1000})
                pg.wait_for_function(f"() => innerWidth === {w}")
                g = check_fits(pg, w, n)
                widths.append(g["cards"][0]["chart"]["w"])
            assert len(set(widths)) > 1          # the charts did change size with the window
            assert pg.problems == []
