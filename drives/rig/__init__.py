"""The virtual rig: emulated CiA 402 drives on one plant, served on one python-can bus.

``Rig(cfg, bus)`` in-process (tests, the embedded default on the ``virtual`` interface);
``run_rig(cfg, interface, channel)`` / ``main(argv)`` as the ``stewart-hil rig`` process.
"""

from drives.rig.fake_plant import SpringPlant
from drives.rig.rig import Plant, Rig, main, run_rig

__all__ = ["Plant", "Rig", "SpringPlant", "main", "run_rig"]
