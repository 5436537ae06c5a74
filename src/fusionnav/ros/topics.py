"""Which topics fusionnav reads and the message types each may carry (realsense-ros defaults, ROS 1 and ROS 2)."""

from __future__ import annotations

from dataclasses import dataclass

from fusionnav.errors import UserError

DEFAULT_COLOR_TOPIC = "/camera/color/image_raw"
DEFAULT_DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
DEFAULT_COMMAND_TOPIC = "/cmd_vel"
# realsense2_camera's ROS 2 launch puts its node at /camera/camera
ROS2_COLOR_TOPIC = "/camera/camera/color/image_raw"
ROS2_DEPTH_TOPIC = "/camera/camera/aligned_depth_to_color/image_raw"

# role -> accepted types, in ROS 1 spelling ("pkg/Type"); rosbags' "pkg/msg/Type" is normalized
ACCEPTED_TYPES = {
    "color": ("sensor_msgs/Image", "sensor_msgs/CompressedImage"),
    "depth": ("sensor_msgs/Image",),
    "command": ("geometry_msgs/Twist", "geometry_msgs/TwistStamped"),
    "camera_info": ("sensor_msgs/CameraInfo",),
}
OPTION_FOR_ROLE = {
    "color": "--color-topic",
    "depth": "--depth-topic",
    "command": "--cmd-vel-topic",
    "camera_info": "--camera-info-topic",
}


@dataclass
class CameraTopics:
    """The three topics a frame is made of, plus camera_info for intrinsics ('' = none)."""

    color: str = DEFAULT_COLOR_TOPIC
    depth: str = DEFAULT_DEPTH_TOPIC
    command: str = DEFAULT_COMMAND_TOPIC
    camera_info: str | None = None  # None: the color topic's sibling, /camera/color/camera_info

    def __post_init__(self) -> None:
        if self.camera_info is None:
            self.camera_info = camera_info_topic_for(self.color)

    def by_role(self) -> dict[str, str]:
        """role -> topic, without camera_info when it is switched off."""
        roles = {"color": self.color, "depth": self.depth, "command": self.command, "camera_info": self.camera_info}
        return {role: topic for role, topic in roles.items() if topic}


def camera_info_topic_for(color_topic: str) -> str:
    """/camera/color/image_raw[/compressed] -> /camera/color/camera_info."""
    base = color_topic.removesuffix("/compressed").rstrip("/")
    return base.rsplit("/", 1)[0] + "/camera_info"


def ros1_type_name(msgtype: str) -> str:
    """'sensor_msgs/msg/Image' (ROS 2, rosbags) -> 'sensor_msgs/Image'."""
    return msgtype.replace("/msg/", "/")


def check_topic_type(role: str, topic: str, msgtype: str) -> str:
    """Return the type in ROS 1 spelling, or raise UserError if `role` cannot use it."""
    name = ros1_type_name(msgtype)
    if name not in ACCEPTED_TYPES[role]:
        raise UserError(
            f"topic {topic} carries {name}, but the {role.replace('_', ' ')} topic takes "
            f"{' or '.join(ACCEPTED_TYPES[role])}; pass {OPTION_FOR_ROLE[role]} to pick another topic"
        )
    return name
