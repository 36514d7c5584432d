"""``stewart-hil identify-friction``: the friction identification protocol (paper section 4.1).

The lead registers it in ``stewart_hil/cli.py`` with ``_common(p); _bus_args(p);
add_arguments(p)`` and the handler ``stewart_hil.identify.cli:cmd_identify_friction``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from stewart_hil.identify.weights import WeightChanger
from stewart_hil.transport import in_process as in_process_interface


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of identify-friction besides --config/--set and --interface/--channel/
    --bitrate."""
    p.add_argument("--out", metavar="DIR", help="output directory (default "
                                                "run.out_dir/identify-<time>)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lockstep", dest="lockstep", action="store_true", default=None,
                   help="SYNC as soon as the TPDOs are in (default with the in-process rig)")
    g.add_argument("--real-time", dest="lockstep", action="store_false",
                   help="SYNC every identify.period_s (default on any other interface: real "
                        "drives)")
    p.add_argument("--plan-only", action="store_true",
                   help="print the checked plan and exit (nothing moves)")
    p.add_argument("--analyse", metavar="SAMPLES_CSV",
                   help="re-analyse the samples.csv of an earlier run with this configuration "
                        "(nothing moves)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--cylinders", metavar="LIST",
                   help="identify several cylinders, one protocol run each: 'all' or indices "
                        "into can.node_ids such as 0,3,5; writes one friction.yaml with a law "
                        "per leg (default: the single cylinder identify.node_index)")
    p.add_argument("--monitor", metavar="[HOST:]PORT",
                   help="serve the live view to Foxglove (WebSocket) on PORT of 127.0.0.1, or of "
                        "HOST when given (docs/monitor.md); one cylinder (not with --cylinders)")
    p.add_argument("--jobs", type=int, default=1,
                   help="with --cylinders and the in-process rig: cylinders identified at a "
                        "time in worker processes (default 1)")


class _PausingChanger(WeightChanger):
    """Stops the live progress bar while the operator is asked (input() and a live display do
    not mix), restarts it when the weight is on."""

    def __init__(self, inner: WeightChanger, progress: Any) -> None:
        self.inner, self.progress = inner, progress

    def begin(self, weight_kg: float, series: int, total: int) -> None:
        self.progress.stop()
        self.inner.begin(weight_kg, series, total)

    def poll(self) -> float | None:
        got = self.inner.poll()
        if got is not None:
            self.progress.start()
        return got

    def close(self) -> None:
        self.inner.close()


def _progress(console: Any) -> Any:
    """The progress bar of the protocol (strokes; with --cylinders also the cylinders)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=console, transient=False)


def cmd_identify_friction(args: argparse.Namespace) -> int:
    from rich.console import Console

    from stewart_hil.cli import load
    from stewart_hil.identify import report
    from stewart_hil.identify.protocol import describe, load_plan
    from stewart_hil.identify.session import analyse, identify, rig_truth

    cfg = load(args)
    console = Console()
    plan = load_plan(cfg)       # refuses before anything moves: one line naming the stroke
    p = plan.protocol
    d = describe(plan)
    console.print(f"protocol: {len(p.weights_kg)} weights {list(p.weights_kg)} kg, "
                  f"{len(p.speeds_mps)} speeds {list(p.speeds_mps)} m/s (repeats "
                  f"{list(p.repeats)}), {d['strokes']} strokes, about {d['planned_duration_s']:.0f}"
                  f" s of motion at a {p.period_s * 1e3:g} ms period, node {p.node_id}")
    if getattr(args, "plan_only", False):
        for s in plan.strokes:
            console.print(f"  {s.label(len(plan.strokes))}: {s.start_m:.3f} -> {s.end_m:.3f} m, "
                          f"window {s.measure_s:.2f} s")
        return 0
    monitor = None
    if getattr(args, "monitor", None) is not None:
        from stewart_hil.cli import monitor_address
        from stewart_hil.errors import ConfigError

        if getattr(args, "cylinders", None) or getattr(args, "analyse", None):
            raise ConfigError("--monitor", args.monitor, "the live view follows one protocol run "
                                                         "(not with --cylinders or --analyse)")
        monitor = monitor_address(args)
    out = Path(args.out) if getattr(args, "out", None) else None
    in_process = in_process_interface(cfg["can"]["interface"])
    if in_process and not getattr(args, "analyse", None):
        from stewart_hil.extras import require_rig

        require_rig()          # the in-process rig: one line without the [rig] extra
    if getattr(args, "cylinders", None):
        return _identify_cylinders(args, cfg, out, in_process, console)
    if getattr(args, "analyse", None):
        from stewart_hil.identify.session import default_out_dir

        rec = report.read_samples_csv(Path(args.analyse))
        out = out or default_out_dir(cfg)
        out.mkdir(parents=True, exist_ok=True)
        outcome = analyse(plan, rec, out, truth=rig_truth(cfg) if in_process else None,
                          plots=not args.no_plots)
    else:
        progress = _progress(console)
        task = progress.add_task("strokes", total=len(plan.strokes))

        def on_stroke(stroke: Any, what: str) -> None:
            if stroke is None:
                progress.update(task, description=what)
            elif what == "start":
                progress.update(task, description=stroke.label(len(plan.strokes)))
            else:
                progress.advance(task)

        def wrap(ch: WeightChanger) -> WeightChanger:
            return ch if in_process and p.weight_change == "auto" else \
                _PausingChanger(ch, progress)

        with progress:
            outcome = identify(cfg, out, in_process=in_process, lockstep=args.lockstep,
                               on_stroke=on_stroke, echo=lambda line: console.print(line,
                                                                                    markup=False),
                               plots=not args.no_plots, wrap_changer=wrap, monitor=monitor)
    report.print_summary(outcome.fit, outcome.truth, console)
    if outcome.timing:
        t = outcome.timing
        console.print(f"{t['simulated_s']:.1f} s of protocol ({t['cycles']} SYNC cycles) in "
                      f"{t['wall_s']:.1f} s wall: {t['realtime_factor']:.1f}x real time")
    for name, path in outcome.files.items():
        console.print(f"  {name:14s} {path}")
    console.print(f"use it: cylinder: {{friction: {{include: "
                  f"{outcome.files['friction.yaml']}}}}}", markup=False)
    return 0


def _identify_cylinders(args: argparse.Namespace, cfg: Any, out: Path | None, in_process: bool,
                        console: Any) -> int:
    """--cylinders: the protocol once per cylinder, one friction.yaml with a law per leg."""
    from stewart_hil.errors import ConfigError
    from stewart_hil.identify.cylinders import identify_cylinders, parse_cylinders, print_table
    from stewart_hil.identify.protocol import load_plan
    from stewart_hil.identify.session import default_out_dir

    if getattr(args, "analyse", None):
        raise ConfigError("--analyse", "", "re-analyse one cylinder's samples.csv at a time "
                                           "(without --cylinders)")
    indices = parse_cylinders(args.cylinders, cfg)
    out = out or default_out_dir(cfg)
    n_strokes = len(load_plan(cfg).strokes)
    node_ids = cfg["can"]["node_ids"]
    console.print(f"cylinders {indices} (nodes {[node_ids[i] for i in indices]}), "
                  + ("in-process rig carrying each cylinder's true friction" if in_process else
                     "each on the test stand in turn (drive can.node_ids[i])"))
    progress = _progress(console)
    cyl_task = progress.add_task("cylinders", total=len(indices))
    stroke_tasks: dict[int, Any] = {}

    def on_event(i: int, kind: str, what: Any) -> None:
        if kind == "start":
            if not in_process:
                progress.console.print(f"cylinder {i}: mount the cylinder of node "
                                       f"{node_ids[i]} on the test stand (the first weight "
                                       f"prompt follows)")
            stroke_tasks[i] = progress.add_task(f"cylinder {i}", total=n_strokes)
        elif kind == "done":
            progress.advance(cyl_task)
            progress.update(stroke_tasks[i], description=f"cylinder {i} done")
        elif kind == "stroke" and what[0] == "done":
            progress.advance(stroke_tasks[i])
        elif kind == "note":
            progress.update(stroke_tasks[i], description=f"cylinder {i}: {what}")

    def wrap(ch: WeightChanger) -> WeightChanger:
        p = load_plan(cfg).protocol
        return ch if in_process and p.weight_change == "auto" else _PausingChanger(ch, progress)

    with progress:
        res = identify_cylinders(cfg, indices, out, in_process=in_process,
                                 lockstep=args.lockstep, jobs=args.jobs,
                                 plots=not args.no_plots, on_event=on_event,
                                 echo=lambda line: console.print(line, markup=False),
                                 wrap_changer=wrap)
    print_table(res.cylinders, res.friction, console)
    console.print(f"{len(res.cylinders)} cylinder(s) in {res.wall_s:.1f} s wall")
    for name, path in res.files.items():
        console.print(f"  {name:14s} {path}")
    console.print(f"use it: cylinder: {{friction: {{include: {res.files['friction.yaml']}}}}}",
                  markup=False)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (until the lead registers the subcommand):
    ``python -m stewart_hil.identify.cli --out DIR``."""
    from stewart_hil.cli import _bus_args, _common
    from stewart_hil.errors import StewartError

    p = argparse.ArgumentParser(prog="stewart-hil identify-friction",
                                description="friction identification on a single cylinder")
    _common(p)
    _bus_args(p)
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return cmd_identify_friction(args)
    except StewartError as exc:
        print(f"stewart-hil identify-friction: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
