<!-- The control node: a trained policy on color + aligned depth, geometry_msgs/Twist on cmd_vel.
     roslaunch fusionnav node.launch run:=/path/to/run_or_model.onnx rate:=10 cmd_vel:=/base/cmd_vel
     Every setting left empty here takes fusionnav's default ('fusionnav ros node -h' lists them). -->
<launch>
  <arg name="run" doc="run directory (torch) or exported .onnx file (ONNX Runtime)"/>
  <arg name="node_name" default="fusionnav_node"/>
  <arg name="cmd_vel" default="/cmd_vel" doc="where the Twist goes (a remapping of /cmd_vel)"/>
  <arg name="rate" default="" doc="control rate, Hz"/>
  <arg name="linear_velocity" default="" doc="fixed forward speed, m/s"/>
  <arg name="max_angular_velocity" default="" doc="angular velocity bound, rad/s"/>
  <arg name="frame_timeout" default="" doc="frames older than this stop the base, s"/>
  <arg name="wheel_radius" default="" doc="m"/>
  <arg name="half_track" default="" doc="m"/>
  <arg name="modality" default="" doc="fused, color or depth (zero an input); empty: the run's own"/>
  <arg name="onnx_providers" default="" doc="ONNX Runtime providers, comma-separated"/>
  <arg name="color_topic" default="" doc="sensor_msgs/Image rgb8 or bgr8"/>
  <arg name="depth_topic" default="" doc="sensor_msgs/Image 16UC1 mm or 32FC1 m, aligned to color"/>
  <arg name="cmd_vel_stamped" default="false" doc="publish TwistStamped instead of Twist"/>
  <arg name="wheel_velocities_topic" default="" doc="std_msgs/Float32MultiArray [left, right] rad/s; empty: none"/>

  <node pkg="fusionnav" type="fusionnav_node" name="$(arg node_name)" args="$(arg run)" output="screen" required="true">
    <remap from="/cmd_vel" to="$(arg cmd_vel)"/>
    <param name="cmd_vel_stamped" value="$(arg cmd_vel_stamped)"/>
    <param name="rate" value="$(arg rate)" type="double" if="$(eval rate != '')"/>
    <param name="linear_velocity" value="$(arg linear_velocity)" type="double" if="$(eval linear_velocity != '')"/>
    <param name="max_angular_velocity" value="$(arg max_angular_velocity)" type="double" if="$(eval max_angular_velocity != '')"/>
    <param name="frame_timeout" value="$(arg frame_timeout)" type="double" if="$(eval frame_timeout != '')"/>
    <param name="wheel_radius" value="$(arg wheel_radius)" type="double" if="$(eval wheel_radius != '')"/>
    <param name="half_track" value="$(arg half_track)" type="double" if="$(eval half_track != '')"/>
    <param name="modality" value="$(arg modality)" if="$(eval modality != '')"/>
    <param name="onnx_providers" value="$(arg onnx_providers)" if="$(eval onnx_providers != '')"/>
    <param name="color_topic" value="$(arg color_topic)" if="$(eval color_topic != '')"/>
    <param name="depth_topic" value="$(arg depth_topic)" if="$(eval depth_topic != '')"/>
    <param name="wheel_velocities_topic" value="$(arg wheel_velocities_topic)" if="$(eval wheel_velocities_topic != '')"/>
  </node>
</launch>
