"""Experiments: the link tables."""
