"""Follower control: the formation law, velocity smoother, plausibility gate and visibility checks."""
