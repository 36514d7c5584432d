"""The CiA 301/402 drive emulator: one :class:`Drive` per node, object dictionary from the EDS.

See docs/drives.md. The state-machine table it shares with the master is
:mod:`stewart_hil.cia402`.
"""

from drives.cia402.drive import LIVE, Drive
from drives.cia402.od import Dictionary, Entry, SdoAbort, load_dictionary
from drives.cia402.profile import interpolation_period_s, period_problem
from drives.cia402.sdo import SdoServer

__all__ = ["Dictionary", "Drive", "Entry", "LIVE", "SdoAbort", "SdoServer", "interpolation_period_s",
           "load_dictionary", "period_problem"]
