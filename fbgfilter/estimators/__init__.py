"""Estimators that invert the measurement model: per frame (snapshot) and over time
(Kalman filters via filterpy, factor graphs via gtsam)."""
