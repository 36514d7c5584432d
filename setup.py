"""The one compiled part of stewart-hil (pyproject.toml has everything else): the forward
kinematics tracker's steps in C (stewart_hil/model/_fkc.c). Optional: where it cannot be built
(no C compiler), the install goes on and the numpy form runs (the same algorithm)."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("stewart_hil.model._fkc", ["stewart_hil/model/_fkc.c"],
                             optional=True)])
