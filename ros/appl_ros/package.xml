<?xml version="1.0"?>
<package format="2">
  <name>appl_ros</name>
  <version>0.1.0</version>
  <description>Adaptive Planner Parameter Learning on a robot: a node that sets move_base's parameters live from a
    learned policy (appl ros run). A thin wrapper: the node itself is the appl Python package, which must be
    importable by the ROS Python (pip install appl into it, or a venv with --system-site-packages).</description>
  <maintainer email="appl@example.org">appl</maintainer>
  <license>MIT</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>dynamic_reconfigure</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>move_base</exec_depend>
</package>
