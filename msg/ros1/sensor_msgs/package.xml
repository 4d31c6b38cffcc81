<?xml version="1.0"?>
<!-- Only the message definitions ds4d's ROS 1 backend uses (field lists as in ROS 1 Noetic's sensor_msgs). -->
<package format="2">
  <name>sensor_msgs</name>
  <version>0.0.0</version>
  <description>Subset of sensor_msgs for ds4d's TCPROS backend.</description>
  <maintainer email="ds4d@localhost">ds4d</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
</package>
