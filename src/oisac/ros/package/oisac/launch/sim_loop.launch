<launch>
  <!-- The whole loop in simulation: simulated pair + leader screen + follower, over ROS topics. -->
  <arg name="scenario" default="straight"/>
  <arg name="follower" default="oisac"/>
  <arg name="s_bar" default="[0.75, 0.0, 0.0]"/>
  <!-- sim_time:=true: the simulated pair is the clock (/clock) and every node runs on it;
       speed:=2 runs the loop at twice real time -->
  <arg name="sim_time" default="false"/>
  <arg name="speed" default="1.0"/>
  <arg name="layout" default=""/>  <!-- one screen layout file for every robot; empty: built-in -->
  <arg name="wait_for_nodes" default="60"/>  <!-- wall s the scenario holds for the nodes to connect -->
  <param name="/use_sim_time" value="$(arg sim_time)"/>
  <include file="$(find oisac)/launch/sim_pair.launch">
    <arg name="scenario" value="$(arg scenario)"/>
    <arg name="sim_clock" value="$(arg sim_time)"/>
    <arg name="speed" value="$(arg speed)"/>
    <arg name="layout" value="$(arg layout)"/>
    <arg name="wait_for_nodes" value="$(arg wait_for_nodes)"/>
  </include>
  <include file="$(find oisac)/launch/leader.launch">
    <arg name="velocity_topic" value="leader/cmd_vel"/>
    <arg name="show" value="false"/>
    <arg name="layout" value="$(arg layout)"/>
    <arg name="plan_topic" value="leader/plan"/>  <!-- sim_pair's planner, with a plan_horizon -->
  </include>
  <include file="$(find oisac)/launch/follower.launch">
    <arg name="follower" value="$(arg follower)"/>
    <arg name="s_bar" value="$(arg s_bar)"/>
    <arg name="layout" value="$(arg layout)"/>
  </include>
</launch>
