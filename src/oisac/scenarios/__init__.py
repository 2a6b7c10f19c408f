"""Scenario files shipped with oisac (TOML, see :mod:`oisac.sim.scenario`)."""
