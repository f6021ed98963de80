"""The configuration fields FastSLAM 1.0 and 2.0 share (:class:`FastSLAMConfig`), validated once by
:func:`fastslam.core.check_common`."""

from __future__ import annotations

from dataclasses import dataclass, field

from .core import check_common


@dataclass(frozen=True)
class FastSLAMConfig:
    """``association``: "known" (the log's landmark ids) or "ml" (per-particle maximum likelihood with
    ``gate_probability``, the new-landmark threshold ``new_landmark_probability`` and the existence
    penalty ``existence_miss``, :mod:`fastslam.association`; left out of the recorded configuration
    when "known"). ``outliers``: "header" (the default) models the log's share of gross observations
    (header ``outlier_share``) as clutter, :mod:`fastslam.core`; "none" ignores it (every observation
    from the Gaussian sensor model; recorded only then). ``coalescence``: "header" (the default) puts back
the path uncertainty lost to resampling into the landmarks anchored before the particles' most recent
common ancestor when the log's header says ``coalescence = "odometry"``, :mod:`fastslam.core`; "none"
ignores it (recorded only then). ``backend``: how the per-particle kernels
    run, not recorded."""

    n_particles: int = 100
    resample_threshold: float = 0.75
    resampler: str = "systematic"
    association: str = "known"
    gate_probability: float = field(default=0.999, metadata={"association": True})
    new_landmark_probability: float = field(default=0.9999, metadata={"association": True})
    existence_miss: float | str = field(default=1.0, metadata={"association": True})
    outliers: str = field(default="header", metadata={"recorded": "unless-default"})
    coalescence: str = field(default="header", metadata={"recorded": "unless-default"})
    backend: str = field(default="numba", metadata={"recorded": False})

    def __post_init__(self):
        check_common(self)
