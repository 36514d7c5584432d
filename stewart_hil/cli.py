"""The `stewart-hil` command and its subcommands.

Every subcommand takes ``--config FILE`` and ``--set dotted.key=value`` and validates the whole
configuration before anything moves. Any :class:`StewartError` ends the command with one line on
stderr and exit status 2 (1 for a fault during a run, as the run's handler decides).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Callable, Sequence

from stewart_hil.errors import StewartError
from stewart_hil.extras import RIG_MODULES, require_rig, rig_missing

Handler = Callable[[argparse.Namespace], int]


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML file merged over the defaults")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one dotted key (repeatable), e.g. --set rig.mass_kg=30")


def _bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--interface", help="python-can interface (socketcan, virtual, ...); "
                                       "default can.interface")
    p.add_argument("--channel", help="CAN channel (vcan0, can0, ...); default can.channel")
    p.add_argument("--bitrate", type=int, help="bit/s; default can.bitrate")


def load(args: argparse.Namespace):  # -> Config
    """The validated configuration of a command, with --interface/--channel folded in."""
    from stewart_hil.config import load_config

    sets = list(args.set)
    for opt, key in (("interface", "can.interface"), ("channel", "can.channel"),
                     ("bitrate", "can.bitrate")):
        val = getattr(args, opt, None)
        if val is not None:
            sets.append(f"{key}={val}")
    return load_config(args.config, sets)


# ------------------------------------------------------------------------------------------------


def cmd_model_check(args: argparse.Namespace) -> int:
    """Print the configuration directory in use, the home pose, leg lengths and the plant's
    speed: a quick health check."""
    import numpy as np

    from stewart_hil.model import Model, inverse_kinematics, joint_space_terms

    cfg = load(args)
    model = Model.from_config(cfg)
    ik = inverse_kinematics(model, np.zeros(6))
    terms = joint_space_terms(model, np.zeros(6), np.zeros(6))
    print(f"configuration    {cfg.root}")
    print(f"home height      {model.home_height:.4f} m")
    print("leg lengths      " + " ".join(f"{v:.4f}" for v in ik.lengths) + " m")
    print("static leg load  " + " ".join(f"{v:.1f}" for v in terms.G1) + " N")
    try:
        import time

        from drives.plant.platform import PlatformPlant
    except ImportError as exc:  # the [rig] extra is not installed
        print(f"plant            not available ({exc}); install stewart-hil[rig]")
        return 0
    plant = PlatformPlant(cfg)
    plant.reset(np.zeros(6))
    period = cfg["run"]["period_s"]
    torque = np.asarray(terms.G1) / (2 * np.pi / cfg["cylinder"]["screw_lead_m"])
    n = 600
    t0 = time.perf_counter()
    for _ in range(n):
        plant.advance(torque, period)
    wall = time.perf_counter() - t0
    print(f"plant speed      {n * period / wall:.1f}x real time at {period * 1e3:.2f} ms")
    return 0


def cmd_rig(args: argparse.Namespace) -> int:
    cfg = load(args)
    require_rig()
    from drives.rig import run_rig

    _check_eds(cfg)       # a malformed EDS is one line, before any bus is opened
    return run_rig(cfg, cfg["can"]["interface"], cfg["can"]["channel"],
                   single_cylinder=args.single_cylinder, lockstep=args.lockstep) or 0


def _run_opts(args: argparse.Namespace, lockstep_default: bool):  # -> RunOptions
    from pathlib import Path

    from stewart_hil.runtime.loop import RunOptions

    lockstep = lockstep_default if args.lockstep is None else args.lockstep
    return RunOptions(trajectory=args.trajectory, controller=args.controller, lockstep=lockstep,
                      out_dir=Path(args.out) if args.out else None,
                      dry_run=getattr(args, "dry_run", False),
                      live=not args.no_live and sys.stdout.isatty(), max_cycles=args.cycles,
                      faults=getattr(args, "faults", None), monitor=monitor_address(args))


def monitor_address(args: argparse.Namespace):  # -> MonitorAddress | None
    """``--monitor [HOST:]PORT`` checked before anything moves: the value, the Foxglove SDK
    installed, the port free (one line naming --monitor, exit 2)."""
    value = getattr(args, "monitor", None)
    if value is None:
        return None
    from stewart_hil.monitor import check_address, parse_address, require_sdk

    addr = parse_address(value)
    require_sdk()
    check_address(addr)
    return addr


def _monitor_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--monitor", metavar="[HOST:]PORT",
                   help="serve the live view to Foxglove (WebSocket) on PORT of 127.0.0.1, or of "
                        "HOST when given (docs/monitor.md); needs the [monitor] extra")


def _sim_faults(cfg, args: argparse.Namespace, opts):  # -> (bus_wrap, rig_hook, wrappers)
    """--faults (or the faults: section) on the master or the rig side of the virtual bus; the
    wrappers' emcy/kill_rig hooks act on the in-process rig (runtime.safety.rig_fault_hook)."""
    from stewart_hil.inject import as_plan, plan_from_config, wrap
    from stewart_hil.runtime.safety import rig_fault_hook

    plan = as_plan(args.faults, source="--faults") if args.faults is not None \
        else plan_from_config(cfg)
    if not plan:
        return None, None, []
    side = args.faults_side
    wrappers: list = []

    def bus_wrap(bus, which):
        if which != side:
            return bus
        w = wrap(bus, plan, close_inner=False)
        wrappers.append(w)
        opts.injectors.append((which, w))
        return w

    def rig_hook(rig):
        for w in wrappers:
            w.add_hook(rig_fault_hook(rig))

    return bus_wrap, rig_hook, wrappers


def _check_eds(cfg) -> None:
    """The rig's EDS loads and has every object the emulator needs: one ConfigError line."""
    from stewart_hil.errors import ConfigError

    path = cfg.path("drive.eds")
    try:
        from drives.cia402.drive import Drive
        from drives.cia402.od import load_dictionary

        Drive(int(cfg["can"]["node_ids"][0]), cfg, lambda cob, data: None,
              dictionary=load_dictionary(path, int(cfg["can"]["node_ids"][0])))
    except StewartError:
        raise
    except Exception as exc:  # noqa: BLE001 - any parser failure is one line
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ConfigError(cfg.source_of("drive.eds"), "drive.eds",
                          f"{path}: not a usable EDS ({type(exc).__name__}: {text[:200]})"
                          ) from exc


def cmd_run(args: argparse.Namespace) -> int:
    """The controller against the drives on can.interface/can.channel (a rig process or real
    drives)."""
    from stewart_hil.runtime.loop import print_summary, run

    cfg = load(args)
    opts = _run_opts(args, lockstep_default=bool(cfg["run"]["lockstep"]))
    result = run(cfg, opts)
    print_summary(result.summary)
    print(f"run directory: {result.out_dir}")
    return result.exit_code


def cmd_sim(args: argparse.Namespace) -> int:
    """The same run with the virtual rig in this process over the inprocess bus."""
    from stewart_hil.runtime.loop import print_summary
    from stewart_hil.runtime.sim import simulate

    # The in-process rig boots fresh, unconfigured drives: `sim` commissioning writes the PDO
    # maps even under a hardware profile that only verifies them (can.commissioning: verify).
    args.set = list(args.set) + ["can.commissioning=write"]
    cfg = load(args)
    opts = _run_opts(args, lockstep_default=True)
    require_rig()
    _check_eds(cfg)
    bus_wrap, rig_hook, wrappers = _sim_faults(cfg, args, opts)
    try:
        result = simulate(cfg, opts, bus_wrap=bus_wrap, rig_hook=rig_hook)
    finally:
        for w in wrappers:
            w.shutdown()
    print_summary(result.summary)
    print(f"run directory: {result.out_dir}")
    return result.exit_code


def cmd_compare(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from rich.console import Console
    from rich.markdown import Markdown

    from stewart_hil.compare import CONTROLLERS, MOTIONS, compare, markdown_table
    from stewart_hil.errors import ConfigError
    from stewart_hil.trajectory import load_trajectory

    cfg = load(args)
    require_rig()
    ctrls = tuple(c.strip() for c in args.controllers.split(",")) if args.controllers \
        else CONTROLLERS
    mots = tuple(m.strip() for m in args.motions.split(",")) if args.motions else MOTIONS
    for c in ctrls:
        if c not in CONTROLLERS:
            raise ConfigError("--controllers", c, f"unknown controller (one of "
                                                  f"{', '.join(CONTROLLERS)})")
    for m in mots:
        load_trajectory(m, cfg)    # every motion checked before anything runs
    out = Path(args.out) if args.out else Path(cfg["run"]["out_dir"]) / (
        "compare-" + time.strftime("%Y%m%d-%H%M%S"))
    report = compare(cfg, args.config, args.set, out, ctrls, mots, jobs=args.jobs,
                     progress=sys.stdout.isatty())
    Console().print(Markdown(markdown_table(report)))
    print(f"compare directory: {out}")
    return 0


SUBCOMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], str]] = {}


def _register(name: str, help_: str, setup: Callable[[argparse.ArgumentParser], None],
              target: str) -> None:
    SUBCOMMANDS[name] = (help_, setup, target)


def _setup_none(p: argparse.ArgumentParser) -> None:
    _common(p)


def _setup_rig(p: argparse.ArgumentParser) -> None:
    _common(p)
    _bus_args(p)
    p.add_argument("--single-cylinder", action="store_true",
                   help="one drive on the single-cylinder friction rig")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lockstep", dest="lockstep", action="store_true", default=None,
                   help="the master waits for TPDOs: wall-clock watchdogs "
                        "(drive.lockstep_timeout_s)")
    g.add_argument("--real-time", dest="lockstep", action="store_false",
                   help="the master paces SYNC: SYNC watchdog in periods (default run.lockstep)")


def _setup_run(p: argparse.ArgumentParser) -> None:
    _common(p)
    _bus_args(p)
    p.add_argument("--trajectory", default="roll",
                   help="a name in config/trajectories/ or a YAML file (default roll)")
    p.add_argument("--controller", default="RJTSC", choices=("RJTSC", "RJSC", "PIDJSC"))
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lockstep", dest="lockstep", action="store_true", default=None,
                   help="wait for all TPDOs instead of the clock (deterministic)")
    g.add_argument("--realtime", dest="lockstep", action="store_false",
                   help="pace SYNC by the clock")
    p.add_argument("--out", metavar="DIR", help="run directory (default run.out_dir/<stamp>-...)")
    p.add_argument("--no-live", action="store_true", help="no live view")
    p.add_argument("--cycles", type=int, help="stop (smoothly) after this many cycles")
    p.add_argument("--faults", metavar="SPEC",
                   help="inject faults on the bus (docs/faults.md), e.g. "
                        "'drop:rate=0.01,ids=0x181-0x186'; default: the faults: section")
    _monitor_arg(p)


def _setup_sim(p: argparse.ArgumentParser) -> None:
    _setup_run(p)
    p.add_argument("--faults-side", choices=("master", "rig"), default="master",
                   help="which side of the virtual bus --faults wraps (default master)")


def _setup_run_hw(p: argparse.ArgumentParser) -> None:
    _setup_run(p)
    p.add_argument("--dry-run", action="store_true",
                   help="drives stay disabled; torques are computed and recorded, not sent")


_register("run", "run a motion against the drives on a CAN interface (real or a rig process)",
          _setup_run_hw, "stewart_hil.cli:cmd_run")
_register("sim", "run a motion against the virtual rig in this process (lockstep by default)",
          _setup_sim, "stewart_hil.cli:cmd_sim")
def _setup_compare(p: argparse.ArgumentParser) -> None:
    _common(p)
    p.add_argument("--controllers", help="comma-separated subset of RJTSC,RJSC,PIDJSC")
    p.add_argument("--motions", help="comma-separated motions (names in config/trajectories/)")
    p.add_argument("--out", metavar="DIR", help="output directory")
    p.add_argument("--jobs", type=int, default=2, help="parallel runs (default 2)")


_register("compare", "every controller on every motion against the virtual rig (paper 4.3)",
          _setup_compare, "stewart_hil.cli:cmd_compare")
def _setup_campaign(p: argparse.ArgumentParser) -> None:
    _common(p)
    p.add_argument("action", nargs="?", choices=("report",),
                   help="'report DIR': write and print the report of a campaign directory")
    p.add_argument("report_dir", nargs="?", metavar="DIR", help="the campaign directory")
    p.add_argument("--rigs", type=int, help="how many rigs to draw (config/uncertainty.yaml)")
    p.add_argument("--seed", type=int, default=0, help="study seed (default 0): rig i of seed S "
                                                       "is always the same rig")
    p.add_argument("--controllers", help="comma-separated laws (RJTSC,RJSC,PIDJSC) and defined "
                                         "variants; default: every defined variant, else the "
                                         "three laws")
    p.add_argument("--variant", action="append", default=[], metavar="NAME=LAW[+FILE][+K=V]",
                   help="a law with settings of its own: configuration files and/or --set "
                        "expressions joined by '+' (repeatable; docs/study.md, 'Variants')")
    p.add_argument("--variants", metavar="FILE", help="a YAML file of variants: NAME: "
                                                      "{controller, include, set}")
    p.add_argument("--motions", help="comma-separated motions (names in config/trajectories/ "
                                     "or YAML files); default the paper's six")
    p.add_argument("--out", metavar="DIR", help="campaign directory (store, rigs, report)")
    p.add_argument("--address", help="an existing Ray cluster: auto or HOST:PORT (default: a "
                                     "local Ray on 127.0.0.1, started and stopped here)")
    p.add_argument("--cpus", "--jobs", dest="cpus", type=int,
                   help="workers of the local Ray (default: one per core)")
    p.add_argument("--keep-runs", action="store_true",
                   help="keep every run's directory under DIR/runs (about 12 MB each)")
    p.add_argument("--retry-errors", action="store_true",
                   help="run again the runs whose row has status error")


def _check_study_options(args: argparse.Namespace, out_is: str) -> None:
    """The options campaign and tune share: --seed, --out (``out_is`` names what it holds),
    --cpus and --address; one line naming the option at fault."""
    from stewart_hil.errors import ConfigError

    if args.seed < 0:
        raise ConfigError("--seed", str(args.seed), "must be >= 0")
    if not args.out:
        raise ConfigError("--out", "", f"required: {out_is}")
    if args.cpus is not None and args.cpus < 1:
        raise ConfigError("--cpus", str(args.cpus), "must be >= 1")
    if args.cpus is not None and args.address:
        raise ConfigError("--cpus", str(args.cpus), "applies to the local Ray only (each node "
                                                    "of a cluster says its own: ray start "
                                                    "--num-cpus)")


def cmd_campaign(args: argparse.Namespace) -> int:
    """Every law over randomized rigs as Ray tasks (docs/study.md); or `campaign report DIR`."""
    from pathlib import Path

    from rich.console import Console
    from rich.markdown import Markdown

    from stewart_hil.errors import ConfigError
    from stewart_hil.study.campaign import MOTIONS, run_campaign
    from stewart_hil.study.report import markdown, write_report

    cfg = load(args)
    if args.action == "report":
        if not args.report_dir:
            raise ConfigError("campaign report", "DIR", "missing: the campaign directory")
        rep = write_report(Path(args.report_dir), cfg)
        Console().print(Markdown(markdown(rep, rep.get("meta"))))
        print(f"report: {Path(args.report_dir) / 'report.md'}")
        return 0
    if args.rigs is None or args.rigs < 1:
        raise ConfigError("--rigs", "", "required: a positive number of rigs")
    _check_study_options(args, "the campaign directory")
    from stewart_hil.study.variants import load_variants, parse_variant, select

    defined = (load_variants(args.variants) if args.variants else []) + \
        [parse_variant(v) for v in args.variant]
    wanted = [c.strip() for c in args.controllers.split(",")] if args.controllers else None
    ctrls = select(defined, wanted)
    mots = tuple(m.strip() for m in args.motions.split(",")) if args.motions else MOTIONS
    out = Path(args.out)
    ev, rep = run_campaign(cfg, out, rigs=args.rigs, seed=args.seed, controllers=ctrls,
                           motions=mots, address=args.address, cpus=args.cpus,
                           keep_runs=args.keep_runs, progress=sys.stdout.isatty(),
                           retry_errors=args.retry_errors)
    Console().print(Markdown(markdown(rep, rep.get("meta"))))
    print(f"campaign directory: {out} ({ev.ran} runs now, {ev.skipped} from the store; "
          f"{ev.wall_s:.0f} s)")
    if ev.interrupted:
        print(f"stewart-hil campaign: stopped by a signal; {len(ev.rows)} runs are in the store, "
              f"the same command resumes", file=sys.stderr)
        return 128 + int(ev.signal or 2)
    return 0


_register("campaign", "every law over randomized rigs as Ray tasks, resumable; 'campaign "
          "report DIR' for the statistics", _setup_campaign, "stewart_hil.cli:cmd_campaign")


def _setup_tune(p: argparse.ArgumentParser) -> None:
    _common(p)
    p.add_argument("action", nargs="?", choices=("report",),
                   help="'report DIR': write and print the report of a tuning directory")
    p.add_argument("report_dir", nargs="?", metavar="DIR", help="the tuning directory")
    p.add_argument("--controller", help="the law to tune: RJTSC, RJSC or PIDJSC")
    p.add_argument("--rigs", type=int, help="training rigs drawn with the seed "
                                            "(config/uncertainty.yaml)")
    p.add_argument("--trials", type=int, help="trials in total (the same command with more "
                                              "continues the study)")
    p.add_argument("--seed", type=int, default=0, help="tuning seed (default 0): the training "
                                                       "rigs and the sampler")
    p.add_argument("--motions", help="comma-separated tuning motions (default: the paper's six, "
                                     "shortened: docs/tuning.md)")
    p.add_argument("--candidates", type=int, default=None,
                   help="the best trials whose margins are checked, best first, until one "
                        "passes (default: every trial)")
    p.add_argument("--load-margin", type=float, default=0.0, metavar="KG",
                   help="a sixth margin: +KG of payload in the middle of each training run, "
                        "judged on its cost alone (default 0: off; docs/tuning.md)")
    p.add_argument("--load-floor", type=float, default=5.0, metavar="COST",
                   help="the load margin's highest accepted cost (default 5: five times the "
                        "paper's bound)")
    p.add_argument("--load-in-search", action="store_true",
                   help="with --load-margin: every trial also runs the load margin's runs and "
                        "its value gains max(0, their worst cost - the floor), so the search "
                        "sees the load change (twice the runs a trial; a new study)")
    p.add_argument("--x2-in-search", action="store_true",
                   help="every trial also runs the gains x2 margin's runs, and a trial that "
                        "fails it is infeasible to TPE (Optuna's constraints), so the search "
                        "learns the 6 dB margin (more runs a trial; a new study)")
    p.add_argument("--out", metavar="DIR", help="tuning directory (tune.sqlite, campaign.sqlite, "
                                                "report, <law>.yaml)")
    p.add_argument("--check", metavar="TRIAL|configured",
                   help="run no trial: check every margin of one gain set on the study's "
                        "training rigs (the same options as the tuning), a trial's number or "
                        "'configured' (the gains of --config/--set, as given); adds its runs to "
                        "DIR's store and writes DIR/check-<...>.json")
    p.add_argument("--address", help="an existing Ray cluster: auto or HOST:PORT (default: a "
                                     "local Ray on 127.0.0.1, started and stopped here)")
    p.add_argument("--cpus", "--jobs", dest="cpus", type=int,
                   help="workers of the local Ray (default: one per core)")


def cmd_tune(args: argparse.Namespace) -> int:
    """One tuning procedure for every law, with stability margins (docs/tuning.md); or
    `tune report DIR`."""
    import shlex
    from pathlib import Path

    from rich.console import Console
    from rich.markdown import Markdown

    from stewart_hil.errors import ConfigError
    from stewart_hil.study.campaign import CONTROLLERS

    cfg = load(args)
    from stewart_hil.study import tune

    if args.action == "report":
        if not args.report_dir:
            raise ConfigError("tune report", "DIR", "missing: the tuning directory")
        rep = tune.write_report(Path(args.report_dir))
        Console().print(Markdown(tune.markdown(rep)))
        print(f"report: {Path(args.report_dir) / 'report.md'}")
        return 0
    if not args.controller or args.controller not in CONTROLLERS:
        raise ConfigError("--controller", args.controller or "",
                          f"required: one of {', '.join(CONTROLLERS)}")
    if args.check is not None and args.trials is None:
        args.trials = 1                  # not read: --check runs no trial
    for opt, v in (("--rigs", args.rigs), ("--trials", args.trials)):
        if v is None or v < 1:
            raise ConfigError(opt, "" if v is None else str(v), "required: a positive number")
    if args.candidates is not None and args.candidates < 1:
        raise ConfigError("--candidates", str(args.candidates), "must be >= 1")
    _check_study_options(args, "the tuning directory")
    require_rig()
    if not (0.0 <= args.load_margin <= 1e4) or not math.isfinite(args.load_margin):
        raise ConfigError("--load-margin", str(args.load_margin), "must be 0..10000 kg")
    if not (args.load_floor > 0.0) or not math.isfinite(args.load_floor):
        raise ConfigError("--load-floor", str(args.load_floor), "must be > 0")
    if args.load_in_search and not args.load_margin > 0:
        raise ConfigError("--load-in-search", "", "needs --load-margin KG (the payload step "
                                                  "the search and the margin use)")
    margins = tune.MarginSettings(candidates=args.candidates, load_kg=args.load_margin,
                                  load_floor=args.load_floor)
    hw_cfg = tune.hardware_config(args.config, args.set, margins.hardware)
    motions = [m.strip() for m in args.motions.split(",")] if args.motions else None
    command = "stewart-hil " + " ".join(shlex.quote(a) for a in sys.argv[1:]) \
        if sys.argv and sys.argv[0].endswith("stewart-hil") else ""
    res = tune.run_tune(cfg, Path(args.out), controller=args.controller, rigs=args.rigs,
                        trials=args.trials, seed=args.seed, hw_cfg=hw_cfg, motions=motions,
                        address=args.address, cpus=args.cpus, progress=sys.stdout.isatty(),
                        margins=margins, command=command,
                        load_search=args.load_in_search, check=args.check,
                        x2_search=args.x2_in_search)
    if res.check is not None:
        Console().print(Markdown(tune.check_markdown(res.check)))
        print(f"tuning directory: {res.out_dir} ({res.runs_ran} runs now; {res.wall_s:.0f} s)")
        if res.interrupted:
            print("stewart-hil tune: stopped by a signal; the same command resumes",
                  file=sys.stderr)
            return 128 + int(res.signal or 2)
        return 0 if res.check.get("accepted") else 1
    Console().print(Markdown(tune.markdown(res.report)))
    print(f"tuning directory: {res.out_dir} ({res.trials} trials, {res.ran_trials} now; "
          f"{res.runs_ran} runs now; {res.wall_s:.0f} s)")
    if res.interrupted:
        print("stewart-hil tune: stopped by a signal; the same command resumes",
              file=sys.stderr)
        return 128 + int(res.signal or 2)
    if res.yaml_path is not None:
        print(f"accepted gains: {res.yaml_path}")
        return 0
    print("stewart-hil tune: no candidate met every margin (no gains file written)",
          file=sys.stderr)
    return 1


_register("tune", "tune one law's gains on randomized training rigs with stability margins "
          "(Optuna + Ray), resumable; 'tune report DIR' for the report", _setup_tune,
          "stewart_hil.cli:cmd_tune")


def _setup_identify(p: argparse.ArgumentParser) -> None:
    _common(p)
    _bus_args(p)
    from stewart_hil.identify.cli import add_arguments

    add_arguments(p)


_register("identify-friction",
          "identify the cylinder friction law on the single-cylinder rig (paper 4.1)",
          _setup_identify, "stewart_hil.identify.cli:cmd_identify_friction")
_register("model-check", "print the configuration directory, the home pose, leg lengths, "
          "static loads and plant speed",
          _setup_none, "stewart_hil.cli:cmd_model_check")
_register("rig", "run the virtual rig: six emulated CiA 402 drives on the plant",
          _setup_rig, "stewart_hil.cli:cmd_rig")


def _setup_export(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (run.bin, can.*.spool)")
    p.add_argument("--can", choices=("asc", "log", "blf", "none"), default="asc",
                   help="the CAN log's format (default asc; none: no CAN log)")
    p.add_argument("--no-csv", action="store_true", help="do not write run.csv")
    p.add_argument("--no-mcap", action="store_true",
                   help="do not write run.mcap (the channels and CAN frames for Foxglove)")


def cmd_export(args: argparse.Namespace) -> int:
    """run.csv from run.bin and the CAN log from its spool: the text forms a run longer than
    run.record.text_max_s does not write at close (also after a killed run); run.mcap from both
    (written during the run; again here, e.g. after a killed run or with run.record.mcap off)."""
    from pathlib import Path

    from stewart_hil.bus.trace import SPOOL_SUFFIX, convert_spool
    from stewart_hil.errors import ConfigError
    from stewart_hil.runtime.record import export_csv

    d = Path(args.run_dir)
    if not (d / "run.bin").is_file() or not (d / "run.columns.json").is_file():
        raise ConfigError(str(d), "", "not a run directory: run.bin or run.columns.json missing")
    if not args.no_csv:
        print(export_csv(d))
    if not args.no_mcap:
        print(_export_mcap(d))
    if args.can != "none":
        spools = sorted(d.glob(f"*{SPOOL_SUFFIX}"))
        if not spools:
            print(f"stewart-hil export: {d}: no CAN spool (the log was written at close)",
                  file=sys.stderr)
        for sp in spools:
            base = sp.name[:-len(SPOOL_SUFFIX)]
            stem = base.rsplit(".", 1)[0] if base.endswith((".asc", ".log", ".blf")) else base
            print(convert_spool(sp, args.can, out=sp.with_name(stem)))
    return 0


def _export_mcap(d):  # -> Path
    """run.mcap of a run directory (stewart_hil.monitor.mcap.write_mcap): the geometry and
    friction law from run.json's configuration (the defaults when a killed run left none)."""
    import json

    from stewart_hil.config import load_config
    from stewart_hil.config.loader import Config
    from stewart_hil.monitor.channels import MonitorSettings
    from stewart_hil.monitor.mcap import write_mcap

    try:
        summary = json.loads((d / "run.json").read_text())
        cfg = Config(summary["config"])
        controller = str(summary.get("controller") or "RJTSC")
    except (OSError, ValueError, KeyError):
        cfg, controller = load_config(), "RJTSC"
    meta = {"controller": controller, "exported": "stewart-hil export"}
    return write_mcap(d, MonitorSettings.from_config(cfg, controller),
                      float(cfg["run"].get("monitor", {}).get("rate_hz", 50.0)), meta)


_register("export", "write run.csv, the CAN log and run.mcap of a run directory from its binary "
          "record",
          _setup_export, "stewart_hil.cli:cmd_export")


# -- `stewart-hil drives scan|check|configure` (deployment to real drives: docs/hardware.md) ----


def _setup_drives(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="drives_command", metavar="ACTION")
    sub.required = True
    s = sub.add_parser("scan", help="list the nodes on the bus (heartbeat/boot-up, SDO probe, "
                                    "identity, device type, error register, name)")
    c = sub.add_parser("check", help="read back every object the configuration sets and print "
                                     "the differences (exit 1 if any)")
    k = sub.add_parser("configure", help="write the configuration into the drives (and store "
                                         "it with --store), then read it back")
    for q in (s, c, k):
        _common(q)
        _bus_args(q)
    s.add_argument("--probe-all", action="store_true", help="SDO-probe node ids 1..127, not "
                                                           "only can.node_ids")
    s.add_argument("--listen", type=float, default=1.0, metavar="S",
                   help="listen for boot-ups and heartbeats this long first (default 1 s)")
    s.add_argument("--probe-timeout", type=float, metavar="S",
                   help="wait this long for the SDO probes' answers (default can.sdo_timeout_s)")
    k.add_argument("--store", action="store_true",
                   help="save the parameters in the drives (0x1010:01 'save') where supported")


def cmd_drives(args: argparse.Namespace) -> int:
    from stewart_hil.bus import tools

    cfg = load(args)
    if args.drives_command == "scan":
        return tools.run_scan(cfg, args.listen, args.probe_all, args.probe_timeout)
    if args.drives_command == "check":
        return tools.run_check(cfg)
    return tools.run_configure(cfg, args.store)


_register("drives", "commission real (or emulated) drives: scan the bus, check or configure "
          "them against the configuration", _setup_drives, "stewart_hil.cli:cmd_drives")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="stewart-hil", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (help_, setup, target) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        setup(p)
        p.set_defaults(_target=target)
    return parser


def _resolve(target: str) -> Handler:
    import importlib

    mod, _, fn = target.partition(":")
    return getattr(importlib.import_module(mod), fn)  # type: ignore[no-any-return]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(_resolve(args._target)(args) or 0)
    except StewartError as exc:
        print(f"stewart-hil {args.command}: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # a path to the rig that require_rig() does not guard
        if exc.name not in RIG_MODULES:
            raise
        print(f"stewart-hil {args.command}: {rig_missing(exc.name)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stewart-hil {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
