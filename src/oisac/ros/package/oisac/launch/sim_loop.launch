<launch>
  <!-- The whole loop in simulation: simulated pair + leader screen + follower, over ROS topics. -->
  <arg name="scenario" default="straight"/>
  <arg name="follower" default="oisac"/>
  <arg name="s_bar" default="[0.75, 0.0, 0.0]"/>
  <include file="$(find oisac)/launch/sim_pair.launch">
    <arg name="scenario" value="$(arg scenario)"/>
  </include>
  <include file="$(find oisac)/launch/leader.launch">
    <arg name="velocity_topic" value="leader/cmd_vel"/>
    <arg name="show" value="false"/>
  </include>
  <include file="$(find oisac)/launch/follower.launch">
    <arg name="follower" value="$(arg follower)"/>
    <arg name="s_bar" value="$(arg s_bar)"/>
  </include>
</launch>
