"""Population studies: every law over many randomized rigs (docs/study.md).

- :mod:`~stewart_hil.study.uncertainty`: the rig population of ``config/uncertainty.yaml``,
  reproducible draws, complete rig configuration files;
- :mod:`~stewart_hil.study.store`: the SQLite store, one row per run;
- :mod:`~stewart_hil.study.campaign`: the engine (runs as Ray tasks, resumable) and
  ``stewart-hil campaign``;
- :mod:`~stewart_hil.study.report`: statistics, paired ratios, box plots.

Ray is imported only by the engine, when a campaign runs.
"""
