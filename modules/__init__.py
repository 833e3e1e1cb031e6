"""Module level: one bellows tilt module (geometry, physics, twin, calibration, control)."""
