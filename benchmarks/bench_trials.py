"""Closed-loop trial speed vs bare MuJoCo colour + depth rendering, measured in one run.

Prints control steps per second of trials driven as `fusionnav navigate RUN` drives them (the
policy that `trial_policy_maker` makes for the backend, then `run_trials`: world generation,
planning, the control loop with the simulated camera, sensor model, policy, base and clock, one
trial at a time), on ONNX Runtime and on torch, as a ratio to bare MuJoCo rendering of the same
number of frames in the same world at the same resolution, world set-up included on both sides:

- "Renderer": the world's model compiled (`mujoco.MjModel.from_xml_string`, with its GL context,
  through `SceneRenderer`), then `mujoco.Renderer`, the standard API: one colour pass and one
  depth pass a frame, the camera placed on the trial's path;
- "one pass": the same compile, then one `mjr_render` with both buffers read back a frame, what a
  trial itself renders with.

RUN is a trained run (`--run`; its dataset must be there for the ONNX export's parity check) or,
by default, a quick-scale NetEmb trained for one epoch on a small synthetic dataset at the camera's
size (a trial costs about the same whatever the weights say). The ONNX backend exports it once
(RUN/onnx/) before the rounds, as navigate does.

Trials on each backend and bare renders take turns, one world per round (seeds `--seed` on), and
each figure is a ratio of rates formed within a round, then the median over rounds, so that drift
in a shared machine's speed hits every side alike. Target: trial steps/s >= 0.8x bare rendering
(Renderer). With `--profile`, one more ONNX trial runs under cProfile and the functions with the
most cumulative time are printed: where the rest goes.

    python benchmarks/bench_trials.py [--run RUN] [--rounds 7] [--width 160 --height 90] [--threads 1] [--family known] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from bench_train import QUICK_INPUT_HW, QUICK_SIZES  # noqa: E402
from fusionnav.data.synthetic import write_synthetic_dataset  # noqa: E402
from fusionnav.export.trial_policy import trial_policy_maker  # noqa: E402
from fusionnav.policy import set_torch_threads  # noqa: E402
from fusionnav.reproduce.profiles import PROFILES  # noqa: E402
from fusionnav.sim.camera import CameraParams  # noqa: E402
from fusionnav.sim.robot import RobotParams  # noqa: E402
from fusionnav.sim.scene import SceneRenderer  # noqa: E402
from fusionnav.sim.trials import TRIAL_SEED_START, run_trials  # noqa: E402
from fusionnav.sim.world_params import world_params  # noqa: E402
from fusionnav.sim.worlds import generate_world  # noqa: E402
from fusionnav.train.config import TrainConfig  # noqa: E402
from fusionnav.train.trainer import train_model  # noqa: E402

TARGET = 0.8  # trial steps/s over bare Renderer frames/s
QUICK_CAMERA_HW = PROFILES["quick"].record.camera_hw
BACKENDS = ("onnx", "torch")


def quick_run(root: Path, camera_hw: tuple[int, int]) -> Path:
    """A quick-scale NetEmb (45x80 input) trained for one epoch on synthetic frames of `camera_hw`."""
    data = write_synthetic_dataset(
        root / "data", episodes=3, frames_per_episode=20, height=camera_hw[0], width=camera_hw[1]
    )
    config = TrainConfig(
        model="netemb",
        data_dir=str(data),
        out_dir=str(root / "run"),
        input_hw=QUICK_INPUT_HW,
        model_overrides=dict(QUICK_SIZES),
        lr=3e-4,
        batch_size=16,
        max_epochs=1,
        num_workers=0,
        threads=1,
        progress=False,
    )
    return train_model(config)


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
    parser.add_argument("--run", help="a trained run directory; default: a quick NetEmb trained for one epoch here")
    parser.add_argument("--rounds", type=int, default=7, help="worlds, one trial per backend and one bare render each")
    parser.add_argument("--width", type=int, default=QUICK_CAMERA_HW[1], help="default: the quick profile's")
    parser.add_argument("--height", type=int, default=QUICK_CAMERA_HW[0])
    parser.add_argument("--family", default="known")
    parser.add_argument("--seed", type=int, default=TRIAL_SEED_START + 1, help="first world")
    parser.add_argument("--threads", type=int, default=1, help="inference threads (a trial worker's)")
    parser.add_argument("--profile", action="store_true", help="profile one more ONNX trial with cProfile")
    args = parser.parse_args()
    camera, robot = CameraParams(width=args.width, height=args.height), RobotParams()
    params = world_params(args.family)
    scratch = tempfile.TemporaryDirectory(prefix="bench_trials-")
    run = Path(args.run) if args.run else quick_run(Path(scratch.name), (args.height, args.width))
    policies = {
        backend: trial_policy_maker(run, (args.height, args.width), backend=backend, threads=args.threads)()
        for backend in BACKENDS
    }
    set_torch_threads(args.threads)  # torch is imported by now

    def trial(backend: str, seed: int):
        summary = run_trials(policies[backend], args.family, 1, seed, camera=camera, plot_trials=0, progress=False)
        return summary.results[0]

    for backend in BACKENDS:  # warm up: the GL context, Mesa's shader cache, the backends' kernels
        trial(backend, args.seed - 1)
    rows = []
    for seed in range(args.seed, args.seed + args.rounds):
        steps, seconds = {}, {}
        for backend in BACKENDS:
            started = time.perf_counter()
            result = trial(backend, seed)
            seconds[backend] = time.perf_counter() - started
            steps[backend] = len(result.path)
            if backend == BACKENDS[0]:
                poses = trial_poses(result.path, robot.dt_s)
        world = generate_world(args.family, seed, params, robot.radius_m)
        two_pass_s, one_pass_s = bare_render_s(world, camera, poses)
        bare = {"Renderer": len(poses) / two_pass_s, "one pass": len(poses) / one_pass_s}
        rows.append({"steps": steps, "seconds": seconds, "bare": bare})
    median = lambda values: float(np.median(values))  # noqa: E731
    print(
        f"{args.family} worlds, {args.width}x{args.height}, {args.rounds} rounds "
        f"({sum(r['steps']['onnx'] for r in rows)} ONNX trial steps), {policies['onnx'].name} from "
        f"{'--run ' + str(run) if args.run else 'a quick run trained here'}, {args.threads} inference thread(s), "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the end; medians over rounds of "
        "ratios formed within a round"
    )
    for kind in ("Renderer", "one pass"):
        print(f"bare render, {kind}, compile included: {median([r['bare'][kind] for r in rows]):7.0f} frames/s")
    for backend in BACKENDS:
        graph = policies[backend].backend
        rates = [r["steps"][backend] / r["seconds"][backend] for r in rows]
        ratios = [rate / r["bare"]["Renderer"] for rate, r in zip(rates, rows)]
        one_pass = median([rate / r["bare"]["one pass"] for rate, r in zip(rates, rows)])
        ratio = median(ratios)
        print(
            f"trials on {backend} ({graph['graph']}): {median(rates):7.0f} steps/s = {ratio:.2f}x Renderer "
            f"(target >= {TARGET:g}: {'ok' if ratio >= TARGET else 'MISSED'}), {one_pass:.2f}x one pass; "
            f"per round {', '.join(f'{x:.2f}' for x in ratios)}"
        )
    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        trial("onnx", args.seed + args.rounds)
        profiler.disable()
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(30)
    scratch.cleanup()


if __name__ == "__main__":
    main()
