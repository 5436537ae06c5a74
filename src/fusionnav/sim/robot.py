"""The simulated robot: a disc driven through its wheels by the paper's kinematics, at a fixed rate.

Each control step takes one angular velocity command (rad/s) at the fixed linear velocity,
turns it into wheel velocities with Eq. 9 and moves the pose with Eq. 8
(`fusionnav.robot.kinematics`, the module the real robot runs), then checks the disc against
the world: touching a wall, an obstacle or a walker ends the run as a collision, crossing the
goal line ends it as a success, and running out of time ends it as a timeout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fusionnav.errors import UserError
from fusionnav.robot.kinematics import DiffDrive
from fusionnav.robot.spec import PAPER_ROBOT
from fusionnav.sim.geometry import segments_cross

RUNNING, GOAL, COLLISION, TIMEOUT = "running", "goal", "collision", "timeout"
CHECKS_PER_STEP = 2  # collision checks along each control step (walkers move too)


@dataclass(frozen=True)
class RobotParams:
    """The simulated robot; defaults are the paper's (`fusionnav.robot.spec.PAPER_ROBOT`)."""

    radius_m: float = PAPER_ROBOT.body_radius_m
    linear_velocity_mps: float = PAPER_ROBOT.linear_velocity_mps
    control_hz: float = PAPER_ROBOT.control_hz
    max_angular_velocity_radps: float = PAPER_ROBOT.max_angular_velocity_radps  # commands are clipped to ± this
    drive: DiffDrive = field(default_factory=DiffDrive)

    def __post_init__(self):
        if not 0.05 <= self.radius_m <= 1.0:
            raise UserError(f"robot radius {self.radius_m} m is outside 0.05–1 m")
        if not 0 < self.linear_velocity_mps <= 2.0:
            raise UserError(f"linear velocity {self.linear_velocity_mps} m/s is outside 0–2 m/s")
        if not 0.5 <= self.control_hz <= 100:
            raise UserError(f"control rate {self.control_hz} Hz is outside 0.5–100 Hz")
        if not self.max_angular_velocity_radps > 0:
            raise UserError("max angular velocity must be > 0 rad/s")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.control_hz

    def to_json(self) -> dict:
        return {
            "radius_m": self.radius_m,
            "linear_velocity_mps": self.linear_velocity_mps,
            "control_hz": self.control_hz,
            "max_angular_velocity_radps": self.max_angular_velocity_radps,
            "wheel_radius_m": self.drive.wheel_radius_m,
            "half_track_m": self.drive.half_track_m,
        }


def time_limit_s(world, robot: RobotParams, factor: float = 1.5, slack_s: float = 10.0) -> float:
    """How long a run in `world` may take: `factor` times the demonstrator route's duration, plus slack."""
    return factor * world.plan(robot.radius_m).route_length_m / robot.linear_velocity_mps + slack_s


class SimulatedRobot:
    """The robot's state in one world; `step(angular_velocity)` advances one control period."""

    def __init__(self, world, params: RobotParams, time_limit: float):
        self.world = world
        self.params = params
        self.time_limit_s = time_limit
        self.pose = world.start
        self.time_s = 0.0
        self.path = [(self.pose.x_m, self.pose.y_m)]
        self.status = RUNNING
        self.clipped_commands = 0
        self.distance_m = 0.0
        if not world.is_clear(self.pose.x_m, self.pose.y_m, 0.0, params.radius_m):
            raise UserError(f"the robot (radius {params.radius_m} m) does not fit at the start of this world")

    def step(self, angular_velocity_radps: float) -> str:
        """Drive one control period with this angular velocity (clipped to the robot's bound, a
        non-finite one driven as 0) at the fixed linear velocity; returns the status afterwards.
        The control loop drives through `drive_wheels` instead (`fusionnav.sim.parts`)."""
        if self.status != RUNNING:
            return self.status
        p = self.params
        command = float(angular_velocity_radps)
        if not math.isfinite(command):
            command = 0.0
        if abs(command) > p.max_angular_velocity_radps:
            command = math.copysign(p.max_angular_velocity_radps, command)
            self.clipped_commands += 1
        return self.drive_wheels(*p.drive.wheel_velocities(p.linear_velocity_mps, command))

    def drive_wheels(self, right_wheel_radps: float, left_wheel_radps: float) -> str:
        """Turn the wheels at these velocities for one control period (Eq. 8, checked against the
        world `CHECKS_PER_STEP` times); returns the status afterwards. Zero velocities stand still
        while time (and the walkers) move on."""
        if self.status != RUNNING:
            return self.status
        p = self.params
        sub_dt = p.dt_s / CHECKS_PER_STEP
        for _ in range(CHECKS_PER_STEP):
            before = self.pose
            self.pose = p.drive.integrate(self.pose, right_wheel_radps, left_wheel_radps, sub_dt)
            self.time_s += sub_dt
            self.distance_m += math.hypot(self.pose.x_m - before.x_m, self.pose.y_m - before.y_m)
            if not self.world.is_clear(self.pose.x_m, self.pose.y_m, self.time_s, p.radius_m):
                self.status = COLLISION
                break
            if segments_cross(before[:2], self.pose[:2], *self.world.goal):
                self.status = GOAL
                break
        self.path.append((self.pose.x_m, self.pose.y_m))
        if self.status == RUNNING and self.time_s >= self.time_limit_s - 1e-9:
            self.status = TIMEOUT
        return self.status

    def path_array(self) -> np.ndarray:
        return np.array(self.path, dtype=np.float64)
