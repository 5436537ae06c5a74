"""All of fusionnav's ROS code: the teleoperation recorder (`recorder`), the control node (`node`),
bag import (`bags`, with no ROS install), image decoding (`images`), the frame/command pairing rule
(`pairing`), topic names and types (`topics`) and the safe rospy import (`env`).

Nothing here imports rospy at import time: `fusionnav.ros.env` brings it in on demand, so
the image decoding and pairing modules also serve the ROS-free bag importer. This package sits
on top of `data` (episodes) and `robot` (the control loop); neither imports it.
"""
