"""Project transports for python-can, registered through the ``can.interface`` entry point.

- ``udp_loopback`` (:class:`~stewart_hil.transport.udp.UdpLoopbackBus`): two processes on one
  machine, one CAN frame per UDP datagram between two endpoints on loopback addresses. It is
  not a CAN bus (no arbitration, no ACK, no error frames); it exists to run the master and the
  rig as two processes where there is no SocketCAN. docs/runtime.md says why it was chosen.
"""

from stewart_hil.transport.udp import UdpLoopbackBus, free_ports, parse_channel

__all__ = ["UdpLoopbackBus", "free_ports", "parse_channel"]
