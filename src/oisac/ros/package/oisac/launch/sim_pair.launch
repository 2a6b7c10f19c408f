<launch>
  <!-- The simulated robot pair: scenario-driven leader, camera images of its screen, odometry, truth. -->
  <arg name="scenario" default="straight"/>
  <arg name="sim_clock" default="false"/>
  <arg name="speed" default="1.0"/>
  <arg name="layout" default=""/>
  <!-- wall seconds the scenario holds at its start for the other nodes to connect; 0: none -->
  <arg name="wait_for_nodes" default="60"/>
  <node pkg="oisac" type="sim_pair" name="sim_pair" output="screen" required="true">
    <param name="scenario" value="$(arg scenario)"/>
    <param name="sim_clock" value="$(arg sim_clock)"/>
    <param name="speed" value="$(arg speed)"/>
    <param name="stop_at_end" value="true"/>
    <param name="layout" value="$(arg layout)"/>
    <param name="wait_for_nodes" value="$(arg wait_for_nodes)"/>
  </node>
</launch>
