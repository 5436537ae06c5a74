"""Import ROS 1's Python packages (rospy, message types) into our interpreter, safely.

Debian ships ROS 1 (Noetic-era ros_comm) for /usr/bin/python3 in /usr/lib/python3/dist-packages.
Our virtual environment has its own NumPy (2.x) and friends, so that directory is appended to
the *end* of `sys.path`, and only when a ROS module is asked for: everything the environment
already holds wins, and ROS only fills in what is missing (rospy, genpy, the message packages).
Where rospy is already importable (a sourced `/opt/ros/*/setup.bash`), nothing is changed.

    rospy = import_ros("rospy")
    Image = message_class("sensor_msgs/Image")
    require_master()                       # one clear line if no roscore is reachable
    types = resolve_topic_types(topics)    # role -> type, refusing a topic of the wrong type
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

from fusionnav.errors import UserError
from fusionnav.ros.topics import ACCEPTED_TYPES, CameraTopics, check_topic_type

DEBIAN_ROS_PYTHON = Path("/usr/lib/python3/dist-packages")

# Debian packages that provide everything fusionnav's ROS commands import.
ROS_APT_PACKAGES = (
    "python3-rospy",
    "python3-sensor-msgs",
    "python3-geometry-msgs",
    "python3-std-msgs",
    "python3-std-srvs",
    "python3-rosmaster",
    "python3-roslaunch",
    "rosout",
)


def ensure_ros_on_path() -> None:
    """Make rospy importable: append Debian's dist-packages after our own packages if needed."""
    if importlib.util.find_spec("rospy") is not None:
        return
    entry = str(DEBIAN_ROS_PYTHON)
    if DEBIAN_ROS_PYTHON.is_dir() and entry not in sys.path:
        sys.path.append(entry)  # last: the environment's numpy, yaml, ... keep precedence


def import_ros(module_name: str) -> ModuleType:
    """Import a ROS 1 Python module (`rospy`, `sensor_msgs.msg`, `rosgraph`, ...)."""
    ensure_ros_on_path()
    try:
        return importlib.import_module(module_name)
    except ImportError as err:
        raise UserError(
            f"cannot import ROS 1's {module_name} ({err}); install ROS 1's Python packages with "
            f"'apt-get install {' '.join(ROS_APT_PACKAGES)}' or source your ROS setup.bash"
        ) from None


def master_uri() -> str:
    """The ROS master this process talks to (ROS_MASTER_URI, else ROS's default)."""
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311")


def require_master() -> None:
    """Raise UserError unless a ROS master answers at ROS_MASTER_URI."""
    rosgraph = import_ros("rosgraph")
    if not rosgraph.is_master_online(master_uri=master_uri()):
        raise UserError(
            f"no ROS master answers at {master_uri()}; start 'roscore' or set ROS_MASTER_URI "
            "(and ROS_IP) to the robot's master"
        )


def message_class(type_name: str) -> type:
    """The rospy class of a message type: 'sensor_msgs/Image' -> sensor_msgs.msg.Image."""
    package, name = type_name.split("/")
    return getattr(import_ros(f"{package}.msg"), name)


def resolve_topic_types(topics: CameraTopics) -> dict[str, str]:
    """role -> message type to subscribe with: what the master says is published, else the role's usual type.

    Raises UserError for a topic published with a type its role cannot use.
    """
    published = dict(import_ros("rospy").get_published_topics())
    types = {}
    for role, topic in topics.by_role().items():
        if topic in published:
            types[role] = check_topic_type(role, topic, published[topic])
        elif role == "color" and topic.endswith("/compressed"):
            types[role] = "sensor_msgs/CompressedImage"
        else:
            types[role] = ACCEPTED_TYPES[role][0]
    return types
