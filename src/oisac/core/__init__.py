"""The small core every layer uses: validators, angle wrapping and unicycle kinematics.

It imports nothing from oisac but :mod:`oisac.errors`, so that a robot's follower loads neither
the simulator nor plotting.
"""
