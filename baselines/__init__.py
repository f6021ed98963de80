"""Baseline estimators: EKF-SLAM (filterpy), GTSAM full smoothing and iSAM2. Imports ``datasets`` only."""

from .ekf_slam import EKFSLAM
from .smoother import ISAM2Smoother, Smoother

__all__ = ["EKFSLAM", "ISAM2Smoother", "Smoother"]
