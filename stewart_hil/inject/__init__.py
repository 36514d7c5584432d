"""Fault injection on the CAN bus: a python-can bus wrapper and its fault specifications.

``FaultyBus`` wraps any python-can bus (master or rig side) and injects the faults of a
``FaultPlan``: dropped, delayed, duplicated or corrupted frames, bus-off, a silent node, an EMCY
mid-run and a rig kill, each logged with its cycle. See ``docs/faults.md``.

    bus = wrap(can.Bus(interface="virtual", channel="x"), "drop:rate=0.01,ids=0x181-0x186",
               seed=1)
    bus = can.Bus(interface="faulty", inner_interface="virtual", channel="x",
                  faults="busoff:at=10,cycles=5")
"""

from stewart_hil.inject.bus import (
    FaultEvent,
    FaultHook,
    FaultyBus,
    emcy_frame,
    kill_process_hook,
    register_interface,
    wrap,
)
from stewart_hil.inject.spec import (
    KINDS,
    FaultPlan,
    FaultSpec,
    as_plan,
    check_config,
    node_cob_ids,
    parse_spec,
    plan_from_config,
    plan_from_section,
)

__all__ = [
    "KINDS", "FaultEvent", "FaultHook", "FaultPlan", "FaultSpec", "FaultyBus", "as_plan",
    "check_config", "emcy_frame", "kill_process_hook", "node_cob_ids", "parse_spec",
    "plan_from_config", "plan_from_section", "register_interface", "wrap",
]
