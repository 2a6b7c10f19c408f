<launch>
  <!-- A column in simulation: a leader and robots-1 followers, each seeing only the robot ahead.
       The simulated world (sim_pair with ~followers) moves every robot and renders each
       follower's camera on the screen of the robot ahead. The leader's screen shows its
       velocity; follower i, in namespace robot<i>, runs its follower node and a screen node of
       its own showing its command to robot<i+1>, and with column_design:=leader (the default)
       also relaying the column leader's speed (oisac.control.column) and passing a planned stop
       on (oisac.control.preview; a scenario with plan_horizon). robots: 3 to 6. -->
  <arg name="robots" default="3"/>
  <arg name="scenario" default="straight"/>
  <arg name="follower" default="oisac"/>
  <arg name="s_bar" default="[0.75, 0.0, 0.0]"/>
  <arg name="sim_time" default="false"/>
  <arg name="speed" default="1.0"/>
  <arg name="layout" default=""/>  <!-- one screen layout file for every robot; empty: built-in -->
  <!-- wall seconds the scenario holds at its start for the other nodes to connect; 0: none -->
  <arg name="wait_for_nodes" default="60"/>
  <arg name="column_design" default="leader"/>  <!-- leader | predecessor -->
  <!-- every follower's time gap, s (oisac.control.column.TIME_GAP); 0: a constant distance -->
  <arg name="time_gap" default="0.4"/>
  <!-- s a follower that lost the robot ahead turns towards it (oisac.control.column.SEARCH_TIME) -->
  <arg name="search_time" default="3.0"/>
  <arg name="relay" value="$(eval 'follower/relay' if arg('column_design') == 'leader' else '')"/>
  <arg name="plan" value="$(eval 'follower/plan' if arg('column_design') == 'leader' else '')"/>
  <param name="/use_sim_time" value="$(arg sim_time)"/>
  <node pkg="oisac" type="sim_pair" name="sim_pair" output="screen" required="true">
    <param name="scenario" value="$(arg scenario)"/>
    <param name="followers" value="$(eval arg('robots') - 1)"/>
    <param name="sim_clock" value="$(arg sim_time)"/>
    <param name="speed" value="$(arg speed)"/>
    <param name="stop_at_end" value="true"/>
    <param name="layout" value="$(arg layout)"/>
    <param name="wait_for_nodes" value="$(arg wait_for_nodes)"/>
    <param name="time_gap" value="$(arg time_gap)"/>
  </node>
  <include file="$(find oisac)/launch/leader.launch">
    <arg name="velocity_topic" value="leader/cmd_vel"/>
    <arg name="show" value="false"/>
    <arg name="layout" value="$(arg layout)"/>
    <arg name="plan_topic" value="leader/plan"/>  <!-- sim_pair's planner, with a plan_horizon -->
  </include>
  <group ns="robot1" if="$(eval arg('robots') &gt; 1)">
    <include file="$(find oisac)/launch/follower.launch">
      <arg name="follower" value="$(arg follower)"/>
      <arg name="s_bar" value="$(arg s_bar)"/>
      <arg name="layout" value="$(arg layout)"/>
      <arg name="column_design" value="$(arg column_design)"/>
      <arg name="time_gap" value="$(arg time_gap)"/>
      <arg name="search_time" value="$(arg search_time)"/>
    </include>
    <include file="$(find oisac)/launch/leader.launch">
      <arg name="velocity_topic" value="mobile_base/commands/velocity"/>
      <arg name="show" value="false"/>
      <arg name="layout" value="$(arg layout)"/>
      <arg name="relay_topic" value="$(arg relay)"/>
      <arg name="plan_topic" value="$(arg plan)"/>
    </include>
  </group>
  <group ns="robot2" if="$(eval arg('robots') &gt; 2)">
    <include file="$(find oisac)/launch/follower.launch">
      <arg name="follower" value="$(arg follower)"/>
      <arg name="s_bar" value="$(arg s_bar)"/>
      <arg name="layout" value="$(arg layout)"/>
      <arg name="column_design" value="$(arg column_design)"/>
      <arg name="time_gap" value="$(arg time_gap)"/>
      <arg name="search_time" value="$(arg search_time)"/>
    </include>
    <include file="$(find oisac)/launch/leader.launch">
      <arg name="velocity_topic" value="mobile_base/commands/velocity"/>
      <arg name="show" value="false"/>
      <arg name="layout" value="$(arg layout)"/>
      <arg name="relay_topic" value="$(arg relay)"/>
      <arg name="plan_topic" value="$(arg plan)"/>
    </include>
  </group>
  <group ns="robot3" if="$(eval arg('robots') &gt; 3)">
    <include file="$(find oisac)/launch/follower.launch">
      <arg name="follower" value="$(arg follower)"/>
      <arg name="s_bar" value="$(arg s_bar)"/>
      <arg name="layout" value="$(arg layout)"/>
      <arg name="column_design" value="$(arg column_design)"/>
      <arg name="time_gap" value="$(arg time_gap)"/>
      <arg name="search_time" value="$(arg search_time)"/>
    </include>
    <include file="$(find oisac)/launch/leader.launch">
      <arg name="velocity_topic" value="mobile_base/commands/velocity"/>
      <arg name="show" value="false"/>
      <arg name="layout" value="$(arg layout)"/>
      <arg name="relay_topic" value="$(arg relay)"/>
      <arg name="plan_topic" value="$(arg plan)"/>
    </include>
  </group>
  <group ns="robot4" if="$(eval arg('robots') &gt; 4)">
    <include file="$(find oisac)/launch/follower.launch">
      <arg name="follower" value="$(arg follower)"/>
      <arg name="s_bar" value="$(arg s_bar)"/>
      <arg name="layout" value="$(arg layout)"/>
      <arg name="column_design" value="$(arg column_design)"/>
      <arg name="time_gap" value="$(arg time_gap)"/>
      <arg name="search_time" value="$(arg search_time)"/>
    </include>
    <include file="$(find oisac)/launch/leader.launch">
      <arg name="velocity_topic" value="mobile_base/commands/velocity"/>
      <arg name="show" value="false"/>
      <arg name="layout" value="$(arg layout)"/>
      <arg name="relay_topic" value="$(arg relay)"/>
      <arg name="plan_topic" value="$(arg plan)"/>
    </include>
  </group>
  <group ns="robot5" if="$(eval arg('robots') &gt; 5)">
    <include file="$(find oisac)/launch/follower.launch">
      <arg name="follower" value="$(arg follower)"/>
      <arg name="s_bar" value="$(arg s_bar)"/>
      <arg name="layout" value="$(arg layout)"/>
      <arg name="column_design" value="$(arg column_design)"/>
      <arg name="time_gap" value="$(arg time_gap)"/>
      <arg name="search_time" value="$(arg search_time)"/>
    </include>
  </group>
</launch>
