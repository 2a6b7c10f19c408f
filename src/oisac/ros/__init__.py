"""ROS 1 nodes (rospy): the leader's screen, the follower, and a simulated robot pair.

The only part of oisac that imports rospy; it comes from Debian's ROS packages
(``python3-rospy`` and the message packages), not from PyPI.
"""
