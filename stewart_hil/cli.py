"""The `stewart-hil` command and its subcommands.

Every subcommand takes ``--config FILE`` and ``--set dotted.key=value`` and validates the whole
configuration before anything moves. Any :class:`StewartError` ends the command with one line on
stderr and exit status 2 (1 for a fault during a run, as the run's handler decides).
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

from stewart_hil.errors import StewartError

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
    """Print the home pose, leg lengths and the plant's speed: a quick health check."""
    import numpy as np

    from stewart_hil.model import Model, inverse_kinematics, joint_space_terms

    cfg = load(args)
    model = Model.from_config(cfg)
    ik = inverse_kinematics(model, np.zeros(6))
    terms = joint_space_terms(model, np.zeros(6), np.zeros(6))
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
    from drives.rig import run_rig

    cfg = load(args)
    return run_rig(cfg, cfg["can"]["interface"], cfg["can"]["channel"],
                   single_cylinder=args.single_cylinder) or 0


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


_register("model-check", "print the home pose, leg lengths, static loads and plant speed",
          _setup_none, "stewart_hil.cli:cmd_model_check")
_register("rig", "run the virtual rig: six emulated CiA 402 drives on the plant",
          _setup_rig, "stewart_hil.cli:cmd_rig")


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
    except KeyboardInterrupt:
        print(f"stewart-hil {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
