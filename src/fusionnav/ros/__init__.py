"""ROS 1 side of fusionnav: safe rospy import, image decoding, the pairing rule, the recorder.

Nothing here imports rospy at import time: `fusionnav.ros.env` brings it in on demand, so
the image decoding and pairing modules also serve the ROS-free bag importer.
"""
