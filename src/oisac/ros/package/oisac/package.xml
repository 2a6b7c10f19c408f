<?xml version="1.0"?>
<package format="2">
  <name>oisac</name>
  <version>0.1.0</version>
  <description>Optical ISAC for cooperative mobile robots: leader screen, follower and simulated pair nodes (the Python package oisac, installed with pip).</description>
  <maintainer email="dev@oisac.invalid">oisac developers</maintainer>
  <license>MIT</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
</package>
