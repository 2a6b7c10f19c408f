"""Simulation: the camera model and its backgrounds."""
