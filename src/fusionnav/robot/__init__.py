"""Running a policy on a robot: kinematics, the control loop and its watchdog, frame sources
(RealSense camera, episode replay), the serial Arduino base (and its emulator), the ROS 1 node,
and ONNX export with an ONNX Runtime policy."""
