"""Running a policy on a robot: kinematics, the control loop and its watchdog, frame sources
(RealSense camera, episode replay), the serial Arduino base (and its emulator) and the ROS 1 node.
The policy comes from `fusionnav.policy`; exporting one to ONNX is `fusionnav.export`."""
