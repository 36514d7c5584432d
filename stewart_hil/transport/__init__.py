"""Project transports for python-can, registered through the ``can.interface`` entry point.

- ``udp_loopback`` (:class:`~stewart_hil.transport.udp.UdpLoopbackBus`): two processes on one
  machine, one CAN frame per UDP datagram between two endpoints on loopback addresses. It is
  not a CAN bus (no arbitration, no ACK, no error frames); it exists to run the master and the
  rig as two processes where there is no SocketCAN. docs/runtime.md says why it was chosen.
- ``inprocess`` (:class:`~stewart_hil.transport.inproc.InProcessBus`): parties of one process
  (the master and an in-process rig), frames handled in the sender's thread without a copy: the
  lockstep path of ``stewart-hil sim``, ``compare`` and studies.
"""

from stewart_hil.transport.inproc import InProcessBus
from stewart_hil.transport.udp import UdpLoopbackBus, free_ports, parse_channel

#: ``can.interface`` values that mean "the virtual rig in this process" (``virtual`` is kept as an
#: alias of ``inprocess`` for configurations written before it existed)
IN_PROCESS_INTERFACES = ("inprocess", "virtual")


def in_process(interface: object) -> bool:
    """Whether ``can.interface`` names the in-process virtual rig."""
    return str(interface) in IN_PROCESS_INTERFACES


__all__ = ["IN_PROCESS_INTERFACES", "InProcessBus", "UdpLoopbackBus", "free_ports", "in_process",
           "parse_channel"]
