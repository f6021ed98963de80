"""FastSLAM 1.0 and 2.0, vectorised over particles (see fastslam.core for the particle layout)."""

from .fastslam1 import FastSLAM1
from .fastslam2 import FastSLAM2
from .resampling import RESAMPLERS, effective_sample_size, get_resampler

__all__ = ["RESAMPLERS", "FastSLAM1", "FastSLAM2", "effective_sample_size", "get_resampler"]
