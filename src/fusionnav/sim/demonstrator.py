"""The demonstrator: drives like a teleoperator who can see the world's true geometry.

Three ways to steer (`DemonstratorParams.steering`, see STEERING_MODES):

- `route` (the default): pure pursuit of the planner's route point `lookahead_m` ahead; the route
  follows the cost-to-go field (`fusionnav.sim.planning`), which bends around the obstacles ahead
  and keeps away from walls.
- `free_space`: rays across the camera's field of view measure how far the robot disc could drive
  straight along each (walls, obstacles, walkers' strips); the robot turns toward their mean
  bearing, each ray weighted by its free length. Its command is a smooth function of the geometry
  in view, but it fails at some 90° corners (88 of 100 full-length known worlds reached).
- `progress`: as `free_space`, with each ray weighted by the route cost its free length saves, so
  that it never turns into the dead end of a corner.

Walkers (`DemonstratorParams.walkers`): by default (`strip`) the route keeps off the whole strip each
walker sweeps, which no single frame shows; `seen` plans around them as people standing where they are
now, again at every step while one is near, so its decision depends on what a frame can show (give
them room with `person_berth_m`).

Like a person on a keyboard or joystick it commands only a few discrete turn rates and reacts
late: the command in effect at a frame was decided `reaction_delay_s` earlier.

Noise injection (for recording): now and then the executed command is replaced for a moment
by a random turn, while the recorded label stays the demonstrator's own command, so the data
shows how to recover from states the demonstrator alone would never visit (as in DART). A
perturbation stops early when the robot gets close to anything.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

import numpy as np

from fusionnav.errors import UserError
from fusionnav.robot.kinematics import Pose, wrap_angle
from fusionnav.sim.geometry import Capsule, Circle, ShapeSet
from fusionnav.sim.obstacles import Obstacle
from fusionnav.sim.robot import RobotParams
from fusionnav.sim.world import ROUTE_SETTINGS

STEERING_MODES = {
    "route": "pure pursuit of the planner's route lookahead_m ahead (the default)",
    "free_space": "toward the mean ray in view, each weighted by how far the disc could drive along it",
    "progress": "as free_space, each ray weighted by the route cost its free length saves",
}
SEEN_REPLAN_NEAR_M = 4.0  # `seen` walkers: replan every step while a walker's strip is this near
SEEN_REPLAN_EVERY = 10  # and every this many steps otherwise
WALKER_MODES = {
    "strip": "keep off the whole strip each walker sweeps (the default; no single frame shows it)",
    "seen": "plan around walkers as people standing where they are now, again at every step while one is within "
    f"{SEEN_REPLAN_NEAR_M:g} m (what a frame shows)",
}


@dataclass(frozen=True)
class DemonstratorParams:
    turn_rates_radps: tuple[float, ...] = (-0.5, -0.3, -0.15, -0.05, 0.0, 0.05, 0.15, 0.3, 0.5)
    lookahead_m: float = 0.5
    corner_lookahead_m: float = 0.0  # route: pursuit this far ahead instead within corner_zone_m of a corner (0: off)
    corner_zone_m: float = 1.0  # (of a corridor corner: an inner point of the world's centreline)
    reaction_delay_s: float = 0.2
    noise_probability: float = 0.0  # chance per control step that a perturbation starts
    noise_duration_s: tuple[float, float] = (0.4, 1.4)
    noise_max_rate_radps: float = 0.3  # perturbations turn at one of the discrete rates up to this
    noise_min_clearance_m: float = 0.06  # a perturbation is only begun if it and the recovery keep this free
    noise_recovery_s: float = 4.0  # how long after a perturbation the recovery is checked for
    steering: str = "route"  # see STEERING_MODES
    view_half_angle_deg: float = 34.0  # free_space/progress: rays within ± this of the heading (the camera's FOV)
    view_rays: int = 31
    view_range_m: float = 3.0  # rays are traced this far
    view_margin_m: float = 0.04  # a ray is blocked where less than this would be free beside the disc
    view_power: float = 2.0  # each ray weighs (its free length, or its route progress) to this power
    steer_gain_radps_per_rad: float = 3.0  # turn rate per radian of bearing to the weighted mean ray
    obstacle_shadow_m: float = 0.0  # route: swing back only once an obstacle is this far behind (sim.planning)
    obstacle_berth_m: float = 0.0  # route: pass obstacles as if their footprints were this much larger (sim.planning)
    person_berth_m: float = 0.0  # route: and standing people as if theirs were this much larger again (sim.planning)
    walkers: str = "strip"  # see WALKER_MODES
    approach_m: float = 0.0  # route: on its passing line this far before each obstacle and walker (sim.planning)
    walker_approach_m: float = 0.0  # and at least this far before each walker

    def __post_init__(self):
        if not self.turn_rates_radps or 0.0 not in self.turn_rates_radps:
            raise UserError("the demonstrator's turn rates must include 0 (driving straight)")
        if self.steering not in STEERING_MODES:
            raise UserError(f"unknown demonstrator steering {self.steering!r}; choose from {', '.join(STEERING_MODES)}")
        if not (
            0 < self.view_half_angle_deg < 90
            and self.view_rays >= 3
            and self.view_range_m > 0
            and self.view_margin_m >= 0
            and self.view_power > 0
            and self.steer_gain_radps_per_rad > 0
        ):
            raise UserError(
                "view steering needs 0 < view_half_angle_deg < 90, view_rays >= 3, view_range_m > 0, "
                "view_margin_m >= 0, view_power > 0 and steer_gain_radps_per_rad > 0"
            )
        if self.obstacle_shadow_m < 0:
            raise UserError(f"obstacle_shadow_m must be >= 0, got {self.obstacle_shadow_m}")
        if not self.obstacle_berth_m >= 0:
            raise UserError(f"obstacle_berth_m must be >= 0, got {self.obstacle_berth_m}")
        if self.walkers not in WALKER_MODES:
            raise UserError(f"unknown demonstrator walker mode {self.walkers!r}; choose from {', '.join(WALKER_MODES)}")
        if not (self.approach_m >= 0 and self.walker_approach_m >= 0):
            raise UserError(
                f"approach_m and walker_approach_m must be >= 0, got {self.approach_m}, {self.walker_approach_m}"
            )
        if self.walker_approach_m and self.walkers == "seen":
            raise UserError(
                "walker_approach_m casts from walkers' strips, which walkers 'seen' does not plan with; "
                "use approach_m, which casts from where they are"
            )
        if not self.person_berth_m >= 0:
            raise UserError(f"person_berth_m must be >= 0, got {self.person_berth_m}")
        if self.lookahead_m <= 0 or self.reaction_delay_s < 0:
            raise UserError("lookahead_m must be > 0 and reaction_delay_s >= 0")
        if not (self.corner_lookahead_m >= 0 and self.corner_zone_m > 0):
            raise UserError(
                f"corner_lookahead_m must be >= 0 and corner_zone_m > 0, got {self.corner_lookahead_m}, "
                f"{self.corner_zone_m}"
            )
        if not 0 <= self.noise_probability <= 1:
            raise UserError(f"noise_probability must be within 0–1, got {self.noise_probability}")
        low, high = self.noise_duration_s
        if not 0 < low <= high:
            raise UserError(f"noise_duration_s must be 0 < low <= high, got {low},{high}")

    def route_settings(self) -> dict[str, float]:
        """The settings of the route's cost (`fusionnav.sim.world.ROUTE_SETTINGS`), as `World.plan` takes them."""
        return {name: getattr(self, name) for name in ROUTE_SETTINGS}

    @classmethod
    def recording(cls) -> DemonstratorParams:
        """The defaults used for recording: noise injection on."""
        return cls(noise_probability=0.04)

    @classmethod
    def from_json(cls, raw: dict) -> DemonstratorParams:
        """The params `to_json` wrote (a recording's settings): keys it leaves out (at their defaults) take
        their defaults, and keys this version does not know are ignored."""
        known = {f.name for f in fields(cls)}
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in raw.items() if k in known}
        return cls(**values)

    def to_json(self) -> dict:
        raw = {
            "turn_rates_radps": list(self.turn_rates_radps),
            "lookahead_m": self.lookahead_m,
            "reaction_delay_s": self.reaction_delay_s,
            "noise_probability": self.noise_probability,
            "noise_duration_s": list(self.noise_duration_s),
            "noise_max_rate_radps": self.noise_max_rate_radps,
            "noise_min_clearance_m": self.noise_min_clearance_m,
            "noise_recovery_s": self.noise_recovery_s,
        }
        if self.corner_lookahead_m:  # (left out at 0, so datasets from before it stay comparable)
            raw["corner_lookahead_m"] = self.corner_lookahead_m
            raw["corner_zone_m"] = self.corner_zone_m
        if self.obstacle_shadow_m:
            raw["obstacle_shadow_m"] = self.obstacle_shadow_m
        if self.obstacle_berth_m:
            raw["obstacle_berth_m"] = self.obstacle_berth_m
        if self.person_berth_m:
            raw["person_berth_m"] = self.person_berth_m
        if self.walkers != "strip":
            raw["walkers"] = self.walkers
        if self.approach_m:
            raw["approach_m"] = self.approach_m
        if self.walker_approach_m:
            raw["walker_approach_m"] = self.walker_approach_m
        if self.steering == "route":  # (the view settings do not matter; datasets from before them stay comparable)
            return raw
        return {
            **raw,
            "steering": self.steering,
            "view_half_angle_deg": self.view_half_angle_deg,
            "view_rays": self.view_rays,
            "view_range_m": self.view_range_m,
            "view_margin_m": self.view_margin_m,
            "view_power": self.view_power,
            "steer_gain_radps_per_rad": self.steer_gain_radps_per_rad,
        }


_RAY_STEP_M = 0.04  # rays are sampled this often on the planner's clearance map


class Demonstrator:
    """One demonstrator in one world. Call `step(pose, time_s)` once per control step."""

    def __init__(self, world, params: DemonstratorParams, robot: RobotParams, rng: np.random.Generator | None = None):
        self.world = world
        self.params = params
        self.robot = robot
        self.plan = world.plan(robot.radius_m, **params.route_settings())
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._rates = np.array(sorted(params.turn_rates_radps), dtype=np.float64)
        self._delay_steps = int(round(params.reaction_delay_s * robot.control_hz))
        self._pending = [0.0] * self._delay_steps
        self._noise_steps_left = 0
        self._noise_rate = 0.0
        self._steps_since_seen = SEEN_REPLAN_EVERY  # `seen` walkers: plan at the first step
        self._walker_strips = ShapeSet([Capsule(*w.a, *w.b, 0.0) for w in world.walkers])  # (their centres' paths)
        self._noise_rates = self._rates[
            (self._rates != 0) & (np.abs(self._rates) <= params.noise_max_rate_radps + 1e-9)
        ]

    def decide(self, pose: Pose) -> float:
        """The turn rate (one of the discrete rates) this pose calls for, without delay or noise."""
        if self.params.steering != "route":
            return self._snap(self.params.steer_gain_radps_per_rad * self.view_bearing(pose))
        v = self.robot.linear_velocity_mps
        lookahead_m = self.lookahead_m_at(pose)
        target = self.plan.lookahead(pose.x_m, pose.y_m, lookahead_m)
        if target is None:  # off the map (only after a collision): head for the goal line
            gx = (self.world.goal[0][0] + self.world.goal[1][0]) / 2
            gy = (self.world.goal[0][1] + self.world.goal[1][1]) / 2
            target = (gx, gy)
        dx, dy = target[0] - pose.x_m, target[1] - pose.y_m
        distance = math.hypot(dx, dy)
        if distance < 1e-6:
            heading_error = wrap_angle(math.atan2(*reversed(self.world.goal_direction)) - pose.theta_rad)
            desired = 2 * v * math.sin(heading_error) / lookahead_m
        else:
            alpha = wrap_angle(math.atan2(dy, dx) - pose.theta_rad)
            desired = (
                2 * v * math.sin(alpha) / distance
                if abs(alpha) < math.pi / 2
                else math.copysign(self._rates[-1], alpha)
            )
        return self._snap(desired)

    def lookahead_m_at(self, pose: Pose) -> float:
        """How far ahead the pursuit aims from `pose`: corner_lookahead_m within corner_zone_m of a corner."""
        p, corners = self.params, self.world.centerline[1:-1]
        if p.corner_lookahead_m and len(corners):
            if np.hypot(corners[:, 0] - pose.x_m, corners[:, 1] - pose.y_m).min() <= p.corner_zone_m:
                return p.corner_lookahead_m
        return p.lookahead_m

    def _snap(self, desired_radps: float) -> float:
        return float(self._rates[np.argmin(np.abs(self._rates - desired_radps))])

    def free_distances(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """(bearings rad, free m): how far the robot disc could drive straight along each ray in view
        before it touches a wall, an obstacle or a walker's strip, capped at view_range_m."""
        p, plan = self.params, self.plan
        bearings = np.radians(np.linspace(-p.view_half_angle_deg, p.view_half_angle_deg, p.view_rays))
        steps = np.arange(1, int(p.view_range_m / _RAY_STEP_M) + 1) * _RAY_STEP_M
        angles = pose.theta_rad + bearings
        xs = pose.x_m + np.cos(angles)[:, None] * steps
        ys = pose.y_m + np.sin(angles)[:, None] * steps
        ix = np.rint((xs - plan.origin[0]) / plan.resolution_m).astype(np.int64)
        iy = np.rint((ys - plan.origin[1]) / plan.resolution_m).astype(np.int64)
        inside = (ix >= 0) & (ix < plan.shape[1]) & (iy >= 0) & (iy < plan.shape[0])
        clearance = np.where(
            inside, plan.clearance[np.clip(iy, 0, plan.shape[0] - 1), np.clip(ix, 0, plan.shape[1] - 1)], -np.inf
        )
        needed = min(self.robot.radius_m + p.view_margin_m, plan.clearance_at(pose.x_m, pose.y_m) - 0.01)
        blocked = clearance < needed
        first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(steps))
        free = np.where(first > 0, steps[np.maximum(first - 1, 0)], 0.0)
        return bearings, np.minimum(free, p.view_range_m)

    def view_bearing(self, pose: Pose) -> float:
        """Bearing (rad, left positive) of the mean ray in view, each ray weighted by its free length
        (free_space) or by the route cost its free length saves (progress), to the power view_power."""
        bearings, free = self.free_distances(pose)
        if self.params.steering == "progress":
            plan = self.plan
            here = plan.cell_index(pose.x_m, pose.y_m)
            ends = [
                plan.cell_index(
                    pose.x_m + d * math.cos(pose.theta_rad + b), pose.y_m + d * math.sin(pose.theta_rad + b)
                )
                for b, d in zip(bearings, free)
            ]
            saved = np.array(
                [plan.cost_to_go[here] - plan.cost_to_go[e] if here >= 0 and e >= 0 else 0.0 for e in ends]
            )
            value = np.where(np.isfinite(saved), np.maximum(saved, 0.0), 0.0)
        else:
            value = free
        weights = value**self.params.view_power
        total = float(weights.sum())
        return float((weights * bearings).sum() / total) if total > 0 else 0.0

    def observe(self, pose: Pose, time_s: float) -> None:
        """Bring the demonstrator's view of the world to `time_s`: with `seen` walkers, the route is planned
        again around where they are now. `step` calls it; call it before `decide` where `step` is not used."""
        if self.params.walkers == "seen" and self.world.walkers and self._replan_seen(pose):
            self.plan = self._plan_seen(time_s)

    def _replan_seen(self, pose: Pose) -> bool:
        """Every call while a walker's strip is within SEEN_REPLAN_NEAR_M, else every SEEN_REPLAN_EVERY calls
        (a plan takes some 20-40 ms; far walkers hardly move the route ahead)."""
        near = self._walker_strips.distance(np.array([pose.x_m, pose.y_m]))[0] < SEEN_REPLAN_NEAR_M
        self._steps_since_seen += 1
        if near or self._steps_since_seen >= SEEN_REPLAN_EVERY:
            self._steps_since_seen = 0
            return True
        return False

    def _plan_seen(self, time_s: float):
        """The plan of the world with its walkers standing, as people, where they are at `time_s`."""
        standing = [Obstacle("person", [Circle(*w.position(time_s), w.radius_m)], []) for w in self.world.walkers]
        seen = dataclasses.replace(self.world, obstacles=[*self.world.obstacles, *standing], walkers=[], _plans={})
        return seen.plan(self.robot.radius_m, **self.params.route_settings())

    def step(self, pose: Pose, time_s: float) -> tuple[float, float]:
        """(label, executed): the demonstrator's command in effect now, and what the robot is sent."""
        self.observe(pose, time_s)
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
    needs_images = False  # trials need not render for it (`fusionnav.sim.trials.drive_trial`)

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
