"""Validation: metrics, consistency, sweeps, result store, report, gate and the command line.

Sits on top of ``datasets``, ``fastslam`` and ``baselines`` (see shared/DESIGN.md section 1).
"""
