"""Simulated recording speed vs raw MuJoCo rendering, measured in one run.

Prints recorded frames/s (`record_dataset`: world generation, planning, demonstrator, sensor
model and episode writes included) as ratios to raw MuJoCo colour + depth rendering of the same
worlds from the same poses at the same resolution, measured in the same run:

- "Renderer": `mujoco.Renderer`, the standard API: one colour pass and one depth pass a frame.
- "one pass": one `mjr_render` with both buffers read back, what the recorder itself does;
  the ratio to it is the recorder's whole overhead.

Targets: one worker >= 0.7x raw rendering; two workers >= 1.7x one worker. Two workers record
twice the episodes, and their time includes starting the second process (it opens its own GL
context while the first records), as a user's run does. One-worker and two-worker runs take
turns `--repeats` times; the figures are medians. Other load on the machine shows up directly in the two-worker
ratio: run it on an otherwise idle machine.

    python benchmarks/bench_sim_record.py [--width 160 --height 90] [--episodes 4] [--family known]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from fusionnav.sim.camera import CameraParams  # noqa: E402
from fusionnav.sim.record import RecordSettings, drive_demonstrator, record_dataset  # noqa: E402
from fusionnav.sim.scene import SceneRenderer  # noqa: E402
from fusionnav.sim.world_params import world_params  # noqa: E402
from fusionnav.sim.worlds import generate_world  # noqa: E402


def raw_render_frames_per_s(
    family: str, seeds: list[int], camera: CameraParams, overrides: dict
) -> tuple[float, float]:
    """(mujoco.Renderer two-pass, one-pass) frames/s over every pose of the demonstrations."""
    params = world_params(family, overrides)
    settings = RecordSettings(family, params, camera)
    two_pass = one_pass = 0.0
    frames = 0
    for seed in seeds:
        world = generate_world(family, seed, params)
        run = drive_demonstrator(world, settings, seed)
        with SceneRenderer(world, camera) as scene:
            renderer = mujoco.Renderer(scene.model, camera.height, camera.width)
            started = time.perf_counter()
            for pose, t in zip(run.poses, run.times_s):
                scene.place(pose, t)
                renderer.update_scene(scene.data, camera="d415")
                renderer.render()
                renderer.enable_depth_rendering()
                renderer.render()
                renderer.disable_depth_rendering()
            two_pass += time.perf_counter() - started
            renderer.close()
            started = time.perf_counter()
            for pose, t in zip(run.poses, run.times_s):
                scene.render(pose, t)
            one_pass += time.perf_counter() - started
        frames += len(run.poses)
    return frames / two_pass, frames / one_pass


def _cpu_s() -> float:
    """CPU seconds used so far by this process (all its threads) and its finished child processes."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def record_frames_per_s(
    family: str, episodes: int, workers: int, camera: CameraParams, overrides: dict
) -> tuple[float, float]:
    """(frames per wall-clock second, CPU milliseconds per frame) of one `record_dataset` run."""
    with tempfile.TemporaryDirectory() as tmp:
        started, cpu = time.perf_counter(), _cpu_s()
        summary = record_dataset(
            tmp + "/data", family, episodes, workers=workers, world=overrides, camera=camera, progress=False
        )
        wall = time.perf_counter() - started
        return summary.frames / wall, 1e3 * (_cpu_s() - cpu) / summary.frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=90)
    parser.add_argument("--episodes", type=int, default=6, help="episodes per worker")
    parser.add_argument("--family", default="known")
    parser.add_argument("--length-m", type=float, default=8.0, help="world length (shorter: more setup per frame)")
    parser.add_argument("--repeats", type=int, default=3, help="turns of one-worker and two-worker runs")
    args = parser.parse_args()
    camera = CameraParams(width=args.width, height=args.height)
    overrides = {"length_m": str(args.length_m)}
    seeds = list(range(args.episodes))
    record_frames_per_s(args.family, 1, 1, camera, overrides)  # warm up: the GL context, Mesa's shader cache
    two_pass, one_pass = raw_render_frames_per_s(args.family, seeds, camera, overrides)
    pairs = []  # one-worker and two-worker runs taking turns, so that drift in the machine's speed hits both
    for _ in range(args.repeats):
        pairs.append(
            (
                record_frames_per_s(args.family, args.episodes, 1, camera, overrides),
                record_frames_per_s(args.family, 2 * args.episodes, 2, camera, overrides),
            )
        )
    (one_worker, one_cpu), (two_workers, two_cpu) = (tuple(np.median([p[i] for p in pairs], axis=0)) for i in (0, 1))
    scaling = [two[0] / one[0] for one, two in pairs]
    load = os.getloadavg()[0]
    print(
        f"{args.family} worlds {args.length_m:g} m long, {args.width}x{args.height}, {os.cpu_count()} CPUs, "
        f"load average {load:.1f} at the end"
    )
    print(f"raw render, mujoco.Renderer (colour pass + depth pass): {two_pass:8.0f} frames/s")
    print(f"raw render, one pass (colour + depth buffers):          {one_pass:8.0f} frames/s")
    print(
        f"recording, 1 worker:  {one_worker:8.0f} frames/s = {one_worker / two_pass:.2f}x Renderer, "
        f"{one_worker / one_pass:.2f}x one pass   (target >= 0.7x); {one_cpu:.2f} CPU ms/frame"
    )
    print(
        f"recording, 2 workers: {two_workers:8.0f} frames/s = {np.median(scaling):.2f}x one worker"
        f"                  (target >= 1.7x); {two_cpu:.2f} CPU ms/frame"
    )
    print(
        f"  (medians over {args.repeats} turns; two workers / one worker per turn: "
        f"{', '.join(f'{r:.2f}' for r in scaling)})"
    )


if __name__ == "__main__":
    main()
