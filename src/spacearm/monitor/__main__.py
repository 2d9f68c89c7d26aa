"""``python -m spacearm.monitor --play RUN [--speed X] [--port P] [--record F.mcap]``: the live
monitor on a finished run played at its logged times (a demo without a real-time run). A real
run connects its bus reader through :func:`spacearm.monitor.run_monitor` (``spacearm rt
--monitor``)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m spacearm.monitor", description=__doc__)
    p.add_argument("--play", type=Path, default=None, metavar="RUN",
                   help="play this run (a .csv run log, a .parquet export or a .mcap "
                        "recording) through the live monitor, at its logged times")
    p.add_argument("--speed", type=float, default=1.0,
                   help="play SPEED times faster than the run (default: 1)")
    p.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (default: any free)")
    p.add_argument("--record", type=Path, default=None, help="record the run to this .mcap")
    p.add_argument("--fake", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.fake:
        p.error("--fake was removed (issue 23): play a run log instead, e.g. `spacearm simulate "
                "scenarios/paper-example1.toml --out ex1.csv` then `--play ex1.csv`")
    if args.play is None:
        p.error("no source: use --play RUN (a real run: spacearm rt SCENARIO --monitor)")
    from spacearm.errors import InputError
    from spacearm.monitor.replay import PlaybackSource, load_run
    from spacearm.monitor.server import run_monitor
    from spacearm.monitor.view_api import ViewApi
    from spacearm.telemetry.outputs import OutputError

    try:
        run = load_run(args.play)
        source = PlaybackSource(run, speed=args.speed)
    except InputError as e:
        print(f"monitor: {e}", file=sys.stderr)
        return 2
    # A token from the environment (never on the command line, where `ps` shows it).
    token = os.environ.get("SPACEARM_MONITOR_TOKEN") or None
    try:
        run_monitor(source, port=args.port, token=token, record=args.record,
                    robot_meta=run.robot or None, view=ViewApi([run.scene]))
    except (OutputError, OSError, ValueError) as e:
        print(f"monitor: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    from spacearm.telemetry.outputs import closed_pipe_safe

    sys.exit(closed_pipe_safe(main))
