<!-- The appl parameter node next to the Jackal's move_base:
     roslaunch appl_ros appl_params.launch policy:=/path/to/applr.pt -->
<launch>
  <arg name="policy"/>
  <arg name="period" default="1.0"/>
  <arg name="stale_timeout" default="0.5"/>
  <arg name="extra_args" default=""/>  <!-- e.g. "--space appl8 --max-step 0.2" -->
  <arg name="log" default="$(env HOME)/.ros/appl_params.csv"/>
  <node pkg="appl_ros" type="appl_params" name="appl_params" output="screen" required="false"
        args="--policy $(arg policy) --period $(arg period) --stale-timeout $(arg stale_timeout) --log $(arg log) $(arg extra_args)">
    <!-- the Jackal's topic names; remap here for another robot -->
    <remap from="/front/scan" to="/front/scan"/>
    <remap from="/odometry/filtered" to="/odometry/filtered"/>
    <remap from="/move_base/NavfnROS/plan" to="/move_base/NavfnROS/plan"/>
    <remap from="/move_base/current_goal" to="/move_base/current_goal"/>
  </node>
</launch>
