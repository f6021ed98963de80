"""The one schema of a run's results: every metric's name, dtype, unit, failure value and role, and the
columns of the sweep tables (``runs.parquet``, ``series.parquet``).

Who reads it: :func:`validation.judge.metrics.compute_metrics` returns exactly :data:`METRICS`' keys
(in this order; a test holds it to that); the store builds its tables from :data:`RUN_COLUMNS` and
:data:`SERIES_COLUMNS`; a failed task's row is :func:`failed_row`; the claims and the gate take the
error metrics (:data:`ERROR_METRICS`: an undefined value counts as +inf) and the direction in which a
metric gets worse from here; ``fastslam-bench metrics`` prints :data:`CLI_METRICS`.

The formulas are in :mod:`validation.judge.metrics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

NAN = math.nan


@dataclass(frozen=True)
class Metric:
    name: str
    dtype: str  # pandas dtype of the runs.parquet column
    failed: object  # the value a failed task records
    unit: str = ""
    cli: bool = False  # printed by ``fastslam-bench metrics``
    error: bool = False  # an error magnitude: undefined (NaN) counts as +inf in claims and the gate
    worse: str = ""  # "up" / "down": the direction in which the metric gets worse ("" = not ordered)
    bitwise: bool = True  # compared bit for bit between executors (the tests)
    doc: str = ""


_M = Metric
#: Scalar metrics of one run, in the order of ``compute_metrics`` and the tables.
METRICS: dict[str, Metric] = {m.name: m for m in (
    _M("ate_raw", "float64", NAN, "m", cli=True, error=True, worse="up", doc="RMSE of the position error"),
    _M("ate_aligned", "float64", NAN, "m", cli=True, error=True, worse="up",
       doc="the same after the closed-form SE(2) alignment"),
    _M("map_rmse_raw", "float64", NAN, "m", cli=True, error=True, worse="up", doc="RMSE of the landmark errors"),
    _M("map_rmse_aligned", "float64", NAN, "m", cli=True, error=True, worse="up",
       doc="the same under the trajectory's alignment"),
    _M("final_position_error", "float64", NAN, "m", cli=True, error=True, worse="up", doc="at the last epoch"),
    _M("final_heading_error", "float64", NAN, "rad", worse="up", doc="absolute, at the last epoch"),
    _M("max_position_error", "float64", NAN, "m", worse="up", doc="largest position error over the epochs"),
    _M("mean_pose_nees", "float64", NAN, cli=True, doc="mean over the defined epochs (inf if any is infinite)"),
    _M("median_pose_nees", "float64", NAN, doc="median over the defined epochs"),
    _M("mean_landmark_nees", "float64", NAN, cli=True, doc="mean over the mapped landmarks (2 dof)"),
    _M("mean_nis", "float64", NAN, cli=True, doc="mean of the estimator's own NIS values"),
    _M("nees_share_in_band", "float64", NAN, worse="down", doc="share of epochs inside the chi2(3) band"),
    _M("nees_share_below", "float64", NAN, doc="share of epochs below the band (over-cautious)"),
    _M("nees_share_above", "float64", NAN, worse="up", doc="share of epochs above the band (over-confident)"),
    _M("n_nees_undefined", "Int64", None, doc="epochs with an undefined NEES (0/0)"),
    _M("n_nees_inf", "Int64", None, doc="epochs with an infinite NEES (certain and wrong)"),
    _M("n_epochs", "int64", 0, doc="epochs reported"),
    _M("n_landmarks_est", "Int64", None, doc="landmarks in the estimated map"),
    _M("n_nis", "Int64", None, doc="finite NIS values"),
    _M("align_theta", "float64", NAN, "rad", doc="rotation of the SE(2) alignment"),
    _M("diverged", "bool", False, cli=True, doc="non-finite output or position error above the threshold"),
    _M("map_ospa", "float64", NAN, "m", cli=True, error=True, worse="up",
       doc="OSPA distance of the estimated to the observed true landmarks (c = 5 m, p = 2)"),
    _M("map_rmse_assigned", "float64", NAN, "m", error=True, worse="up",
       doc="map RMSE over the optimal assignment within the gate (5 m)"),
    _M("n_missed_landmarks", "Int64", None, cli=True, worse="up", doc="observed true landmarks left unassigned"),
    _M("n_spurious_landmarks", "Int64", None, cli=True, worse="up", doc="estimated landmarks left unassigned"),
    _M("association_error_rate", "float64", NAN, cli=True, worse="up",
       doc="share of observations associated against the truth (NaN for known association)"),
)}

CLI_METRICS = tuple(k for k, m in METRICS.items() if m.cli)
ERROR_METRICS = tuple(k for k, m in METRICS.items() if m.error)
UNITS = {k: m.unit for k, m in METRICS.items() if m.unit}

#: runs.parquet columns in order, with their pandas dtypes (extra keys of a row are appended).
RUN_COLUMNS: dict[str, str] = {
    "task_id": "string", "trial": "int64", "trial_id": "string", "regime": "string",
    "motion_scale": "float64", "sensor_scale": "float64", "inflation": "float64",
    "seed_index": "int64", "root_seed": "int64", "robot": "Int64", "source": "string", "course": "string",
    "loops": "Int64", "estimator": "string", "label": "string", "params": "string",
    "n_particles": "Int64", "weighting": "string", "status": "string", "error": "string",
    **{k: METRICS[k].dtype for k in (
        "ate_raw", "ate_aligned", "map_rmse_raw", "map_rmse_aligned", "final_position_error",
        "final_heading_error", "max_position_error", "mean_pose_nees", "median_pose_nees", "mean_landmark_nees",
        "mean_nis", "n_nees_inf", "nees_share_in_band", "nees_share_above", "nees_share_below",
        "n_nees_undefined", "n_landmarks_est", "n_nis", "align_theta", "diverged", "map_ospa",
        "map_rmse_assigned", "n_missed_landmarks", "n_spurious_landmarks", "association_error_rate")},
    "divergence_threshold": "float64", "wall_time_s": "float64", "cpu_time_s": "float64", "peak_rss_mb": "float64",
    "task_time_s": "float64",
    "n_resamples": "int64", "n_epochs": "int64", "log_sha256": "string", "estimator_seed": "string",
    "config_hash": "string", "sweep_name": "string", "sweep_hash": "string", "package_version": "string",
    "library_versions": "string", "code_version": "string",
}
assert set(METRICS) <= set(RUN_COLUMNS)

#: the metric columns compared bit for bit between executors (the run's own numbers, no timings)
BITWISE_COLUMNS = (*(k for k, m in METRICS.items() if m.bitwise), "n_resamples")

#: series.parquet: identification of the run, then one row per epoch.
SERIES_ID_COLUMNS = ("task_id", "trial", "regime", "seed_index", "estimator", "label", "config_hash")
#: position_sigma: sqrt(trace) of the estimate's 2x2 position covariance (its RMS radial error if consistent)
SERIES_COLUMNS = ("epoch", "time_s", "pose_nees", "position_error", "heading_error", "position_sigma")


def failed_metrics() -> dict:
    """Every metric at its failure value."""
    return {k: m.failed for k, m in METRICS.items()}


def failed_row(base: dict, error: str, **extra) -> dict:
    """The table row of a task that failed (``error`` says why): the task's identification ``base``,
    every metric at its failure value, no time, no log digest (unless ``extra`` gives them)."""
    return {**base, **failed_metrics(), "status": "failed", "error": error, "wall_time_s": NAN,
            "n_resamples": 0, "task_time_s": 0.0, "log_sha256": None, **extra}
