<launch>
  <!-- The leader's screen: shows the leader's velocity full-screen. -->
  <arg name="velocity_topic" default="cmd_vel"/>
  <arg name="velocity_type" default="twist"/>   <!-- twist | odometry -->
  <arg name="mode" default="default"/>           <!-- default | paper -->
  <arg name="show" default="true"/>
  <arg name="key_file" default=""/>            <!-- shared link key; empty: $OISAC_KEY or none -->
  <arg name="key_clock" default="wall"/>        <!-- wall | ros (bag playback with /clock) -->
  <arg name="layout" default=""/>              <!-- screen layout file (oisac layout); empty: built-in -->
  <arg name="relay_topic" default=""/>         <!-- a follower's screen in a column: follower/relay -->
  <arg name="plan_topic" default=""/>          <!-- the planner's next speed change, [v, lead s]; empty: none -->
  <node pkg="oisac" type="leader_screen" name="leader_screen" output="screen">
    <param name="velocity_topic" value="$(arg velocity_topic)"/>
    <param name="velocity_type" value="$(arg velocity_type)"/>
    <param name="queue_size" value="1"/>
    <param name="mode" value="$(arg mode)"/>
    <param name="show" value="$(arg show)"/>
    <param name="key_file" value="$(arg key_file)"/>
    <param name="key_clock" value="$(arg key_clock)"/>
    <param name="layout" value="$(arg layout)"/>
    <param name="relay_topic" value="$(arg relay_topic)"/>
    <param name="plan_topic" value="$(arg plan_topic)"/>
  </node>
</launch>
