"""The 3D view and the replay in headless Chromium (Debian's /usr/bin/chromium + Playwright).

The rendered robot is checked against Pinocchio: the pixels the robot covers (drawn minus not
drawn) must contain the projections of the link frames Pinocchio computes for the row the page
drew, and lie within their neighbourhood. Screenshots of the live page and of a replay are
written to ``$SPACEARM_TEST_ARTIFACTS`` (default ``test-artifacts/`` in the repository).
"""

from __future__ import annotations

import base64
import io
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

CHROMIUM = "/usr/bin/chromium"
if not os.path.exists(CHROMIUM):
    if os.environ.get("CI"):
        pytest.fail(f"{CHROMIUM} missing in CI (.ci/run installs it)", pytrace=False)
    pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api")
expect = sync_api.expect
from helpers.fake_source import FakeSource  # noqa: E402
from helpers.views import make_runs, write_stl  # noqa: E402
from PIL import Image  # noqa: E402

from spacearm.model import SpaceRobot  # noqa: E402
from spacearm.model.scene import scene_for_robot  # noqa: E402
from spacearm.monitor.server import MonitorServer  # noqa: E402
from spacearm.monitor.view_api import ViewApi  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("SPACEARM_TEST_ARTIFACTS", ROOT / "test-artifacts"))
# SwiftShader (software WebGL) must be allowed explicitly in current Chromium.
ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
        "--no-first-run", "--disable-background-networking", "--disable-component-update",
        "--disable-sync"]
ROBOT = SpaceRobot.builtin("zhou2017")
LIVE_DATA = "() => { const v = window.spacearmView; return !!(v && v.view && v.view.latest); }"


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


def new_page(browser, url):
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    pg = context.new_page()
    pg.set_default_timeout(15_000)
    problems: list[str] = []
    pg.on("console", lambda m: problems.append(f"console.{m.type}: {m.text}")
          if m.type == "error" or (m.type == "warning" and "GPU stall" not in m.text)
          else None)
    pg.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
    pg.problems = problems
    pg.goto(url)
    return pg


def canvas_image(pg) -> np.ndarray:
    """The 3D canvas as an RGB array (CSS pixels), after the page's next two frames."""
    pg.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    url = pg.evaluate("document.querySelector('#view canvas').toDataURL('image/png')")
    img = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
    w = pg.evaluate("document.querySelector('#view canvas').clientWidth")
    if img.width != w:
        img = img.resize((w, round(img.height * w / img.width)))
    return np.asarray(img).astype(int)


def pinocchio_link_origins(row: list, columns: list[str]) -> dict[str, np.ndarray]:
    c = {n: i for i, n in enumerate(columns)}
    s = ROBOT.state(q=[row[c[f"q{i}"]] for i in range(1, 8)],
                    base_pos_world=[row[c[f"base_{a}"]] for a in "xyz"],
                    base_quat_wxyz=[row[c[f"base_q{a}"]] for a in "wxyz"])
    m, d = ROBOT.model, ROBOT.model.createData()
    pin.framesForwardKinematics(m, d, ROBOT.pin_q(s))
    names = ["base_link", *(f"link{i}" for i in range(1, 8)), "tcp"]
    return {n: d.oMf[m.getFrameId(n)].translation.copy() for n in names}


SNAPSHOT = """() => {
  const v = window.spacearmView;
  v.setMarkersVisible(false);
  v.setRobotVisible(true); v.renderNow();
  const on = document.querySelector('#view canvas').toDataURL('image/png');
  v.setRobotVisible(false); v.renderNow();
  const off = document.querySelector('#view canvas').toDataURL('image/png');
  v.setRobotVisible(true); v.setMarkersVisible(true); v.renderNow();
  return {on: on, off: off, row: v.view.latest || null, origins: v.linkOrigins(0)};
}"""


def decode(url: str, w: int) -> np.ndarray:
    img = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
    if img.width != w:
        img = img.resize((w, round(img.height * w / img.width)))
    return np.asarray(img).astype(int)


def check_silhouette(pg, row, columns, extra_points=()):
    """The robot's pixels cover the projected link frames and stay near them."""
    snap = pg.evaluate(SNAPSHOT)
    w = pg.evaluate("document.querySelector('#view canvas').clientWidth")
    on, off = decode(snap["on"], w), decode(snap["off"], w)
    mask = np.abs(on - off).sum(axis=2) > 30
    assert mask.sum() > 2000, "the robot covers almost no pixels"
    row = snap["row"] or row
    origins = pinocchio_link_origins(row, columns)
    # the page's own forward kinematics agrees with Pinocchio's (parity, m)
    for name, p in origins.items():
        np.testing.assert_allclose(snap["origins"][name], p, atol=1e-6, err_msg=name)
    pts = list(origins.values()) + list(extra_points)
    proj = np.array(pg.evaluate("(p) => window.spacearmView.project(p)",
                                [list(map(float, p)) for p in pts]))
    h = mask.shape[0]
    for name, (x, y, _z) in zip(origins, proj, strict=False):
        xi, yi = int(round(x)), int(round(y))
        assert 0 <= xi < w and 0 <= yi < h, f"{name} projects off the canvas"
        win = mask[max(0, yi - 4):yi + 5, max(0, xi - 4):xi + 5]
        assert win.any(), f"no robot pixel at the projection of {name} ({xi}, {yi})"
    # and the silhouette lies within the projected points' box, widened by the link radius
    ys, xs = np.nonzero(mask)
    margin = 0.12 * max(proj[:, 0].max() - proj[:, 0].min(), proj[:, 1].max() - proj[:, 1].min())
    inside = ((xs >= proj[:, 0].min() - margin) & (xs <= proj[:, 0].max() + margin)
              & (ys >= proj[:, 1].min() - margin) & (ys <= proj[:, 1].max() + margin))
    assert inside.mean() > 0.98, f"{1 - inside.mean():.1%} of the robot's pixels are elsewhere"
    return mask


def base_box_corners(row, columns):
    c = {n: i for i, n in enumerate(columns)}
    from spacearm.model.scene import quat_matrix
    p = np.array([row[c[f"base_{a}"]] for a in "xyz"])
    R = quat_matrix(*[row[c[f"base_q{a}"]] for a in "wxyz"])
    half = np.array([0.5, 0.5, 0.55])
    return [p + R @ (half * np.array(s)) for s in np.ndindex(2, 2, 2)
            for s in [np.array(s) * 2 - 1]]


# ---- live ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def live(tmp_path_factory):
    srv = MonitorServer(FakeSource(rate_hz=100.0), record=tmp_path_factory.mktemp("v") / "l.mcap",
                        view=ViewApi([scene_for_robot(ROBOT)]))
    srv.start_in_thread()
    yield srv
    srv.join()


def test_live_page_draws_the_moving_robot(browser, live):
    pg = new_page(browser, live.url)
    expect(pg.locator("#st-state")).to_have_text("running")
    expect(pg.locator("#view canvas")).to_have_count(1)
    expect(pg.locator("#view")).to_have_attribute("data-renders", re.compile(r"[1-9]"))
    pg.wait_for_function(LIVE_DATA)
    a = canvas_image(pg)
    t_a = float(pg.get_attribute("#view", "data-t"))
    time.sleep(1.0)
    pg.wait_for_function(f"() => window.spacearmView.view.t > {t_a + 0.5}")
    b = canvas_image(pg)
    changed = (np.abs(a - b).sum(axis=2) > 30).mean()
    assert changed > 0.002, f"only {changed:.2%} of the pixels changed in a moving run"
    columns = pg.evaluate("() => window.spacearmView.view.columns")
    row = pg.evaluate("() => window.spacearmView.view.latest")
    check_silhouette(pg, row, columns, base_box_corners(row, columns))
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    pg.screenshot(path=str(ARTIFACTS / "monitor-live.png"), full_page=True)
    # controls: reset view and follow-base do not break drawing
    pg.click("#view-reset")
    pg.check("#view-follow")
    n = int(pg.get_attribute("#view", "data-renders"))
    pg.wait_for_function(f"() => window.spacearmView.info().renders > {n}")
    assert pg.problems == []
    pg.context.close()


def test_orbit_with_the_mouse_moves_the_camera(browser, live):
    pg = new_page(browser, live.url)
    pg.wait_for_function(LIVE_DATA)
    before = pg.evaluate("() => window.spacearmView.view.camera.position.toArray()")
    box = pg.locator("#view canvas").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    pg.mouse.move(cx, cy)
    pg.mouse.down()
    pg.mouse.move(cx + 150, cy + 40, steps=8)
    pg.mouse.up()
    pg.mouse.wheel(0, -300)
    after = pg.evaluate("() => window.spacearmView.view.camera.position.toArray()")
    assert np.linalg.norm(np.subtract(after, before)) > 0.1
    pg.click("#view-reset")
    reset = pg.evaluate("() => window.spacearmView.view.camera.position.toArray()")
    assert np.linalg.norm(np.subtract(reset, after)) > 0.1
    pg.context.close()


# ---- replay -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    runs = make_runs(tmp_path_factory.mktemp("r") / "example1", ("rns", "ej", "tprns", "ctp"),
                     duration=8.0)
    proc = subprocess.Popen([sys.executable, "-m", "spacearm", "view", *map(str, runs)],
                            stdout=subprocess.PIPE, text=True)
    m = re.match(r"view: (\S+)", proc.stdout.readline())
    assert m
    yield m.group(1), runs
    proc.terminate()
    assert proc.wait(timeout=20) == 0


def test_replay_slider_moves_robot_and_cursors(browser, replay):
    url, runs = replay
    pg = new_page(browser, url)
    expect(pg.locator("#st-state")).to_have_text("replay")
    expect(pg.locator(".view-legend .swatch")).to_have_count(4)
    expect(pg.locator(".view-legend")).to_contain_text("tprns")
    expect(pg.locator(".plot .cursor-line")).to_have_count(7)
    expect(pg.locator("#params-form")).to_be_hidden()
    assert pg.evaluate("() => window.spacearmView.info().runs") == 4
    slider = pg.locator("#replay-slider")
    expect(slider).to_have_attribute("data-t", "0.000")
    a = canvas_image(pg)
    left_a = pg.eval_on_selector("#plot-ee_err .cursor-line", "e => e.style.left")
    slider.focus()
    pg.keyboard.press("End")
    expect(slider).to_have_attribute("data-t", "8.000")
    expect(pg.locator("#replay-t")).to_have_text("8.00")
    b = canvas_image(pg)
    assert (np.abs(a - b).sum(axis=2) > 30).mean() > 0.002
    left_b = pg.eval_on_selector("#plot-ee_err .cursor-line", "e => e.style.left")
    assert float(left_b.rstrip("px")) > float(left_a.rstrip("px")) + 100
    # each run in its own colour: the pixels of the four arms have the four hues
    hsv = np.asarray(Image.fromarray(b.astype(np.uint8)).convert("HSV")).astype(int)
    # (a run whose arm lies on an earlier one's - rns and ej here - is drawn under it)
    colors = pg.evaluate("() => window.spacearmView.view.runs.map(r => r.color)")
    arms = [pg.evaluate(f"() => window.spacearmView.linkOrigins({k})") for k in range(4)]
    shown = [k for k in range(4) if not any(
        max(np.linalg.norm(np.subtract(arms[k][n], arms[j][n])) for n in arms[k]) < 0.005
        for j in range(k))]
    assert len(shown) >= 3
    for color in [colors[k] for k in shown]:
        rgb = Image.new("RGB", (1, 1), color).convert("HSV").getpixel((0, 0))
        dh = np.minimum(np.abs(hsv[..., 0] - rgb[0]), 256 - np.abs(hsv[..., 0] - rgb[0]))
        n = ((dh < 10) & (hsv[..., 1] > 90) & (hsv[..., 2] > 40)).sum()
        assert n > 150, f"run colour {color}: {n} pixels"
    # the first run's drawn links are where Pinocchio puts them at the slider's time
    columns = pg.evaluate("() => window.spacearmView.view.runs[0].columns")
    row = pg.evaluate("""() => { const rp = window.spacearmView.view.replay[0];
                                 return rp.rows[rp.rows.length - 1]; }""")
    origins = pinocchio_link_origins(row, columns)
    js = pg.evaluate("() => window.spacearmView.linkOrigins(0)")
    for name, p in origins.items():
        np.testing.assert_allclose(js[name], p, atol=1e-6, err_msg=name)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    pg.keyboard.press("Home")
    pg.locator("#view canvas").click()
    for _ in range(70):
        pg.keyboard.press("ArrowRight")   # to 70 % of the run: the planners have parted
    expect(pg.locator("#replay-t")).to_have_text("5.60")
    pg.wait_for_timeout(200)
    pg.screenshot(path=str(ARTIFACTS / "monitor-replay.png"), full_page=True)
    assert pg.problems == []
    pg.context.close()


def test_replay_play_and_click_in_a_plot(browser, replay):
    url, _ = replay
    pg = new_page(browser, url)
    expect(pg.locator("#st-state")).to_have_text("replay")
    pg.select_option("#replay-speed", "5")
    pg.click("#replay-play")
    expect(pg.locator("#replay-play")).to_have_attribute("data-playing", "1")
    pg.wait_for_function("() => window.spacearmReplay.state.t > 1.0")
    pg.click("#replay-play")
    expect(pg.locator("#replay-play")).to_have_attribute("data-playing", "0")
    t = pg.evaluate("() => window.spacearmReplay.state.t")
    pg.wait_for_timeout(300)
    assert pg.evaluate("() => window.spacearmReplay.state.t") == t       # paused
    over = pg.locator("#plot-attitude .u-over").bounding_box()
    pg.mouse.click(over["x"] + over["width"] * 0.75, over["y"] + over["height"] / 2)
    t_click = pg.evaluate("() => window.spacearmReplay.state.t")
    assert 5.0 < t_click < 7.0                  # 3/4 of the 8 s axis
    assert abs(pg.evaluate("() => window.spacearmView.view.t") - t_click) < 1e-9
    assert pg.problems == []
    pg.context.close()


# ---- the real run: spacearm rt --monitor ------------------------------------------------------

def test_rt_monitor_shows_the_robot_moving(browser, tmp_path):
    from mcap.reader import make_reader

    text = (ROOT / "scenarios" / "paper-example1.toml").read_text()
    scen = tmp_path / "ex1.toml"
    scen.write_text(text.replace("duration_s = 10.0", "duration_s = 6.0"))
    rec = tmp_path / "rt.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "spacearm", "rt", str(scen), "--monitor",
                             "--record", str(rec)], stdout=subprocess.PIPE, text=True)
    try:
        url = None
        while url is None:
            line = proc.stdout.readline()
            assert line, "rt ended before printing the monitor URL"
            m = re.search(r"monitor: (\S+)", line)
            url = m.group(1) if m else None
        pg = new_page(browser, url)
        pg.wait_for_function("() => window.spacearmView && window.spacearmView.view"
                             " && window.spacearmView.view.t > 1.5", timeout=90_000)
        a = canvas_image(pg)
        pg.wait_for_function("() => window.spacearmView.view.t > 5.5", timeout=90_000)
        b = canvas_image(pg)
        assert (np.abs(a - b).sum(axis=2) > 30).mean() > 0.002
        columns = pg.evaluate("() => window.spacearmView.view.columns")
        row = pg.evaluate("() => window.spacearmView.view.latest")
        check_silhouette(pg, row, columns, base_box_corners(row, columns))
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        pg.screenshot(path=str(ARTIFACTS / "monitor-rt.png"), full_page=True)
        assert pg.problems == []
        pg.context.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    with open(rec, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/tf", "/robot_description", "/spacearm/targets"} <= topics


# ---- meshes -------------------------------------------------------------------------------

DAE = """<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
  <library_geometries><geometry id="tri" name="tri"><mesh>
    <source id="tri-pos">
      <float_array id="tri-pos-array" count="9">0 0 0 0.3 0 0 0 0.3 0.3</float_array>
      <technique_common><accessor source="#tri-pos-array" count="3" stride="3">
        <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
      </accessor></technique_common></source>
    <vertices id="tri-vtx"><input semantic="POSITION" source="#tri-pos"/></vertices>
    <triangles count="1"><input semantic="VERTEX" source="#tri-vtx" offset="0"/>
      <p>0 1 2</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n">
    <instance_geometry url="#tri"/></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
"""


def test_stl_and_dae_meshes_are_drawn(browser, tmp_path):
    (tmp_path / "meshes").mkdir()
    write_stl(tmp_path / "meshes" / "base.stl",
              [[[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0]], [[0, 0, 0], [0, 0.5, 0], [0, 0, 0.5]]])
    (tmp_path / "meshes" / "arm.dae").write_text(DAE)
    inert = ('<inertial><mass value="2"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" '
             'izz="1"/></inertial>')
    urdf = tmp_path / "m.urdf"
    urdf.write_text(
        f'<robot name="m"><link name="base">{inert}<visual><geometry>'
        '<mesh filename="meshes/base.stl"/></geometry></visual></link>'
        f'<link name="arm">{inert}<visual><geometry><mesh filename="meshes/arm.dae"/>'
        '</geometry></visual></link>'
        '<joint name="j" type="revolute"><parent link="base"/><child link="arm"/>'
        '<origin xyz="0 0 0.5"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    scene = scene_for_robot(SpaceRobot.from_urdf(urdf))
    assert len(scene.meshes) == 2
    srv = MonitorServer(FakeSource(), view=ViewApi([scene]))
    srv.start_in_thread()
    try:
        pg = new_page(browser, srv.url)
        pg.wait_for_function("() => window.spacearmView && window.spacearmView.view"
                             " && window.spacearmView.view.pendingMeshes === 0")
        counts = pg.evaluate("""() => { const m = window.spacearmView.view.robots[0];
            const n = (name) => { let k = 0; m.links[name].traverse((o) => { if (o.isMesh) k++; });
                                  return k; };
            return [n('base'), n('arm')]; }""")
        assert counts == [1, 1]
        # the DAE's vertices are in the link frame as given (the loader's Z-up turn undone)
        lo, hi = pg.evaluate("""() => { const v = window.spacearmView, T = v.THREE;
            const m = v.view.robots[0];
            m.links.arm.updateMatrixWorld(true);
            const inv = m.links.arm.matrixWorld.clone().invert();
            const box = new T.Box3();
            m.links.arm.traverse((o) => { if (!o.isMesh) return;
              const pos = o.geometry.attributes.position;
              const rel = inv.clone().multiply(o.matrixWorld);
              for (let i = 0; i < pos.count; i++) {
                box.expandByPoint(new T.Vector3().fromBufferAttribute(pos, i).applyMatrix4(rel));
              } });
            return [box.min.toArray(), box.max.toArray()]; }""")
        np.testing.assert_allclose(lo, [0, 0, 0], atol=1e-6)
        np.testing.assert_allclose(hi, [0.3, 0.3, 0.3], atol=1e-6)
        # three's ColladaLoader warns about Z-up assets; the view resets that turn (above)
        assert [p for p in pg.problems if "Z-UP coordinate system" not in p] == []
        pg.context.close()
    finally:
        srv.join()


def test_replay_keyboard(browser, replay):
    url, _ = replay
    pg = new_page(browser, url)
    expect(pg.locator("#st-state")).to_have_text("replay")
    pg.locator("#view canvas").click()
    pg.keyboard.press("ArrowRight")
    pg.keyboard.press("ArrowRight")
    assert abs(pg.evaluate("() => window.spacearmReplay.state.t") - 0.16) < 1e-9
    pg.keyboard.press(" ")
    expect(pg.locator("#replay-play")).to_have_attribute("data-playing", "1")
    pg.keyboard.press(" ")
    expect(pg.locator("#replay-play")).to_have_attribute("data-playing", "0")
    assert pg.problems == []
    pg.context.close()


def test_follow_base_keeps_the_camera_on_the_base(browser, live):
    pg = new_page(browser, live.url)
    pg.wait_for_function(LIVE_DATA)
    rel = ("() => { const v = window.spacearmView.view, b = v.robots[0].basePos;"
           " return [v.camera.position.x - b.x, v.camera.position.y - b.y,"
           " v.camera.position.z - b.z, b.x, b.y, b.z]; }")
    pg.check("#view-follow")
    pg.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    a = pg.evaluate(rel)
    pg.wait_for_timeout(1500)
    pg.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    b = pg.evaluate(rel)
    assert np.linalg.norm(np.subtract(b[3:], a[3:])) > 1e-4        # the base moved
    np.testing.assert_allclose(b[:3], a[:3], atol=1e-3)             # the camera went with it
    pg.uncheck("#view-follow")
    c = pg.evaluate("() => window.spacearmView.view.camera.position.toArray()")
    pg.wait_for_timeout(1000)
    d = pg.evaluate("() => window.spacearmView.view.camera.position.toArray()")
    np.testing.assert_allclose(c, d, atol=1e-12)                     # world-fixed
    pg.context.close()
