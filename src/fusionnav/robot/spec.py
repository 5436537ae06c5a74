"""The robot's constants, in one place: the paper's TurtleBot2-like differential-drive robot.

Kinematics (`DiffDrive`), the control loop (`LoopConfig`), the simulator (`RobotParams`), the
`drive` and `ros node` options and the ROS node's parameters all take their defaults from
`PAPER_ROBOT`; each stays configurable where it is used.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RobotSpec:
    control_hz: float = 5.0  # the paper's robot got a new command about every 0.2 s
    linear_velocity_mps: float = 0.1  # fixed, as in the paper
    max_angular_velocity_radps: float = 1.0  # commands are clipped to ± this
    wheel_radius_m: float = 0.035  # R of Eq. 7–9
    half_track_m: float = 0.115  # L of Eq. 7–9: the robot's centre to each wheel
    body_radius_m: float = 0.18  # the disc the simulator checks for collisions
    frame_timeout_s: float = 0.5  # frames older than this stop the base (the watchdog)

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_hz


PAPER_ROBOT = RobotSpec()
