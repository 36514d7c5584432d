#!/usr/bin/env python3
"""Write docs/foxglove-layout.json: a Foxglove layout for the monitor's channels (docs/monitor.md).

    .venv/bin/python tools/foxglove_layout.py [OUT]

Built with the Foxglove SDK's layout types (``foxglove.layouts``, the [monitor] extra), so the file
is the format Foxglove imports (Layouts > Import from file). Tabs: the platform in 3-D with the
event log and the drives; tracking (pose, errors); legs (lengths, forces); friction (each leg's
Coulomb estimate between its moving bounds, the load estimates); timing (and the monitor's own
counts). tests/test_monitor.py checks that the committed file is what this writes and that every
path in it names a field of a channel's schema.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "foxglove-layout.json"
DOF = ("x", "y", "z", "roll", "pitch", "yaw")
ERR = ("x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg")


def layout() -> str:
    import foxglove.layouts as fl

    def plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=label, timestamp_method="receiveTime")
                   for v, label in series], show_legend=True))

    def column(*panels: object, proportions: tuple[float, ...] | None = None
               ) -> fl.SplitContainer:
        props = proportions or (1.0,) * len(panels)
        return fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=p, content=c) for p, c in zip(props, panels)])

    def row(*panels: object, proportions: tuple[float, ...] | None = None) -> fl.SplitContainer:
        props = proportions or (1.0,) * len(panels)
        return fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=p, content=c) for p, c in zip(props, panels)])

    legs = range(6)
    three_d = fl.ThreeDeePanel(title="platform", config=fl.ThreeDeeConfig(
        follow_tf="base", fixed_frame="base",
        topics={"/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    platform = row(
        three_d,
        column(fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/events",
                                                                min_log_level=1)),
               fl.RawMessagesPanel(title="drives", config=fl.RawMessagesConfig(
                   topic_path="/drives.state")),
               fl.StateTransitionsPanel(title="phase", config=fl.StateTransitionsConfig(
                   paths=[fl.StateTransitionsSeries(value="/pose.phase", label="phase")])),
               proportions=(2.0, 1.0, 1.0)),
        proportions=(2.0, 1.0))
    tracking = column(
        row(plot("translation desired / measured (m)",
                 [(f"/pose.{w}.{d}", f"{d} {w}") for d in DOF[:3]
                  for w in ("desired", "measured")]),
            plot("rotation desired / measured (rad)",
                 [(f"/pose.{w}.{d}", f"{d} {w}") for d in DOF[3:]
                  for w in ("desired", "measured")])),
        row(plot("translation error (mm)", [(f"/tracking_error.pose.{e}", e) for e in ERR[:3]]),
            plot("rotation error (deg)", [(f"/tracking_error.pose.{e}", e) for e in ERR[3:]]),
            plot("leg errors (mm)", [(f"/tracking_error.legs_mm[{i}]", f"leg {i}")
                                     for i in legs])))
    legs_tab = column(
        plot("leg lengths (m)", [(f"/legs.length_m[{i}]", f"leg {i}") for i in legs]
             + [(f"/legs.length_desired_m[{i}]", f"leg {i} desired") for i in legs]),
        plot("leg forces (N)", [(f"/legs.force_n[{i}]", f"leg {i}") for i in legs]))
    friction = column(
        row(*(plot(f"leg {i}: Coulomb estimate in its bounds (N)",
                   [(f"/friction.coulomb_n[{i}]", "Fc_hat"),
                    (f"/friction.coulomb_lo_n[{i}]", "lower bound"),
                    (f"/friction.coulomb_hi_n[{i}]", "upper bound")]) for i in range(3))),
        row(*(plot(f"leg {i}: Coulomb estimate in its bounds (N)",
                   [(f"/friction.coulomb_n[{i}]", "Fc_hat"),
                    (f"/friction.coulomb_lo_n[{i}]", "lower bound"),
                    (f"/friction.coulomb_hi_n[{i}]", "upper bound")]) for i in range(3, 6))),
        row(plot("load estimates F_L_hat (N)", [(f"/friction.load_n[{i}]", f"leg {i}")
                                                 for i in legs]),
            plot("viscous estimates (N s/m)", [(f"/friction.viscous_nspm[{i}]", f"leg {i}")
                                                for i in legs])))
    timing = column(
        plot("timing (us)", [("/timing.lateness_us", "lateness"), ("/timing.compute_us", "compute"),
                             ("/timing.tpdo_latency_us", "SYNC to TPDOs"),
                             ("/timing.rpdo_send_us", "RPDO send"), ("/timing.cycle_us", "cycle")]),
        row(plot("TPDO age (cycles)", [(f"/drives.tpdo_age[{i}]", f"leg {i}") for i in legs]),
            plot("monitor (live only)", [("/monitor.rows_missed", "rows missed"),
                                         ("/monitor.samples_dropped", "samples dropped"),
                                         ("/monitor.frames_missed", "frames missed")])))
    content = fl.TabContainer(tabs=[
        fl.TabItem(title="platform", content=platform),
        fl.TabItem(title="tracking", content=tracking),
        fl.TabItem(title="legs", content=legs_tab),
        fl.TabItem(title="friction", content=friction),
        fl.TabItem(title="timing", content=timing),
    ])
    import json

    return json.dumps(json.loads(fl.Layout(content=content).to_json()), indent=1) + "\n"


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else OUT
    out.write_text(layout())
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
