<?xml version="1.0"?>
<!-- Only the message definitions ds4d's SimulatorNode uses (field lists as in ROS 1 Noetic's tf2_msgs). -->
<package format="2">
  <name>tf2_msgs</name>
  <version>0.0.0</version>
  <description>Subset of tf2_msgs for ds4d's TCPROS SimulatorNode.</description>
  <maintainer email="ds4d@localhost">ds4d</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>geometry_msgs</depend>
</package>
