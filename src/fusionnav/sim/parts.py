"""The simulator's parts of the control loop: a camera, a base and a clock, in place of the robot's.

`fusionnav.robot.loop.ControlLoop` is the only control loop. On the robot it runs a RealSense or
ROS frame source and a serial or ROS base in real time; closed-loop trials, DAgger and recording
run it with these parts instead, wired once in `simulated_loop`:

- `SimulatedCamera`, the frame source: the newest frame, taken from the robot's pose at the
  current simulated time (one new frame per control period; what it holds is up to the caller:
  the rendered D415 images with modality masking, or none for a demonstrator that needs none);
- `SimulatedBase`: hands each command to the simulated robot's wheels, which hold it for the
  whole period, as a real base holds the last command until the next arrives;
- `SimulatedClock`: the loop's clock reads simulated seconds, and its `sleep` runs the
  simulation on to the next period instead of waiting, so a trial runs as fast as it renders and
  the same seed always drives the same run.

The watchdog is the robot's: a non-finite policy output or a stale frame stops the simulated base
for that period (it stands still while time and the walkers move on), exactly as on the robot.
With this clock the loop calls the policy in its own thread and times it on simulated time, which
stands still while the policy thinks: no thread, no real deadline, the same run for the same seed.
The simulation runs in whole control periods: it never cuts one short, so a run does not depend
on the rounding of the loop's schedule.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import numpy as np

from fusionnav.robot.base import STOP, DriveCommand
from fusionnav.robot.frames import Frame
from fusionnav.robot.loop import ControlLoop, LoopConfig, Policy
from fusionnav.sim.camera import DEPTH_SCALE_M
from fusionnav.sim.robot import RUNNING, SimulatedRobot

# The watchdog's lines in simulation: a trial records its faults in its result, so they are not
# printed (a handler on "fusionnav" still receives them).
log = logging.getLogger("fusionnav.sim.watchdog")
log.addHandler(logging.NullHandler())

Images = Callable[
    ..., tuple[np.ndarray, np.ndarray]
]  # images(pose, time_s) -> (color (H, W, 3) uint8, depth (H, W) uint16)


def no_images(pose, time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Empty frames, for a policy that steers by the world's geometry alone (the demonstrator)."""
    return np.zeros((0, 0, 3), np.uint8), np.zeros((0, 0), np.uint16)


class SimulatedCamera:
    """The frame source: `latest()` is the frame taken at the robot's current pose and time."""

    def __init__(self, robot: SimulatedRobot, images: Images = no_images, depth_scale_m: float = DEPTH_SCALE_M):
        self.robot = robot
        self.images = images
        self.depth_scale_m = depth_scale_m
        self.pose = robot.pose  # where the newest frame was taken
        self.time_s = robot.time_s  # and when
        self._frame: Frame | None = None

    def latest(self) -> Frame:
        sequence = len(self.robot.path)  # one more per control period the robot drove
        if self._frame is None or self._frame.sequence != sequence:
            self.pose, self.time_s = self.robot.pose, self.robot.time_s
            color, depth = self.images(self.pose, self.time_s)
            self._frame = Frame(color, depth, self.depth_scale_m, self.time_s, sequence)
        return self._frame

    def close(self) -> None:
        pass


class SimulatedBase:
    """The simulated robot's wheels: `send` sets the wheel velocities they hold from now on."""

    def __init__(self, robot: SimulatedRobot):
        self.robot = robot
        self.command = STOP
        self.ended = threading.Event()  # set once the run is over (goal, collision, time limit)

    def send(self, command: DriveCommand) -> bool:
        self.command = command
        return True

    def run_until(self, time_s: float) -> None:
        """Drive every whole control period that falls due by `time_s` with the command in force."""
        half_period = self.robot.params.dt_s / 2
        while self.robot.status == RUNNING and self.robot.time_s + half_period <= time_s:
            self.robot.drive_wheels(self.command.right_wheel_radps, self.command.left_wheel_radps)
        if self.robot.status != RUNNING:
            self.ended.set()

    def close(self) -> None:
        self.command = STOP


class SimulatedClock:
    """The loop's clock in simulated seconds; `sleep` runs the simulated base on instead of waiting."""

    def __init__(self, base: SimulatedBase):
        self.base = base

    def __call__(self) -> float:
        return self.base.robot.time_s

    def sleep(self, seconds: float) -> None:
        self.base.run_until(self() + seconds)


def simulated_loop(robot: SimulatedRobot, policy: Policy, images: Images = no_images) -> ControlLoop:
    """The control loop wired to the simulated robot: its camera, its base, its clock; the rate,
    linear velocity, angular bound and wheel geometry are the robot's (`RobotParams`). Run it with
    `loop.run(stop=loop.base.ended)`: it ends with the simulated run."""
    params = robot.params
    config = LoopConfig(
        rate_hz=params.control_hz,
        linear_velocity_mps=params.linear_velocity_mps,
        max_angular_velocity_radps=params.max_angular_velocity_radps,
    )
    base = SimulatedBase(robot)
    clock = SimulatedClock(base)
    return ControlLoop(
        SimulatedCamera(robot, images), policy, base, params.drive, config, clock=clock, sleep=clock.sleep, logger=log
    )
