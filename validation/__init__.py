"""Validation: running sweeps, judging estimates and presenting the results, and the command line.

Sits on top of ``datasets``, ``fastslam`` and ``baselines`` (docs/architecture.md, "The house"). The
packages follow the data's way through the suite:

* ``sweep/``: a sweep file -> trials and tasks -> executors -> the sweep directory;
* ``rundir/``: the sweep directory (store, result tables and selectors, calibration file), which the
  sweep writes and the judge and the report read;
* ``judge/``: metrics of one run, consistency over runs, statistics (intervals, the chi-square
  band), the paper's claims (a registry), the regression gate;
* ``present/``: the report, its figures, trajectory exports;
* ``cli/``: one module per verb of ``fastslam-bench``;
* beside them: ``registry`` (estimator names -> config classes), ``runner`` (one estimator on one log),
  ``schema`` (every metric's name, dtype and failure value), ``encoding`` (how numbers are written),
  ``profiles/`` and ``reference/`` (data).
"""
