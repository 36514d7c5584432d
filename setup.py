"""The compiled parts of stewart-hil (pyproject.toml has everything else), both optional: where
they cannot be built (no C compiler), the install goes on and the numpy forms run (the same
algorithms, the same numbers).

- stewart_hil.model._fkc: the forward kinematics tracker's steps (stewart_hil/model/_fkc.c);
- stewart_hil.control._lawc: the control laws' cycle (stewart_hil/control/_lawc.c), built
  without FMA contraction so that it rounds as numpy does.
"""

from setuptools import Extension, setup

setup(ext_modules=[
    Extension("stewart_hil.model._fkc", ["stewart_hil/model/_fkc.c"], optional=True),
    Extension("stewart_hil.control._lawc", ["stewart_hil/control/_lawc.c"], optional=True,
              extra_compile_args=["-ffp-contract=off"]),
])
