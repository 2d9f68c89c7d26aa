"""The spacearm command line (docs/cli.md).

The parser's texts are plain text (they are what --help prints): no markup."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from collections.abc import Sequence

import numpy as np

from spacearm._version import __version__
from spacearm.errors import InputError, NativeUnavailable, RunFailure
from spacearm.inputs import ON_STALL


def _numbers(values: Sequence[str] | None, option: str) -> list[float] | None:
    """``--opt 1 2 3`` or ``--opt=1,2,3`` as floats; bad input is one line naming it."""
    if values is None:
        return None
    out: list[float] = []
    for v in values:
        for part in filter(None, (x.strip() for x in v.split(","))):
            try:
                x = float(part)
            except ValueError:
                raise InputError(f"{option}: {part!r} is not a number") from None
            if not np.isfinite(x):
                raise InputError(f"{option}: {part!r} is not a finite number")
            out.append(x)
    return out


def _locks(values: Sequence[str] | None) -> dict[str, float] | None:
    """``--locked-joints NAME=VALUE ...`` (deg, mm for a prismatic joint)."""
    if values is None:
        return None
    out: dict[str, float] = {}
    for v in values:
        for part in filter(None, (x.strip() for x in v.split(","))):
            name, eq, val = part.partition("=")
            if not eq or not name.strip():
                raise InputError(f"--locked-joints: {part!r}: expected JOINT=VALUE (deg, or mm "
                                 "for a prismatic joint)")
            (x,) = _numbers([val], f"--locked-joints {name.strip()}") or [float("nan")]
            out[name.strip()] = x
    return out


def _load_robot(args: argparse.Namespace):
    """The robot of ``robot info``: ``--urdf`` (default the built-in zhou2017) with
    ``--base-link``, ``--ee-link``, ``--locked-joints`` (deg/mm) and ``--q0`` (deg)."""
    import math

    from spacearm.model.robot import SpaceRobot, joint_kinds, locks_in_si

    kw: dict = {}
    if args.base_link is not None:
        kw["base_link"] = args.base_link
    if args.ee_link is not None:
        kw["ee_link"] = args.ee_link
    locks = _locks(getattr(args, "locked_joints", None))
    if locks:
        kinds = joint_kinds(args.urdf, None if args.urdf else "zhou2017")
        kw["locked_joints"] = locks_in_si(kinds, locks)

    def load(**more):
        if args.urdf is None:
            return SpaceRobot.builtin("zhou2017", **kw, **more)
        return SpaceRobot.from_urdf(args.urdf, **kw, **more)

    robot = load()
    q0 = _numbers(getattr(args, "q0", None), "--q0")
    if q0 is None:
        return robot
    if len(q0) != robot.n:
        raise InputError(f"--q0: expected {robot.n} joint angles (deg) for the joints "
                         f"{', '.join(robot.joint_names)}, got {len(q0)}")
    q0_rad = [math.radians(v) for v in q0]
    outside = robot.limit_violation(q0_rad)
    if outside:
        raise InputError(f"--q0: {outside} (the URDF's joint limits)")
    return load(q0=q0_rad)


def robot_info(robot) -> dict:
    """The description printed by ``spacearm robot info`` (SI except the *_mm, *_deg keys)."""
    from spacearm.planners.base import exact_projector

    ws = robot.workspace()
    s = robot.state()
    ws.compute(s)
    I_M, J_M = ws.I_M.copy(), ws.J_M.copy()
    _, P = exact_projector(I_M, np.eye(robot.n))  # the planners' exact projector
    sv = lambda A: [float(v) for v in np.linalg.svd(A, compute_uv=False)]  # noqa: E731
    return {
        "name": robot.name,
        "urdf": robot.urdf_path,
        "dof": robot.n,
        "base_link": robot.base_link,
        "ee_link": robot.ee_link,
        "ee_offset_m": list(robot.ee_offset),
        "joints": list(robot.joint_names),
        "chain": chain_description(robot),
        "q0_deg": [float(np.degrees(v)) for v in robot.q0],
        "link_masses_kg": robot.link_masses,
        "total_mass_kg": robot.total_mass,
        "ee_position_mm": [float(v) * 1000.0 for v in ws.p_ee_world],
        "com_position_mm": [float(v) * 1000.0 for v in ws.r_com_world],
        "velocity_limits_rad_s": list(robot.velocity_limits),
        "singular_values": {
            "I_S_kg_m2": sv(ws.I_S),
            "I_M_kg_m2": sv(I_M),
            "J_M_m": sv(J_M),
            "J_M_P_m": sv(J_M @ P),
        },
        "notes": list(robot.notes),
    }


def chain_description(robot) -> str:
    """Which chain ``robot info`` took and how to change it (one line)."""
    if robot.source.startswith("builtin:"):
        how = "the built-in robot's"
    elif robot.default_chain:
        how = "default: the longest arm chain from the root, stopping before a gripper"
    else:
        how = "to the ee_link given"
    return (f"{robot.base_link} -> {robot.ee_link}, {robot.n} joints ({how}; change with "
            "--ee-link LINK, --locked-joints JOINT=VALUE)")


def _cmd_robot_info(args: argparse.Namespace) -> int:
    robot = _load_robot(args)
    info = robot_info(robot)
    if args.json:
        print(json.dumps(info))
        return 0
    f3 = lambda v: "(" + ", ".join(f"{x:.1f}" for x in v) + ")"  # noqa: E731
    g = lambda v: ", ".join(f"{x:.4g}" for x in v)  # noqa: E731
    print(f"robot           {info['name']}  ({info['urdf']})")
    print(f"dof             {info['dof']}  joints: {', '.join(info['joints'])}")
    print(f"chain           {info['chain']}")
    print(f"base / ee link  {info['base_link']} / {info['ee_link']}", end="")
    print(f"  offset {info['ee_offset_m']} m")
    print("link masses     " + ", ".join(f"{k} {v:g}" for k, v in info["link_masses_kg"].items()))
    print(f"total mass      {info['total_mass_kg']:.3f} kg")
    print(f"q0              {f3(info['q0_deg'])} deg")
    print(f"ee at q0        {f3(info['ee_position_mm'])} mm (world; base at rest at the origin)")
    print(f"CoM at q0       {f3(info['com_position_mm'])} mm")
    sv = info["singular_values"]
    print(f"sv(I_S)         {g(sv['I_S_kg_m2'])} kg m^2")
    print(f"sv(I_M)         {g(sv['I_M_kg_m2'])} kg m^2")
    print(f"sv(J_M)         {g(sv['J_M_m'])} m")
    print(f"sv(J_M P)       {g(sv['J_M_P_m'])} m")
    for note in info["notes"]:
        print(f"note            {note}")
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    return _run_scenario(args, dynamic=False)


def _cmd_simulate(args: argparse.Namespace) -> int:
    if not args.dynamic and args.log_every_step:
        raise InputError("--log-every-step needs --dynamic")
    return _run_scenario(args, dynamic=args.dynamic)


def _run_scenario(args: argparse.Namespace, dynamic: bool) -> int:
    """plan / simulate [--dynamic]: run, write the log, print the one-line result."""
    from spacearm.config.scenario import load_scenario
    from spacearm.telemetry.budget import check_log_size

    _check_parquet(args)
    overrides = {"planner.algorithm": args.algorithm} if args.algorithm else None
    scen = load_scenario(args.scenario, overrides=overrides)
    _check_inputs(scen)
    _check_out(args.out, parquet=args.parquet)
    check_log_size(scen, args.out, "dynamic" if dynamic else "kinematic",
                   parquet=args.parquet, log_every_step=getattr(args, "log_every_step", False))
    from spacearm.runners.plan import SolveSettings, read_warm_start, solve_settings

    settings = SolveSettings()
    if scen.planner.algorithm == "optimal":  # a line per solver round on stderr
        warm = (read_warm_start(args.warm_start, scen.build_robot()) if args.warm_start
                else None)
        settings = SolveSettings(progress=lambda line: print(line, file=sys.stderr,
                                                             flush=True), warm_start=warm)
    elif args.warm_start:
        raise InputError(f"--warm-start: only for the global planner (algorithm 'optimal'), "
                         f"not {scen.planner.algorithm!r}")
    with solve_settings(settings):
        if dynamic:
            from spacearm.runners.dynamic import simulate_dynamic

            res = simulate_dynamic(scen, args.out, log_every_step=args.log_every_step)
        else:
            from spacearm.runners.plan import plan_scenario

            res = plan_scenario(scen, args.out)
    _maybe_parquet(args)
    from spacearm.runners.outcome import result_line

    s = res.summary
    if dynamic:
        tail = (f", peak torque {s['peak_joint_torque_Nm']:.2f} N m, {res.rows} rows")
        if s.get("servo_saturated_rows"):
            tail += f", servo saturated in {s['servo_saturated_rows']} rows"
        if s.get("servo_noise_dither_Nm"):  # [plant] sensor noise: what it dithers
            tail += (f", sensor-noise torque dither up to {s['servo_noise_dither_Nm']:.2g} N m "
                     "(1 sigma)")
    else:
        tail = f", singularity {s['singularity']}"
        if s["rate_limit_engaged_rows"]:
            tail += (f", joint-rate limit engaged in {s['rate_limit_engaged_rows']} cycles "
                     f"(min scale {s['min_rate_scale']:.3f})")
    if "solve_time_s" in s:  # the global planner
        tail += f", solved in {s['solve_time_s']:.2f} s"
    if s.get("joint_limit_cycles"):
        tail += f", joint limit held in {s['joint_limit_cycles']} cycles"
    print(result_line(scen.name, "dynamic " if dynamic else "", s["algorithm"], res.outcome,
                      s, tail + f" -> {args.out}"))
    return res.exit_status


def _cmd_rt(args: argparse.Namespace) -> int:
    from spacearm.rt import launcher

    print(f"rt: loading {args.scenario}", flush=True)
    launcher.start()  # the processes' fork server imports beside ours (spacearm.rt.launcher)
    from spacearm.rt.executive import main_entry
    from spacearm.telemetry.outputs import check_output

    _check_parquet(args)
    if args.out is not None:
        _check_out(args.out, parquet=args.parquet)
    if args.record is not None and not args.record.endswith(".mcap"):
        raise InputError(f"{args.record}: --record must name a .mcap file")
    check_output(args.record, "--record")
    check_output(args.stats, "--stats")
    if args.port and not (0 < args.port < 65536):
        raise InputError(f"--port {args.port}: expected 1..65535")
    if args.allow_embed and not args.monitor:
        raise InputError("--allow-embed applies to the monitor page: add --monitor")
    rc = main_entry(args)
    _maybe_parquet(args)
    return rc


def _cmd_export(args: argparse.Namespace) -> int:
    from pathlib import Path

    from spacearm.telemetry.outputs import check_input, check_output
    from spacearm.telemetry.runlog import OptionalDependencyError

    try:
        from spacearm.telemetry.mcap import export_mcap
    except ImportError as exc:
        raise InputError(f"export needs the monitor's packages ({exc.name} is missing)") from None
    if args.to == "parquet":
        _check_parquet(args, "export --to parquet")
    src = Path(args.recording)
    if not src.is_file():
        raise InputError(f"{src}: no such file")
    check_input(src, "the recording")
    dst = Path(args.out) if args.out is not None else src.with_suffix("." + args.to)
    check_output(dst, "--out")
    check_output(dst.with_name(dst.stem + "_params" + dst.suffix),
                 "--out's parameter table (_params)")
    try:
        paths = export_mcap(args.recording, to=args.to, out=args.out)
    except OptionalDependencyError as exc:
        raise InputError(f"{args.recording}: {exc}") from None
    for p in paths:
        print(p)
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    if args.port and not (0 < args.port < 65536):
        raise InputError(f"--port {args.port}: expected 1..65535")
    try:
        from spacearm.monitor.replay import serve_view
    except ImportError as exc:
        raise InputError(f"view needs the monitor's packages ({exc.name} is missing)") from None
    serve_view(args.runs, port=args.port, allow_embed=args.allow_embed)
    return 0


def _maybe_parquet(args: argparse.Namespace) -> None:
    if getattr(args, "parquet", False) and args.out:
        from pathlib import Path

        from spacearm.telemetry.runlog import OptionalDependencyError, export_parquet

        dest = Path(args.out).with_suffix(".parquet")
        try:
            export_parquet(args.out, dest)
        except OptionalDependencyError as exc:
            raise InputError(f"--parquet: {exc}") from None
        print(f"parquet: {dest}")


def _check_parquet(args: argparse.Namespace, what: str = "--parquet") -> None:
    """Before any work: an option that needs pyarrow fails at once without it."""
    if what == "--parquet" and not getattr(args, "parquet", False):
        return
    if what == "--parquet" and not getattr(args, "out", None):
        raise InputError("--parquet needs --out (the Parquet file is written beside the CSV)")
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        raise InputError(f"{what} needs the optional package 'pyarrow' "
                         "(pip install pyarrow)") from None


def _check_out(out: str, parquet: bool = False) -> None:
    """The run log and everything written beside it, before the run (docs/cli.md, Outputs):
    each checked, claimed against the command's other outputs and inputs, and locked."""
    from spacearm.telemetry.outputs import check_output

    p = check_output(out, "--out", suffix=".csv")
    assert p is not None
    sides = [(".json", "sidecar"), (".urdf", "URDF copy")]
    if parquet:
        sides.append((".parquet", "Parquet copy (--parquet)"))
    for sib, what in sides:
        check_output(p.with_suffix(sib), f"the run log's {what} (--out {out})")


def _check_inputs(scen) -> None:
    """What a scenario run reads (no output may be one of them)."""
    from spacearm.telemetry.outputs import check_input

    check_input(scen.path, "the scenario")
    check_input(scen.robot.urdf, "the robot's URDF")


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from pathlib import Path

    from spacearm.experiments.reproduce import format_table, reproduce
    from spacearm.telemetry.outputs import check_output, check_output_dir

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: --out must name a directory")
    check_output(out / "summary.json", "--out")
    check_output(out / "reproduce.md", "--out")
    check_output_dir(out, "--out")
    rows = reproduce(out, Path(args.scenarios) if args.scenarios else None,
                     figures=not args.no_figures)
    print(format_table(rows))
    print(f"results in {out}/ (summary.json, reproduce.md, exampleN*/ALGORITHM.csv, figures)")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .experiments.sweep.commands import sweep_command

    return sweep_command(args)


def _cmd_sweep_report(args: argparse.Namespace) -> int:
    from .experiments.sweep.commands import sweep_report_command

    return sweep_report_command(args)


def _algorithms_text() -> str:
    """The algorithm choices, from the planner registry (the one list)."""
    from spacearm.planners.registry import REGISTRY

    width = max(len(e.name) for e in REGISTRY)
    return "algorithms (--algorithm, planner.algorithm):\n" + "\n".join(
        textwrap.fill(f"{e.name:<{width}}  {e.label}: {e.equation}", 79,
                      initial_indent="  ", subsequent_indent=" " * (width + 4))
        for e in REGISTRY)


def _epilog(*examples: str, algorithms: bool = False) -> str:
    text = (_algorithms_text() + "\n\n") if algorithms else ""
    return text + "examples:\n" + "\n".join(f"  {e}" for e in examples)


_EXIT = ("exit status: 0 success, 1 a run that failed (its log kept), 2 bad input (one line "
         "on stderr, nothing written), 130/143 interrupted by SIGINT/SIGTERM.")


def _sub(sub, name: str, help_text: str, *examples: str, algorithms: bool = False,
         description: str | None = None) -> argparse.ArgumentParser:
    return sub.add_parser(name, help=help_text,
                          description=textwrap.fill(description or help_text, 79),
                          epilog=_epilog(*examples, algorithms=algorithms),
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def _scenario_run_parser(sub, name: str, help_text: str, *examples: str
                         ) -> argparse.ArgumentParser:
    """The arguments plan and simulate share: SCENARIO --out [--algorithm] [--parquet]."""
    from spacearm.planners.registry import ALGORITHMS

    p = _sub(sub, name, help_text, *examples, algorithms=True)
    p.add_argument("scenario", help="scenario TOML file (docs/scenario.md)")
    p.add_argument("--out", required=True, metavar="FILE.csv",
                   help="run log CSV to write (and FILE.json, FILE.urdf beside it)")
    p.add_argument("--algorithm", metavar="NAME",
                   help=f"override planner.algorithm: {', '.join(ALGORITHMS)}")
    p.add_argument("--parquet", action="store_true",
                   help="also write the log as FILE.parquet")
    p.add_argument("--warm-start", metavar="RUN.json",
                   help="optimal: start the solve from a previous run's solved path (its "
                        "sidecar)")
    return p


def build_parser() -> argparse.ArgumentParser:
    from spacearm.planners.registry import ALGORITHMS

    p = argparse.ArgumentParser(
        prog="spacearm",
        description=textwrap.fill(
            "spacearm: free-floating space robots (a satellite base and a redundant arm), "
            "singularity-robust planners, kinematic, dynamic and real-time simulators (after "
            "Zhou et al., IJAC 2017). docs/cli.md has the details.", 79),
        epilog=_epilog("spacearm robot info --urdf package://example-robot-data/robots/"
                       "panda_description/urdf/panda.urdf",
                       "spacearm plan scenarios/paper-example1.toml --algorithm ctp "
                       "--out run.csv",
                       "spacearm simulate scenarios/panda-on-satellite.toml --dynamic "
                       "--out dyn.csv",
                       "spacearm rt scenarios/paper-example1.toml --monitor",
                       "spacearm view run.csv",
                       "spacearm reproduce --out results",
                       "spacearm COMMAND --help   (the options of one command)",
                       algorithms=True) + "\n\n" + textwrap.fill(_EXIT, 79),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"spacearm {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    robot = _sub(sub, "robot", "describe a robot model (robot info)",
                 "spacearm robot info", "spacearm robot info --urdf my_arm.urdf --json")
    rsub = robot.add_subparsers(dest="robot_command", required=True, metavar="SUBCOMMAND")
    info = _sub(rsub, "info", "DOF, chain, masses, end-effector at q0, singular values",
                "spacearm robot info",
                "spacearm robot info --urdf package://example-robot-data/robots/"
                "z1_description/urdf/z1.urdf",
                "spacearm robot info --urdf my_arm.urdf --ee-link tool0 --locked-joints "
                "finger_joint=20",
                "spacearm robot info --q0 0 -90 0 0 0 0 0 --json",
                description="Describes a robot as spacearm loads it: the chain it takes "
                            "(and how to change it), DOF, link masses, the end-effector and "
                            "the CoM at q0, the singular values of I_S, I_M, J_M and J_M P, and "
                            "a note for everything the loader tidied.")
    info.add_argument("--urdf", metavar="FILE",
                      help="URDF file or package://PKG/PATH (default: the built-in zhou2017)")
    info.add_argument("--base-link", metavar="LINK",
                      help="base link (default: the URDF's root link)")
    info.add_argument("--ee-link", metavar="LINK",
                      help="end-effector link (default: the end of the arm)")
    info.add_argument("--q0", nargs="+", metavar="DEG",
                      help="joint angles at which to describe it, deg (space or comma "
                           "separated; default: the robot's q0)")
    info.add_argument("--locked-joints", nargs="+", metavar="JOINT=VALUE",
                      help="lock joints at these values (deg, mm for a prismatic joint), as "
                           "robot.locked_joints")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=_cmd_robot_info)

    plan = _scenario_run_parser(
        sub, "plan", "plan and simulate a scenario kinematically",
        "spacearm plan scenarios/paper-example1.toml --out run.csv",
        "spacearm plan scenarios/paper-example2.toml --algorithm optimal --out o2.csv")
    plan.set_defaults(func=_cmd_plan)

    sim = _scenario_run_parser(
        sub, "simulate", "simulate a scenario (kinematic, or --dynamic)",
        "spacearm simulate scenarios/paper-example1.toml --dynamic --out dyn.csv",
        "spacearm simulate scenarios/panda-on-satellite.toml --dynamic --log-every-step "
        "--out panda.csv")
    sim.add_argument("--dynamic", action="store_true",
                     help="forward dynamics, computed torque and the joint servo")
    sim.add_argument("--log-every-step", action="store_true",
                     help="one row per dynamics step instead of per control cycle")
    sim.set_defaults(func=_cmd_simulate)

    rt = _sub(sub, "rt", "real-time simulation: a clock and the three tasks in real time",
              "spacearm rt scenarios/paper-example1.toml --duration 6 --stats s.json "
              "--out rt.csv",
              "spacearm rt scenarios/paper-example1.toml --monitor --record run.mcap",
              "spacearm rt scenarios/paper-example1.toml --lockstep --out rt.csv",
              algorithms=True)
    rt.add_argument("scenario", help="scenario TOML file (docs/scenario.md)")
    rt.add_argument("--rate", type=float, default=100.0, metavar="HZ",
                    help="clock rate in Hz (default 100; servo.rate_hz must be a multiple)")
    rt.add_argument("--duration", type=float, metavar="S",
                    help="simulated seconds (default: the task's)")
    rt.add_argument("--algorithm", metavar="NAME",
                    help=f"override planner.algorithm: {', '.join(ALGORITHMS)}")
    rt.add_argument("--stats", metavar="FILE.json", help="write the timing statistics as JSON")
    rt.add_argument("--warm-start", metavar="RUN.json",
                    help="optimal: start the solve from a previous run's solved path (its "
                         "sidecar)")
    rt.add_argument("--out", metavar="FILE.csv",
                    help="run log CSV to write (and FILE.json, FILE.urdf beside it)")
    rt.add_argument("--lockstep", action="store_true",
                    help="no clock: the tasks in order as fast as they go (equals simulate "
                         "--dynamic)")
    rt.add_argument("--monitor", action="store_true", help="serve the live monitor page")
    rt.add_argument("--port", type=int, default=0, metavar="P",
                    help="monitor port on 127.0.0.1 (default: any free one)")
    rt.add_argument("--allow-embed", action="store_true",
                    help="let pages on localhost origins frame the monitor (a Jupyter "
                         "notebook, docs/api.md)")
    rt.add_argument("--record", metavar="FILE.mcap",
                    help="record telemetry and parameter changes to FILE.mcap")
    rt.add_argument("--parquet", action="store_true",
                    help="also write the log as FILE.parquet (with --out)")
    rt.add_argument("--stall-misses", type=int, metavar="K",
                    help="the watchdog: K deadlines missed in a row is a stall "
                         "(default: simulation.stall_misses, 10)")
    rt.add_argument("--on-stall", choices=ON_STALL,
                    help="stop: a stall fails the run; continue: count and report it "
                         "(default: simulation.on_stall, stop)")
    rt.set_defaults(func=_cmd_rt)

    exp = _sub(sub, "export", "turn an MCAP recording into tables (CSV or Parquet)",
               "spacearm export run.mcap --to parquet   (run.parquet replays in spacearm view)",
               "spacearm export run.mcap --to csv --out tables/run.csv")
    exp.add_argument("recording", metavar="FILE.mcap", help="a recording of rt --record")
    exp.add_argument("--to", choices=("parquet", "csv"), required=True)
    exp.add_argument("--out", metavar="FILE",
                     help="output file (default: the recording's name, new suffix)")
    exp.set_defaults(func=_cmd_export)

    view = _sub(sub, "view", "replay finished runs in the monitor page (3D and plots)",
                "spacearm view results/example1/*.csv   (four planners overlaid)",
                "spacearm view results/panda-on-satellite/dynamic.csv",
                "spacearm view run.mcap run.parquet")
    view.add_argument("runs", nargs="+", metavar="RUN",
                      help="run log .csv (with its .json and .urdf), .parquet or .mcap")
    view.add_argument("--port", type=int, default=0, metavar="P",
                      help="port on 127.0.0.1 (default: any free one)")
    view.add_argument("--allow-embed", action="store_true",
                      help="let pages on localhost origins frame the page (Jupyter)")
    view.set_defaults(func=_cmd_view)

    rep = _sub(sub, "reproduce", "the paper's three examples times the compared algorithms",
               "spacearm reproduce --out results", "spacearm reproduce --no-figures")
    rep.add_argument("--out", default="results", metavar="DIR",
                     help="output directory (default results/)")
    rep.add_argument("--scenarios", metavar="DIR",
                     help="directory of paper-exampleN*.toml files")
    rep.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    rep.set_defaults(func=_cmd_reproduce)

    swp = _sub(sub, "sweep", "run a sweep file on Dask: Parquet results and maps",
               "spacearm sweep sweeps/zhou2017-feasibility.toml --out maps",
               "spacearm sweep sweeps/paper-study.toml --out study --limit 20",
               "spacearm sweep sweeps/paper-study.toml --out study --resume")
    swp.add_argument("sweep", help="sweep TOML file (docs/sweep.md)")
    swp.add_argument("--out", required=True, metavar="DIR",
                     help="output directory (results/, maps/, ...)")
    swp.add_argument("--scheduler", metavar="ADDRESS",
                     help="an existing Dask scheduler, e.g. tcp://HOST:8786 "
                          "(default: a LocalCluster on this machine)")
    swp.add_argument("--workers", type=int, metavar="N",
                     help="LocalCluster worker processes (default: one per core)")
    swp.add_argument("--limit", type=int, metavar="N",
                     help="run only the first N runs of the set")
    swp.add_argument("--run-timeout", type=float, metavar="SECONDS",
                     help="stop a run that takes longer (its row: status timeout; default: "
                          "10 x the run's estimated cost + 60 s)")
    swp.add_argument("--resume", action="store_true",
                     help="continue into a DIR with results (runs already there are skipped)")
    swp.add_argument("--no-report", action="store_true", help="skip the maps and summary")
    swp.set_defaults(func=_cmd_sweep)

    srep = _sub(sub, "sweep-report", "(re)write a sweep directory's maps and summary",
                "spacearm sweep-report maps")
    srep.add_argument("dir", help="directory written by spacearm sweep")
    srep.set_defaults(func=_cmd_sweep_report)

    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C: runs keep their log (interrupted)."""


def _on_sigterm(signum, frame) -> None:  # noqa: ARG001
    raise Terminated("terminated by SIGTERM")


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"spacearm: warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """The command: :func:`_main` with stdout/stderr safe from a closed pipe."""
    from spacearm.telemetry.outputs import closed_pipe_safe

    return closed_pipe_safe(_main, argv)


def _main(argv: Sequence[str] | None = None) -> int:
    import signal
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    old_show = warnings.showwarning
    warnings.showwarning = _show_warning
    old_term = None
    if args.command in ("plan", "simulate", "reproduce"):  # rt handles SIGTERM itself
        try:
            old_term = signal.signal(signal.SIGTERM, _on_sigterm)
        except ValueError:  # not the main thread
            old_term = None
    from spacearm.telemetry.outputs import claims

    try:
        with claims():  # every output checked against the others and the inputs, locked
            return int(args.func(args) or 0)
    except InputError as exc:
        print(f"spacearm: error: {exc}", file=sys.stderr)
        return 2
    except NativeUnavailable as exc:
        print(f"spacearm: error: {exc}", file=sys.stderr)
        return 2
    except RunFailure as exc:
        print(f"spacearm: run failed: {exc}", file=sys.stderr)
        return 1
    except Terminated:
        print("spacearm: terminated (SIGTERM); the log so far is kept", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("spacearm: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = old_show
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
