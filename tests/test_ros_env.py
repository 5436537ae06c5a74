"""rospy from Debian's packages, imported into our environment without shadowing its NumPy.

Each check runs in a fresh interpreter, so this test process never sees Debian's packages."""

from __future__ import annotations

import subprocess
import sys

import pytest

from fusionnav.ros.env import DEBIAN_ROS_PYTHON


def run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


@pytest.mark.skipif(not (DEBIAN_ROS_PYTHON / "rospy").is_dir(), reason="needs Debian's python3-rospy")
def test_rospy_comes_from_debian_and_numpy_stays_ours():
    result = run_python(
        "import sys, numpy\n"
        "from fusionnav.ros.env import import_ros, message_class\n"
        "rospy = import_ros('rospy')\n"
        "image = message_class('sensor_msgs/Image')\n"
        "import numpy as again\n"
        "print(rospy.__file__, numpy.__version__, again is numpy, sys.path[-1], image._type)\n"
    )
    assert result.returncode == 0, result.stderr
    rospy_file, numpy_version, same_numpy, last_path, image_type = result.stdout.split()
    assert rospy_file.startswith(str(DEBIAN_ROS_PYTHON))
    assert numpy_version == __import__("numpy").__version__ and same_numpy == "True"
    assert last_path == str(DEBIAN_ROS_PYTHON)
    assert image_type == "sensor_msgs/Image"


def test_a_missing_ros_module_is_one_clear_error_naming_the_packages():
    result = run_python(
        "from fusionnav.ros.env import import_ros\n"
        "try:\n"
        "    import_ros('no_such_ros_msgs.msg')\n"
        "except Exception as err:\n"
        "    print(type(err).__name__, err)\n"
    )
    assert result.stdout.startswith("UserError cannot import ROS 1's no_such_ros_msgs.msg")
    assert "apt-get install python3-rospy python3-sensor-msgs" in result.stdout
