<?xml version="1.0"?>
<package format="2">
  <name>fusionnav</name>
  <version>0.1.0</version>
  <description>
    fusionnav's ROS 1 nodes: the control node (a trained policy on color + aligned depth, Twist out)
    and the teleoperation recorder (episodes for training). The nodes are the `fusionnav` command,
    which must be on the PATH that roslaunch sees (pip install fusionnav into the active environment).
  </description>
  <maintainer email="fusionnav@users.noreply.github.com">fusionnav</maintainer>
  <license>MIT</license>

  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
</package>
