"""Test helpers for ROS 2: the ROS 2 venv's python, an environment that keeps Fast DDS on loopback
in a domain of its own, and two helper processes that run in that venv.

Run as a script with the ROS 2 venv's python, this file is
- `publish --rate HZ`: a camera + teleop (color, depth, camera_info, /cmd_vel; frame i as in
  ros_helpers), with control lines on stdin: `ping`, `start` / `stop` (the recorder's services),
  `camera off` (frames stop, commands go on), `quit`; each answers one line on stdout;
- `listen TOPIC OUT [stamped]`: every Twist (or TwistStamped) on TOPIC as `twist TIME ANGULAR LINEAR`
  and every /rosout line as `rosout LEVEL TEXT`, until SIGTERM.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from ros_helpers import CLI, command_for, stop_process, synthetic_frame, wait_for

REPO = Path(__file__).resolve().parents[1]
ROS2_PYTHON = REPO / ".venv-ros2" / "bin" / "python"


def ros2_missing() -> str | None:
    """Why ROS 2 tests cannot run here, or None."""
    if not ROS2_PYTHON.exists():
        return "no .venv-ros2 (.ci/run makes it: see README, 'ROS 2')"
    probe = subprocess.run([str(ROS2_PYTHON), "-c", "import rclpy"], capture_output=True, timeout=60)
    return None if probe.returncode == 0 else ".venv-ros2 cannot import rclpy"


def ros2_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
        PYTHONPATH=str(REPO / "src"),
    )
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range above does its job
    return env


def ros2_cli(*args: str) -> list[str]:
    """`fusionnav ARGS` in the ROS 2 venv, with only the data and ros commands loaded."""
    return [str(ROS2_PYTHON), *CLI[1:], *args]


class Helper:
    """This script in its own process under the ROS 2 venv, with its stdin control channel."""

    def __init__(self, env: dict, log_path: Path, *args: str):
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen(
            [str(ROS2_PYTHON), __file__, *args],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
        )

    def request(self, line: str) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        answer = self.proc.stdout.readline().strip()
        if not answer:
            raise AssertionError(f"helper gave no answer to {line!r} (exit {self.proc.poll()})")
        return answer

    def close(self) -> None:
        stop_process(self.proc)
        self._log.close()


class Listener(Helper):
    def __init__(self, env: dict, out: Path, topic: str = "/cmd_vel", stamped: bool = False):
        self.out = out
        super().__init__(env, out.with_suffix(".log"), "listen", topic, str(out), *(["stamped"] if stamped else []))
        wait_for(lambda: out.exists(), 30, "the listener to start")

    def lines(self, kind: str) -> list[list[str]]:
        rows = [line.split(" ", 3) for line in self.out.read_text().splitlines()]
        return [row[1:] for row in rows if row and row[0] == kind]

    def twists(self) -> list[tuple[float, float, float]]:
        return [tuple(float(v) for v in row) for row in self.lines("twist")]


# ---------------------------------------------------------------- the helper processes (ROS 2 venv)


def _publish(rate_hz: float) -> None:
    import rclpy
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import CameraInfo, Image
    from std_srvs.srv import Trigger

    from fusionnav.ros.images import color_image_fields, depth_image_fields

    rclpy.init()
    node = rclpy.create_node("fake_camera")
    color_pub = node.create_publisher(Image, "/camera/camera/color/image_raw", 10)
    depth_pub = node.create_publisher(Image, "/camera/camera/aligned_depth_to_color/image_raw", 10)
    info_pub = node.create_publisher(CameraInfo, "/camera/camera/color/camera_info", 10)
    cmd_pub = node.create_publisher(Twist, "/cmd_vel", 10)
    clients = {word: node.create_client(Trigger, f"/fusionnav_recorder/{word}") for word in ("start", "stop")}
    camera_on, done = threading.Event(), threading.Event()
    camera_on.set()
    info = CameraInfo(height=48, width=64, k=[50.0, 0, 31.5, 0, 50.0, 23.5, 0, 0, 1])

    def loop():
        index, next_at = 0, time.monotonic()
        while not done.is_set():
            angular, linear = command_for(index)
            cmd = Twist()
            cmd.angular.z, cmd.linear.x = angular, linear
            cmd_pub.publish(cmd)
            time.sleep(0.02)  # the command reaches the recorder before the frame it labels
            if camera_on.is_set():
                rgb, depth_mm = synthetic_frame(index)
                stamp = node.get_clock().now().to_msg()
                color = Image(**color_image_fields(rgb))
                depth = Image(**depth_image_fields(depth_mm))
                color.header.stamp = depth.header.stamp = info.header.stamp = stamp
                color_pub.publish(color)
                depth_pub.publish(depth)
                info_pub.publish(info)
            index += 1
            next_at = max(next_at + 1.0 / rate_hz, time.monotonic() + 0.5 / rate_hz)  # no burst (as ros_helpers')
            time.sleep(max(next_at - time.monotonic(), 0.0))

    threading.Thread(target=loop, daemon=True).start()
    threading.Thread(target=rclpy.spin, args=(node,), daemon=True).start()
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "quit":
            break
        if words[0] == "ping":
            answer = "pong"
        elif words[0] in clients:
            client = clients[words[0]]
            if client.wait_for_service(timeout_sec=10):
                future = client.call_async(Trigger.Request())
                wait_for(future.done, 10, "the service's answer")
                answer = f"{future.result().success} {future.result().message}"
            else:
                answer = "error no service"
        elif words == ["camera", "off"]:
            camera_on.clear()
            answer = f"off {time.time():.6f}"
        else:
            answer = f"unknown {words[0]}"
        print(answer, flush=True)
    done.set()
    rclpy.shutdown()


def _listen(topic: str, out: str, stamped: bool) -> None:
    import rclpy
    from geometry_msgs.msg import Twist, TwistStamped
    from rcl_interfaces.msg import Log
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    rclpy.init()
    node = rclpy.create_node("listener")
    lock = threading.Lock()
    handle = open(out, "a", buffering=1)

    def write(line):
        with lock:
            handle.write(line + "\n")

    def on_twist(msg):
        twist = msg.twist if stamped else msg
        write(f"twist {time.time():.6f} {twist.angular.z!r} {twist.linear.x!r}")

    node.create_subscription(TwistStamped if stamped else Twist, topic, on_twist, 50)
    # /rosout keeps its last lines for late joiners (transient local, as rcl publishes it): a node's
    # start-up line may go out before this subscription is matched with its publisher
    rosout_qos = QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    node.create_subscription(Log, "/rosout", lambda m: write(f"rosout {m.level} {m.name} {m.msg}"), rosout_qos)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    threading.Thread(target=rclpy.spin, args=(node,), daemon=True).start()
    stop.wait()
    rclpy.shutdown()


if __name__ == "__main__":
    if sys.argv[1] == "publish":
        _publish(float(sys.argv[3]) if sys.argv[2:3] == ["--rate"] else 10.0)
    else:
        _listen(sys.argv[2], sys.argv[3], sys.argv[4:5] == ["stamped"])
