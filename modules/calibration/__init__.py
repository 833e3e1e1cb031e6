"""Calibration of a module: point cloud -> Algorithm 1 -> feed-forward model (eq. 9-10)."""
