"""The embedded default: the virtual rig in this process on the ``inprocess`` bus.

The rig is the same code as the ``stewart-hil rig`` process: emulated CiA 402 drives on the
MuJoCo plant, reached only through CAN frames; nothing here shortcuts the protocol."""

from __future__ import annotations

import uuid
from typing import TYPE_CHECKING, Any, Callable

from stewart_hil.runtime.loop import RunOptions, RunResult, run

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config


def virtual_channel() -> str:
    return f"stewart-hil-sim-{uuid.uuid4().hex[:10]}"


def sim_config(cfg: "Config", channel: str | None = None) -> "Config":
    """``cfg`` with the CAN link set to a private ``inprocess`` channel (the rig handles every
    frame inside the master's ``send()``: stewart_hil.transport.inproc)."""
    return cfg.with_overrides(["can.interface=inprocess",
                               f"can.channel={channel or virtual_channel()}"])


def simulate(cfg: "Config", opts: RunOptions, *, echo: Callable[[str], None] = print,
             rig_hook: Callable[[Any], None] | None = None, bus_wrap: Any = None) -> RunResult:
    """One run against an in-process virtual rig. ``rig_hook(rig)`` is called once the rig is
    up (tests, fault campaigns); ``bus_wrap(bus, side)`` may wrap either side's bus. Without a
    ``bus_wrap`` the faults of ``opts.faults`` (else the configuration's ``faults:`` section)
    are injected on the master's side, as ``stewart-hil sim`` does by default (its EMCY and
    rig-kill hooks act on the in-process rig)."""
    import can

    from drives.rig import Rig

    cfg = sim_config(cfg)
    channel = cfg["can"]["channel"]
    faulty = None
    with can.Bus(interface="inprocess", channel=channel) as rig_bus, \
            can.Bus(interface="inprocess", channel=channel) as master_bus:
        rb = bus_wrap(rig_bus, "rig") if bus_wrap else rig_bus
        mb = bus_wrap(master_bus, "master") if bus_wrap else master_bus
        if bus_wrap is None:
            from stewart_hil.inject import as_plan, plan_from_config, wrap

            plan = as_plan(opts.faults, source="--faults") if opts.faults is not None \
                else plan_from_config(cfg)
            if plan:
                mb = faulty = wrap(master_bus, plan, close_inner=False)
                opts.injectors.append(("master", faulty))
        try:
            with Rig(cfg, rb, lockstep=opts.lockstep) as rig:
                if faulty is not None:
                    from stewart_hil.runtime.safety import rig_fault_hook

                    faulty.add_hook(rig_fault_hook(rig))
                if rig_hook is not None:
                    rig_hook(rig)
                return run(cfg, opts, bus=mb, echo=echo, accounts=rig.accounts)
        finally:
            if faulty is not None:
                faulty.shutdown()
