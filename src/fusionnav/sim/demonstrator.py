"""The demonstrator: drives like a teleoperator who can see the world's true geometry.

It follows the planner's cost-to-go field (`fusionnav.sim.planning`), which bends around the
obstacles ahead and keeps away from walls, by pure pursuit of the route point `lookahead_m`
ahead. Like a person on a keyboard or joystick it commands only a few discrete turn rates and
reacts late: the command in effect at a frame was decided `reaction_delay_s` earlier.

The route a step ahead is decided by what lies in front of the robot (the lookahead point is
in the camera's view), so the commands are a function of what the camera sees, which is what
a policy has to learn from the images.

Noise injection (for recording): now and then the executed command is replaced for a moment
by a random turn, while the recorded label stays the demonstrator's own command, so the data
shows how to recover from states the demonstrator alone would never visit (as in DART). A
perturbation stops early when the robot gets close to anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fusionnav.errors import UserError
from fusionnav.robot.kinematics import Pose, wrap_angle
from fusionnav.sim.robot import RobotParams


@dataclass(frozen=True)
class DemonstratorParams:
    turn_rates_radps: tuple[float, ...] = (-0.5, -0.3, -0.15, -0.05, 0.0, 0.05, 0.15, 0.3, 0.5)
    lookahead_m: float = 0.5
    reaction_delay_s: float = 0.2
    noise_probability: float = 0.0  # chance per control step that a perturbation starts
    noise_duration_s: tuple[float, float] = (0.4, 1.4)
    noise_max_rate_radps: float = 0.3  # perturbations turn at one of the discrete rates up to this
    noise_min_clearance_m: float = 0.06  # a perturbation is only begun if it and the recovery keep this free
    noise_recovery_s: float = 4.0  # how long after a perturbation the recovery is checked for

    def __post_init__(self):
        if not self.turn_rates_radps or 0.0 not in self.turn_rates_radps:
            raise UserError("the demonstrator's turn rates must include 0 (driving straight)")
        if self.lookahead_m <= 0 or self.reaction_delay_s < 0:
            raise UserError("lookahead_m must be > 0 and reaction_delay_s >= 0")
        if not 0 <= self.noise_probability <= 1:
            raise UserError(f"noise_probability must be within 0–1, got {self.noise_probability}")
        low, high = self.noise_duration_s
        if not 0 < low <= high:
            raise UserError(f"noise_duration_s must be 0 < low <= high, got {low},{high}")

    @classmethod
    def recording(cls) -> DemonstratorParams:
        """The defaults used for recording: noise injection on."""
        return cls(noise_probability=0.04)

    def to_json(self) -> dict:
        return {"turn_rates_radps": list(self.turn_rates_radps), "lookahead_m": self.lookahead_m,
                "reaction_delay_s": self.reaction_delay_s, "noise_probability": self.noise_probability,
                "noise_duration_s": list(self.noise_duration_s), "noise_max_rate_radps": self.noise_max_rate_radps,
                "noise_min_clearance_m": self.noise_min_clearance_m, "noise_recovery_s": self.noise_recovery_s}


class Demonstrator:
    """One demonstrator in one world. Call `step(pose, time_s)` once per control step."""

    def __init__(self, world, params: DemonstratorParams, robot: RobotParams,
                 rng: np.random.Generator | None = None):
        self.world = world
        self.params = params
        self.robot = robot
        self.plan = world.plan(robot.radius_m)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._rates = np.array(sorted(params.turn_rates_radps), dtype=np.float64)
        self._delay_steps = int(round(params.reaction_delay_s * robot.control_hz))
        self._pending = [0.0] * self._delay_steps
        self._noise_steps_left = 0
        self._noise_rate = 0.0
        self._noise_rates = self._rates[(self._rates != 0) & (np.abs(self._rates) <= params.noise_max_rate_radps + 1e-9)]

    def decide(self, pose: Pose) -> float:
        """The turn rate (one of the discrete rates) this pose calls for, without delay or noise."""
        v = self.robot.linear_velocity_mps
        target = self.plan.lookahead(pose.x_m, pose.y_m, self.params.lookahead_m)
        if target is None:  # off the map (only after a collision): head for the goal line
            gx = (self.world.goal[0][0] + self.world.goal[1][0]) / 2
            gy = (self.world.goal[0][1] + self.world.goal[1][1]) / 2
            target = (gx, gy)
        dx, dy = target[0] - pose.x_m, target[1] - pose.y_m
        distance = math.hypot(dx, dy)
        if distance < 1e-6:
            heading_error = wrap_angle(math.atan2(*reversed(self.world.goal_direction)) - pose.theta_rad)
            desired = 2 * v * math.sin(heading_error) / self.params.lookahead_m
        else:
            alpha = wrap_angle(math.atan2(dy, dx) - pose.theta_rad)
            desired = (2 * v * math.sin(alpha) / distance if abs(alpha) < math.pi / 2
                       else math.copysign(self._rates[-1], alpha))
        return float(self._rates[np.argmin(np.abs(self._rates - desired))])

    def step(self, pose: Pose, time_s: float) -> tuple[float, float]:
        """(label, executed): the demonstrator's command in effect now, and what the robot is sent."""
        self._pending.append(self.decide(pose))
        label = self._pending.pop(0)
        executed = label
        p = self.params
        if p.noise_probability > 0 and len(self._noise_rates):
            if self._noise_steps_left == 0 and self.rng.random() < p.noise_probability:
                steps = max(1, int(round(self.rng.uniform(*p.noise_duration_s) * self.robot.control_hz)))
                rate = float(self.rng.choice(self._noise_rates))
                if self._recovers(pose, time_s, rate, steps):
                    self._noise_steps_left, self._noise_rate = steps, rate
            if self._noise_steps_left > 0:
                self._noise_steps_left -= 1
                executed = self._noise_rate
        return label, executed

    def _recovers(self, pose: Pose, time_s: float, rate: float, steps: int) -> bool:
        """Whether turning at `rate` for `steps` control periods, then the demonstrator's own (late)
        recovery, keeps noise_min_clearance_m free all the way: a perturbation must never cause a crash."""
        robot, needed = self.robot, self.robot.radius_m + self.params.noise_min_clearance_m
        pending = list(self._pending)
        for k in range(steps + int(round(self.params.noise_recovery_s * robot.control_hz))):
            pending.append(self.decide(pose))
            own = pending.pop(0)
            pose = robot.drive.step_twist(pose, robot.linear_velocity_mps, rate if k < steps else own, robot.dt_s)
            if not self.world.is_clear(pose.x_m, pose.y_m, time_s + (k + 1) * robot.dt_s, needed):
                return False
        return True


class DemonstratorPolicy:
    """The demonstrator behind the policy interface: an oracle for checking the trial harness.

    It ignores the images and steers with the world's true geometry, which it gets through the
    two privileged hooks the trial harness offers (`sim_reset` at the start of a trial,
    `sim_observe` before every command). Real policies do not define them.
    """

    name = "demonstrator"

    def __init__(self, params: DemonstratorParams | None = None):
        self.params = params or DemonstratorParams()
        self._demonstrator: Demonstrator | None = None
        self._pose: Pose | None = None
        self._time_s = 0.0

    def sim_reset(self, world, robot: RobotParams) -> None:
        self._demonstrator = Demonstrator(world, self.params, robot)

    def sim_observe(self, pose: Pose, time_s: float) -> None:
        self._pose, self._time_s = pose, time_s

    def __call__(self, color: np.ndarray, depth: np.ndarray, depth_scale_m: float = 0.001) -> float:
        if self._demonstrator is None or self._pose is None:
            raise RuntimeError("DemonstratorPolicy needs the simulator's sim_reset/sim_observe hooks")
        label, executed = self._demonstrator.step(self._pose, self._time_s)
        return executed
