<launch>
  <!-- The simulated robot pair: scenario-driven leader, camera images of its screen, odometry, truth. -->
  <arg name="scenario" default="straight"/>
  <node pkg="oisac" type="sim_pair" name="sim_pair" output="screen" required="true">
    <param name="scenario" value="$(arg scenario)"/>
  </node>
</launch>
