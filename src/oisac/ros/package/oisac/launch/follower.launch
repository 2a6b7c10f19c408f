<launch>
  <!-- The follower: Kinect/openni camera in, Turtlebot2 base velocity out. -->
  <arg name="follower" default="oisac"/>          <!-- oisac | ekf -->
  <arg name="mode" default="default"/>
  <arg name="image_topic" default="camera/rgb/image_raw"/>
  <arg name="camera_info_topic" default="camera/rgb/camera_info"/>
  <arg name="cmd_topic" default="mobile_base/commands/velocity"/>
  <arg name="s_bar" default="[0.75, 0.0, 0.0]"/>
  <arg name="key_file" default=""/>            <!-- shared link key; empty: $OISAC_KEY or none -->
  <arg name="key_clock" default="wall"/>        <!-- wall | ros (bag playback with /clock) -->
  <arg name="layout" default=""/>              <!-- screen layout file (oisac layout); empty: built-in -->
  <arg name="column_design" default="predecessor"/>  <!-- predecessor | leader (publish ~relay) -->
  <!-- s of the follower's own speed added to the distance of s_bar (a column's spacing); 0: none -->
  <arg name="time_gap" default="0.0"/>
  <!-- s the follower turns in place towards the robot ahead once it has lost it; 0: it stands -->
  <arg name="search_time" default="0.0"/>
  <!-- meter the camera's exposure on the screen: the driver's exposure in, ~exposure_request out -->
  <arg name="exposure_control" default="false"/>
  <arg name="camera_exposure_topic" default="camera/rgb/exposure"/>
  <node pkg="oisac" type="follower_node" name="follower" output="screen">
    <param name="follower" value="$(arg follower)"/>
    <param name="mode" value="$(arg mode)"/>
    <param name="image_topic" value="$(arg image_topic)"/>
    <param name="camera_info_topic" value="$(arg camera_info_topic)"/>
    <param name="cmd_topic" value="$(arg cmd_topic)"/>
    <rosparam param="s_bar" subst_value="true">$(arg s_bar)</rosparam>
    <param name="key_file" value="$(arg key_file)"/>
    <param name="key_clock" value="$(arg key_clock)"/>
    <param name="layout" value="$(arg layout)"/>
    <param name="column_design" value="$(arg column_design)"/>
    <param name="time_gap" value="$(arg time_gap)"/>
    <param name="search_time" value="$(arg search_time)"/>
    <param name="exposure_control" value="$(arg exposure_control)"/>
    <param name="camera_exposure_topic" value="$(arg camera_exposure_topic)"/>
  </node>
</launch>
