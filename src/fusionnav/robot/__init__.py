"""Running a policy on a robot: kinematics, the control loop and its watchdog, frame sources
(RealSense camera, episode replay), the serial Arduino base (and its emulator); the ROS 1 node that
runs the same loop is `fusionnav.ros.node`.
The policy comes from `fusionnav.policy`; exporting one to ONNX is `fusionnav.export`."""
