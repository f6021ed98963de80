"""Baseline estimators: EKF-SLAM (filterpy), GTSAM full smoothing and iSAM2. Imports ``datasets`` only."""

from .ekf_slam import EKFSLAM

__all__ = ["EKFSLAM"]
