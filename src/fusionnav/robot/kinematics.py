"""Differential-drive kinematics of the paper (Eq. 7–9), shared by the simulator and the robot runtime.

Frames follow the paper's Fig. 5: the robot frame {x, y} has x forward and y to the left; the
global frame {x̂, ŷ} is fixed to the world; θ is the heading, counter-clockwise from x̂.
φ̇R and φ̇L are the right and left wheel angular velocities (rad/s), R is the wheel radius and
L half the track (the distance from the robot's centre to each wheel).

    Eq. 7 (robot frame)   ẋ = R/2 (φ̇R + φ̇L),  ẏ = 0,  θ̇ = R/(2L) (φ̇R − φ̇L)
    Eq. 8 (global frame)  x̂̇ = ẋ cos θ,  ŷ̇ = ẋ sin θ,  θ̂̇ = θ̇
    Eq. 9 (inverse)       φ̇R = (ẋ + θ̇ L)/R,  φ̇L = (ẋ − θ̇ L)/R
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from fusionnav.errors import UserError
from fusionnav.robot.spec import PAPER_ROBOT


class Pose(NamedTuple):
    """A planar pose in the global frame: position in metres, heading in radians (−π, π]."""

    x_m: float
    y_m: float
    theta_rad: float


def wrap_angle(angle_rad: float) -> float:
    """The same angle in (−π, π]."""
    wrapped = math.remainder(angle_rad, 2 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


@dataclass(frozen=True)
class DiffDrive:
    """Wheel geometry of a differential-drive base; defaults are the paper's TurtleBot2-like robot."""

    wheel_radius_m: float = PAPER_ROBOT.wheel_radius_m
    half_track_m: float = PAPER_ROBOT.half_track_m

    def __post_init__(self):
        if not (self.wheel_radius_m > 0 and math.isfinite(self.wheel_radius_m)):
            raise UserError(f"wheel radius must be a positive number of metres, got {self.wheel_radius_m}")
        if not (self.half_track_m > 0 and math.isfinite(self.half_track_m)):
            raise UserError(f"half track must be a positive number of metres, got {self.half_track_m}")

    def wheel_velocities(self, linear_velocity_mps: float, angular_velocity_radps: float) -> tuple[float, float]:
        """Eq. 9: body twist (ẋ m/s, θ̇ rad/s) → (φ̇R, φ̇L) wheel angular velocities in rad/s."""
        right = (linear_velocity_mps + angular_velocity_radps * self.half_track_m) / self.wheel_radius_m
        left = (linear_velocity_mps - angular_velocity_radps * self.half_track_m) / self.wheel_radius_m
        return right, left

    def body_twist(self, right_wheel_radps: float, left_wheel_radps: float) -> tuple[float, float]:
        """Eq. 7: (φ̇R, φ̇L) rad/s → (ẋ m/s, θ̇ rad/s) in the robot frame; ẏ is always 0."""
        linear = self.wheel_radius_m / 2 * (right_wheel_radps + left_wheel_radps)
        angular = self.wheel_radius_m / (2 * self.half_track_m) * (right_wheel_radps - left_wheel_radps)
        return linear, angular

    def global_velocity(
        self, theta_rad: float, right_wheel_radps: float, left_wheel_radps: float
    ) -> tuple[float, float, float]:
        """Eq. 8: (φ̇R, φ̇L) rad/s at heading θ → (x̂̇, ŷ̇ in m/s, θ̂̇ in rad/s) in the global frame."""
        linear, angular = self.body_twist(right_wheel_radps, left_wheel_radps)
        return linear * math.cos(theta_rad), linear * math.sin(theta_rad), angular

    def integrate(self, pose: Pose, right_wheel_radps: float, left_wheel_radps: float, dt_s: float) -> Pose:
        """Move `pose` for `dt_s` seconds with constant wheel velocities.

        This is the exact solution of Eq. 8 for constant inputs (an arc, or a straight line when
        the wheels turn equally), so the result does not depend on how a run is cut into steps.
        """
        linear, angular = self.body_twist(right_wheel_radps, left_wheel_radps)
        x, y, theta = pose
        turn = angular * dt_s
        if abs(turn) < 1e-9:
            x += linear * dt_s * math.cos(theta + turn / 2)
            y += linear * dt_s * math.sin(theta + turn / 2)
        else:
            radius = linear / angular
            x += radius * (math.sin(theta + turn) - math.sin(theta))
            y -= radius * (math.cos(theta + turn) - math.cos(theta))
        return Pose(x, y, wrap_angle(theta + turn))

    def step_twist(self, pose: Pose, linear_velocity_mps: float, angular_velocity_radps: float, dt_s: float) -> Pose:
        """Drive `pose` with a body twist for `dt_s` seconds through the wheels (Eq. 9, then Eq. 8)."""
        right, left = self.wheel_velocities(linear_velocity_mps, angular_velocity_radps)
        return self.integrate(pose, right, left, dt_s)
