"""The simulator: seeded worlds, a D415-like camera, the demonstrator, recording and closed-loop trials.

Modules, in the order data flows through them:

- `worlds`: procedural corridors (`known`) and lab lanes (`unknown`), `generate_world(family, seed)`;
  `world_params` (the ranges, the families' defaults), `world` (what a world holds), `obstacles`
  (the obstacle catalogue)
- `planning`: clearance map, passability check, cost-to-go field of a world
- `robot`: the robot disc moved by `fusionnav.robot.kinematics`, collisions, goal line
- `parts`: the simulated camera, base and clock that `fusionnav.robot.loop.ControlLoop` runs here
- `seeds`: which world seeds record and which test
- `camera`, `scene`: the D415's mounting and sensor traits; MuJoCo rendering of a world
- `demonstrator`: the teleoperator-like expert (and `DemonstratorPolicy`, the oracle)
- `record`: `record_dataset(...)`, demonstrations into episodes
- `trials`: `run_trials(policy, ...)`, closed-loop success rates with path plots
- `failures`, `failure_videos`: why each failed trial failed; videos of failed trials replayed
- `plots`, `cli`: figures, and the `sim record`, `sim show` and `navigate` commands

The main entry points are importable from here: `from fusionnav.sim import record_dataset, run_trials`.
Importing this package is cheap; MuJoCo loads (headless, `MUJOCO_GL=egl` unless set) on first render.
"""

import importlib
import os

os.environ.setdefault("MUJOCO_GL", "egl")

_EXPORTS = {
    "generate_world": "worlds",
    "world_params": "world_params",
    "WorldParams": "world_params",
    "FAMILIES": "world_params",
    "CameraParams": "camera",
    "SensorParams": "camera",
    "RobotParams": "robot",
    "DemonstratorParams": "demonstrator",
    "DemonstratorPolicy": "demonstrator",
    "record_dataset": "record",
    "TRIAL_SEED_START": "seeds",
    "run_trials": "trials",
    "wilson_interval": "trials",
    "mcnemar_exact_p": "trials",
    "MODALITIES": "trials",
    "classify_failure": "failures",
    "FAILURE_CLASSES": "failures",
    "write_failure_videos": "failure_videos",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"fusionnav.sim.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'fusionnav.sim' has no attribute {name!r}")
