"""Validation: running sweeps, judging estimates and presenting the results, and the command line.

Sits on top of ``datasets``, ``fastslam`` and ``baselines`` (docs/architecture.md, "The house"). The
packages follow the data's way through the suite:

* ``sweep/``: a sweep file -> trials and tasks -> executors -> the store (one directory per sweep);
* ``judge/``: metrics of one run, consistency over runs, statistics (intervals, the chi-square
  band), the paper's claims (a registry), the regression gate;
* ``present/``: the report, its figures, trajectory exports;
* ``cli/``: one module per verb of ``fastslam-bench``;
* beside them: ``registry`` (estimator names -> config classes), ``runner`` (one estimator on one log),
  ``schema`` (every metric's name, dtype and failure value), ``results`` (loading a sweep directory and
  selecting runs), ``encoding`` (how numbers are written), ``profiles/`` and ``reference/`` (data).
"""
