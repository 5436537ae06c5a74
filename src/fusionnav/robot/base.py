"""What the control loop hands a mobile base, and the face every base (serial, ROS) shows it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from fusionnav.errors import UserError


class BaseLostError(UserError):
    """The base is gone for good (serial port closed, cable pulled); no further command can reach it."""


@dataclass(frozen=True)
class DriveCommand:
    """One velocity command: the body twist and the wheel velocities (Eq. 9) that realize it."""

    linear_velocity_mps: float
    angular_velocity_radps: float
    left_wheel_radps: float
    right_wheel_radps: float

    @property
    def is_stop(self) -> bool:
        return not (
            self.linear_velocity_mps or self.angular_velocity_radps or self.left_wheel_radps or self.right_wheel_radps
        )


STOP = DriveCommand(0.0, 0.0, 0.0, 0.0)


class Base(Protocol):
    def send(self, command: DriveCommand) -> bool:
        """Send one command; True when the base acknowledged it. Raises BaseLostError if the base is gone."""

    def close(self) -> None:
        """Stop the base (best effort) and release it."""
