"""Measurement (not a test): does the monitor perturb the real-time loop?

Runs ``spacearm rt`` at 100 Hz for ``--seconds`` with ``--monitor --record``, attaches
headless Chromium (Debian's, driven by Playwright) to the printed URL for the whole run - the
page draws the plots and the 3D view of the robot (software WebGL) at its frame rate - and
prints the run's misses and the clock's lateness, beside the same run without the monitor, and
how many frames the 3D view drew. Last line: ``monitor_perturbation misses_with=X
misses_without=Y p99_with_us=A p99_without_us=B view_renders=N view_fps=F``, then the
ratios with / without the monitor. ``--quick``: 3 s runs.
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
        "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def run(seconds: float, monitor: bool, tmp: Path, view3d: bool = True) -> dict:
    stats = tmp / f"stats-{int(monitor)}.json"
    cmd = [sys.executable, "-m", "spacearm", "rt", str(ROOT / "scenarios/paper-example1.toml"),
           "--duration", str(seconds), "--stats", str(stats)]
    if monitor:
        cmd += ["--monitor", "--record", str(tmp / "run.mcap")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    frames = 0
    view: dict = {}
    if monitor:
        from playwright.sync_api import sync_playwright

        url = None
        while url is None:
            line = proc.stdout.readline()
            m = re.search(r"monitor: (\S+)", line)
            if m:
                url = m.group(1)
            if not line and proc.poll() is not None:
                raise SystemExit("rt exited before printing the monitor URL")
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=ARGS)
            page = b.new_page(viewport={"width": 1400, "height": 1000})
            if not view3d:   # the page without its 3D view (plots only, as before issue 13)
                page.route("**/static/view3d.js", lambda route: route.abort())
            page.goto(url)
            t_open = time.monotonic()
            while True:
                line = proc.stdout.readline()
                if "run over" in line or (not line and proc.poll() is not None):
                    break
                frames += 1
            view = page.evaluate("() => window.spacearmView ? window.spacearmView.info() : {}")
            view["seconds"] = time.monotonic() - t_open
            page.screenshot(path=str(tmp / f"monitor{'' if view3d else '-no3d'}.png"),
                            full_page=True)
            b.close()
        proc.send_signal(signal.SIGINT)
    proc.wait(timeout=120)
    s = json.loads(stats.read_text())
    s["_browser_lines"] = frames
    s["_view"] = view
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--keep", help="directory to keep the screenshot and recording in")
    ap.add_argument("--quick", action="store_true", help="3 s runs: check that it runs")
    args = ap.parse_args()
    if args.quick:
        args.seconds = 3.0
    tmp = Path(args.keep or tempfile.mkdtemp(prefix="spacearm-mon-"))
    tmp.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    without = run(args.seconds, False, tmp)
    plots = run(args.seconds, True, tmp, view3d=False)
    with_ = run(args.seconds, True, tmp)
    for name, s in (("without monitor", without), ("monitor + browser, plots", plots),
                    ("monitor + browser, 3D", with_)):
        c = s["tasks"]["clock"]
        print(f"{name:<26} cycles {s['cycles']} misses {s['misses']} policy {s['policy']} "
              f"lateness p50/p99/max {c['lateness_p50_us']:.1f}/{c['lateness_p99_us']:.1f}/"
              f"{c['lateness_max_us']:.1f} us")
    v = with_["_view"]
    renders = int(v.get("renders", 0))
    fps = renders / v["seconds"] if v.get("seconds") else 0.0
    print(f"3D view: {renders} frames drawn in {v.get('seconds', 0):.0f} s ({fps:.1f} fps, "
          f"{v.get('frames', 0)} animation frames)")
    print(f"({time.time() - t0:.0f} s; screenshot {tmp / 'monitor.png'})")
    print(f"monitor_perturbation misses_with={with_['misses']} misses_without={without['misses']} "
          f"p99_with_us={with_['tasks']['clock']['lateness_p99_us']:.1f} "
          f"p99_without_us={without['tasks']['clock']['lateness_p99_us']:.1f} "
          f"misses_plots_only={plots['misses']} "
          f"p99_plots_only_us={plots['tasks']['clock']['lateness_p99_us']:.1f} "
          f"view_renders={renders} view_fps={fps:.1f}")
    mw, mo = with_["misses"] / max(with_["cycles"], 1), without["misses"] / max(
        without["cycles"], 1)
    p99w = with_["tasks"]["clock"]["lateness_p99_us"]
    p99o = max(without["tasks"]["clock"]["lateness_p99_us"], 1e-9)
    print(f"monitor_perturbation ratio_misses_with_to_without="
          f"{mw / mo if mo else float('nan'):.2f} ratio_p99_with_to_without={p99w / p99o:.2f}")


if __name__ == "__main__":
    main()
