"""Closed-loop trial speed vs bare MuJoCo colour + depth rendering, measured in one run.

Prints control steps per second of `run_trials` (the trial code path as `fusionnav navigate` runs
it: world generation, planning, the control loop with the simulated camera, sensor model, policy,
base and clock, one trial at a time) with an untrained quick-scale NetEmb on the torch backend, as
a ratio to bare MuJoCo rendering of the same number of frames in the same world at the same
resolution, world set-up included on both sides:

- "Renderer": the world's model compiled (`mujoco.MjModel.from_xml_string`, with its GL context,
  through `SceneRenderer`), then `mujoco.Renderer`, the standard API: one colour pass and one
  depth pass a frame, the camera placed on the trial's path;
- "one pass": the same compile, then one `mjr_render` with both buffers read back a frame, what a
  trial itself renders with.

Trials and bare renders take turns, one world per round (seeds `--seed` on), and each figure is a
ratio formed within a round, then the median over rounds, so that drift in a shared machine's
speed hits both sides alike. Target: trial steps/s >= 0.8x bare rendering (Renderer). With
`--profile`, one more trial runs under cProfile and the functions with the most cumulative time
are printed: where the rest goes.

    python benchmarks/bench_trials.py [--rounds 7] [--width 160 --height 90] [--threads 1] [--family known] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from bench_train import QUICK_INPUT_HW, QUICK_SIZES  # noqa: E402
from fusionnav.data.inputs import InputConfig  # noqa: E402
from fusionnav.models import build_model, make_config  # noqa: E402
from fusionnav.policy.torch_policy import TorchPolicy  # noqa: E402
from fusionnav.reproduce.profiles import PROFILES  # noqa: E402
from fusionnav.sim.camera import CameraParams  # noqa: E402
from fusionnav.sim.robot import RobotParams  # noqa: E402
from fusionnav.sim.scene import SceneRenderer  # noqa: E402
from fusionnav.sim.trials import TRIAL_SEED_START, run_trials  # noqa: E402
from fusionnav.sim.world_params import world_params  # noqa: E402
from fusionnav.sim.worlds import generate_world  # noqa: E402

TARGET = 0.8  # trial steps/s over bare Renderer frames/s
QUICK_CAMERA_HW = PROFILES["quick"].record.camera_hw


def quick_policy() -> TorchPolicy:
    """An untrained quick-scale NetEmb (45x80): a trial costs the same whatever the weights say."""
    torch.manual_seed(0)
    model = build_model(make_config("netemb", input_hw=QUICK_INPUT_HW, **QUICK_SIZES))
    return TorchPolicy(model, InputConfig(input_hw=QUICK_INPUT_HW))


def trial_poses(path: list, dt_s: float) -> list[tuple[tuple[float, float, float], float]]:
    """(pose, time_s) of every control period of a trial's path of (x, y) points, heading along the path."""
    points = np.asarray(path, dtype=float)
    steps = np.diff(points, axis=0)
    headings = np.arctan2(steps[:, 1], steps[:, 0]).tolist() or [0.0]
    headings.append(headings[-1])
    return [((float(x), float(y), float(h)), i * dt_s) for i, ((x, y), h) in enumerate(zip(points, headings))]


def bare_render_s(world, camera: CameraParams, poses: list) -> tuple[float, float]:
    """(Renderer two-pass, one-pass) seconds to compile `world`'s model and render colour + depth at every pose."""
    started = time.perf_counter()
    with SceneRenderer(world, camera) as scene:
        renderer = mujoco.Renderer(scene.model, camera.height, camera.width)
        for pose, t in poses:
            scene.place(pose, t)
            renderer.update_scene(scene.data, camera="d415")
            renderer.render()
            renderer.enable_depth_rendering()
            renderer.render()
            renderer.disable_depth_rendering()
        renderer.close()
    two_pass = time.perf_counter() - started
    started = time.perf_counter()
    with SceneRenderer(world, camera) as scene:
        for pose, t in poses:
            scene.render(pose, t)
    return two_pass, time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=7, help="worlds, one trial and one bare render each")
    parser.add_argument("--width", type=int, default=QUICK_CAMERA_HW[1], help="default: the quick profile's")
    parser.add_argument("--height", type=int, default=QUICK_CAMERA_HW[0])
    parser.add_argument("--family", default="known")
    parser.add_argument("--seed", type=int, default=TRIAL_SEED_START + 1, help="first world")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (a trial worker's)")
    parser.add_argument("--profile", action="store_true", help="profile one more trial with cProfile")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    camera, robot = CameraParams(width=args.width, height=args.height), RobotParams()
    params = world_params(args.family)
    policy = quick_policy()

    def trial(seed: int):
        return run_trials(policy, args.family, 1, seed, camera=camera, plot_trials=0, progress=False).results[0]

    trial(args.seed - 1)  # warm up: the GL context, Mesa's shader cache, torch's kernels
    rows = []
    for seed in range(args.seed, args.seed + args.rounds):
        started = time.perf_counter()
        result = trial(seed)
        trial_s = time.perf_counter() - started
        poses = trial_poses(result.path, robot.dt_s)
        world = generate_world(args.family, seed, params, robot.radius_m)
        two_pass_s, one_pass_s = bare_render_s(world, camera, poses)
        rows.append((len(poses), trial_s, two_pass_s, one_pass_s))
    frames, trial_s, two_pass_s, one_pass_s = (np.array(column) for column in zip(*rows))
    ratio, ratio_one_pass = np.median(two_pass_s / trial_s), np.median(one_pass_s / trial_s)
    print(
        f"{args.family} worlds, {args.width}x{args.height}, {args.rounds} trials ({int(frames.sum())} steps, "
        f"{int(np.median(frames))} median), quick NetEmb on torch ({args.threads} thread), {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f} at the end; medians over rounds of ratios formed within a round"
    )
    print(f"bare render, mujoco.Renderer, compile included: {np.median(frames / two_pass_s):7.0f} frames/s")
    print(f"bare render, one pass, compile included:        {np.median(frames / one_pass_s):7.0f} frames/s")
    print(
        f"trials (run_trials):                            {np.median(frames / trial_s):7.0f} steps/s = "
        f"{ratio:.2f}x Renderer (target >= {TARGET:g}: {'ok' if ratio >= TARGET else 'MISSED'}), "
        f"{ratio_one_pass:.2f}x one pass"
    )
    print(f"  per round, trial / Renderer: {', '.join(f'{r:.2f}' for r in two_pass_s / trial_s)}")
    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        trial(args.seed + args.rounds)
        profiler.disable()
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
