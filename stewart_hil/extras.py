"""The optional ``[rig]`` extra: what the virtual rig needs beyond the controller side.

The controller side (``run``, ``drives``, ``model-check``, identification on real drives) imports
only the base dependencies. The virtual rig (``drives.plant``, and through it ``sim``, ``rig``,
``compare`` and ``identify-friction`` in process: ``inprocess``/``virtual``) also needs
MuJoCo; without it those commands end with one line saying how to install it, never an
ImportError traceback.
"""

from __future__ import annotations

import importlib

from stewart_hil.errors import StewartError

#: The modules of the ``[rig]`` extra (pyproject.toml) that ``drives.plant`` imports.
RIG_MODULES = ("mujoco",)


def rig_missing(name: str) -> str:
    """The one-line message for a missing ``[rig]`` module ``name``."""
    return (f"the virtual rig needs {name}, which is not installed here: pip install "
            f"'stewart-hil[rig]' (run, drives and model-check work without it)")


def require_rig() -> None:
    """Import the ``[rig]`` modules, or raise one :class:`StewartError` line naming the missing
    one. A module that is there but fails inside its own imports is not hidden."""
    for name in RIG_MODULES:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            raise StewartError(rig_missing(name)) from exc
