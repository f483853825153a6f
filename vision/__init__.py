"""Seeing the robot: marker layout, calibration, tracker, camera sources."""
