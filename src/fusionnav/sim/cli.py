"""`fusionnav sim record`, `fusionnav sim show` and `fusionnav navigate`: thin wrappers of the library."""

from __future__ import annotations

import functools
import textwrap
from pathlib import Path

from fusionnav import checks
from fusionnav.cli_options import add_camera_hw, deprecated_alias
from fusionnav.errors import UserError
from fusionnav.modalities import MODALITIES
from fusionnav.sim.camera import HEIGHT_RANGE_M, PITCH_DOWN_RANGE_DEG, CameraParams
from fusionnav.sim.seeds import DAGGER_SEED_START, HEADLINE_SEED_START, TRIAL_SEED_START, TUNING_SEED_START
from fusionnav.sim.world_params import FAMILIES

WORLD_HELP = f"""\
worlds:
  known     office corridors: 1.4-2.2 m wide, 90-degree turns, boxes, bins, chairs,
            people standing or walking across
  unknown   narrow lab lanes: 1.1-1.4 m wide, 25-50-degree bends, benches, cones,
            carts, stools, drums, balls (nothing from the known family)
  Change how worlds are drawn with --world-param KEY=VALUE (repeatable); ranges take
  LOW,HIGH. Keys: length_m, width_m, turns, turn_angle_deg, min_segment_m,
  obstacle_density_per_m, obstacle_spacing_m, obstacle_kinds, walker_fraction,
  walker_speed_mps, min_gap_m, start_clear_m, goal_clear_m, wall_height_m,
  light_intensity, start_heading_jitter_deg, start_lateral_jitter_m.
  Seeds below {TRIAL_SEED_START:,} are for recording, seeds from {TRIAL_SEED_START:,} up for trials."""


def _failure_help() -> str:
    from fusionnav.sim.failures import STUCK_PROGRESS_M, STUCK_WINDOW_S

    return f"""\
failure classes (trials.json "failure", decided from the world where the trial ended):
  wall_straight, wall_corner   hit a wall; corner: within one corridor width of a turn or bend
  obstacle, walker             hit a standing obstacle / a person walking across
  stuck                        timed out, less than {STUCK_PROGRESS_M:g} m further along the corridor in the last \
{STUCK_WINDOW_S:g} s
  timeout                      timed out while still getting further
  nonfinite_command            the policy output NaN or inf at least once (checked first)"""


def _describe(text: str, *blocks: str) -> str:
    """A --help description: `text` wrapped to the terminal's usual width, then preformatted blocks."""
    return "\n\n".join([textwrap.fill(text, 88), *blocks])


def _add_world_flags(parser) -> None:
    parser.add_argument("--family", default="known", choices=FAMILIES, help="world family")
    parser.add_argument(
        "--world-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a world parameter, e.g. length_m=6 or width_m=1.2,1.6 (repeatable)",
    )
    add_camera_hw(parser, default=(240, 424), help_text="camera image height and width (pixels)")
    deprecated_alias(parser, "--width", "--camera-hw H W", dest="camera_hw", type=int, update=_with_width)
    deprecated_alias(parser, "--height", "--camera-hw H W", dest="camera_hw", type=int, update=_with_height)
    parser.add_argument(
        "--camera-pitch-deg",
        type=float,
        metavar="DEG",
        help=f"the camera's tilt below the horizon, degrees ({PITCH_DOWN_RANGE_DEG[0]:g} to "
        f"{PITCH_DOWN_RANGE_DEG[1]:g}): at {CameraParams.pitch_down_deg:g}, {CameraParams.height_m:g} m up, it sees "
        f"the floor from {CameraParams().floor_seen_from_m():.2f} m ahead of the lens, at 30 from "
        f"{CameraParams(pitch_down_deg=30).floor_seen_from_m():.2f} m (default: a RUN's, the tilt its "
        f"demonstrations were recorded with, where its data set is at hand; else {CameraParams.pitch_down_deg:g})",
    )
    parser.add_argument(
        "--camera-height-m",
        type=float,
        metavar="M",
        help=f"the lens's height above the floor, metres ({HEIGHT_RANGE_M[0]:g} to {HEIGHT_RANGE_M[1]:g}; default: "
        f"like the tilt, a RUN's recorded height, else {CameraParams.height_m:g})",
    )
    parser.add_argument(
        "--ideal-sensor",
        action="store_true",
        help="switch off every sensor trait (range limits, noise, edge holes, exposure)",
    )


def _with_width(camera_hw, width: int) -> tuple[int, int]:
    return camera_hw[0], width


def _with_height(camera_hw, height: int) -> tuple[int, int]:
    return height, camera_hw[1]


def _settings(args, run: Path | None = None):
    """World, camera and sensor from the flags. A camera tilt or height not given is RUN's, as its
    demonstrations were recorded (said in one line), where its data set is at hand; else CameraParams'.
    A camera mounted otherwise than RUN's recording gets one warning line on stderr: the net then sees
    frames unlike those it learnt from."""
    import sys

    from fusionnav.sim.camera import SensorParams
    from fusionnav.sim.world_params import parse_overrides, world_params

    params = world_params(args.family, parse_overrides(args.world_param))
    height, width = checks.sizes(args.camera_hw, "--camera-hw H W", length=2)
    mount = {"pitch_down_deg": args.camera_pitch_deg, "height_m": args.camera_height_m}
    if mount["pitch_down_deg"] is not None:
        checks.number(mount["pitch_down_deg"], "--camera-pitch-deg", *PITCH_DOWN_RANGE_DEG)
    if mount["height_m"] is not None:
        checks.number(mount["height_m"], "--camera-height-m", *HEIGHT_RANGE_M)
    unset = [name for name, value in mount.items() if value is None]
    recorded = _recorded_camera(run) if run is not None else None
    for name in unset:
        mount[name] = getattr(recorded if recorded is not None else CameraParams, name)
    camera = CameraParams(width=width, height=height, **mount)
    if recorded is not None and _pose(recorded) != _pose(camera):
        print(
            f"fusionnav: warning: {run} was trained on frames from a camera {_pose(recorded)}; this one is "
            f"{_pose(camera)} (--camera-height-m, --camera-pitch-deg), so the net sees frames unlike those it learnt from",
            file=sys.stderr,
        )
    elif recorded is not None and unset:
        print(f"camera {_pose(camera)}, as {run}'s demonstrations were recorded")
    sensor = SensorParams.ideal() if args.ideal_sensor else SensorParams()
    return params, camera, sensor


def register(subparsers, formatter_class) -> None:
    sim = subparsers.add_parser(
        "sim",
        help="simulator: record demonstrations, aggregate DAgger data, look at a world",
        description=_describe(
            "The simulated robot, D415 camera and worlds (docs/simulator.md in the repository).", WORLD_HELP
        ),
        formatter_class=formatter_class,
    )
    sim_commands = sim.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")
    sim_commands.required = True

    record = sim_commands.add_parser(
        "record",
        help="record demonstrations into a dataset directory",
        description=_describe(
            "Record one episode per world: the demonstrator drives from the start to the goal line at 5 Hz and "
            "0.1 m/s, with noise injection, and every frame stores colour, depth (uint16 mm) and the "
            "demonstrator's angular velocity. Rerunning into the same --out keeps finished episodes and "
            "re-records interrupted ones.",
            WORLD_HELP,
            "example:\n  fusionnav sim record --family known --episodes 40 --out data --workers 2",
        ),
        formatter_class=formatter_class,
    )
    record.add_argument("--episodes", type=int, required=True, help="how many episodes (one world each)")
    record.add_argument("--out", required=True, help="dataset directory to create or add to")
    record.add_argument("--seed-start", type=int, default=0, help="world seed of the first episode")
    record.add_argument("--workers", type=int, default=1, help="recording processes")
    record.add_argument(
        "--noise-probability",
        type=float,
        default=0.04,
        help="chance per control step that the demonstrator's command is perturbed for a moment "
        "(labels stay clean); 0 switches noise injection off",
    )
    _add_steering_flag(record)
    _add_route_flags(record, "the demonstrator")
    _add_world_flags(record)
    record.add_argument("--no-progress", action="store_true", help="no progress bar")
    record.set_defaults(func=run_record)

    dagger = sim_commands.add_parser(
        "dagger",
        help="DAgger: the trained policy drives, the demonstrator labels every state it reaches",
        description=_describe(
            "One round of DAgger-style data aggregation: the policy of RUN drives seeded worlds (each step, with "
            "probability --beta, the demonstrator's command is executed instead) and every frame is stored with "
            "the demonstrator's noise-free decision in that state, so the data holds the states the policy's "
            "own mistakes lead to. The episodes (dagger-FAMILY-sSEED) go into --out, in the core format: "
            "retrain on the dataset that holds them and the demonstrations. An episode ends at the goal, a "
            "collision or the time limit.",
            WORLD_HELP,
            "example (one round):\n  fusionnav sim dagger runs/netemb --family known --episodes 20 --out data\n"
            "  fusionnav train --model netemb --data data --out runs/netemb-dagger1",
        ),
        formatter_class=formatter_class,
    )
    dagger.add_argument("run", metavar="RUN", help="run directory of a trained net, or an exported .onnx")
    dagger.add_argument("--episodes", type=int, required=True, help="how many episodes (one world each)")
    dagger.add_argument("--out", required=True, help="dataset directory to create or add to")
    dagger.add_argument(
        "--seed-start",
        type=int,
        default=DAGGER_SEED_START,
        help="world seed of the first episode; use new seeds for every round",
    )
    dagger.add_argument(
        "--beta",
        type=float,
        default=0.3,
        help="chance per step that the demonstrator's command is executed instead of the policy's",
    )
    dagger.add_argument(
        "--time-limit-factor",
        type=float,
        default=1.5,
        help="time limit = this x the demonstrator route's duration + 10 s",
    )
    dagger.add_argument("--threads", type=int, default=1, help="CPU threads for the net's inference")
    _add_route_flags(
        dagger,
        "the labelling demonstrator",
        default=None,
        default_text="by default as the demonstrations in --out were recorded, else those RUN was trained on",
    )
    _add_world_flags(dagger)
    dagger.add_argument("--no-progress", action="store_true", help="no progress bar")
    dagger.set_defaults(func=run_dagger)

    show = sim_commands.add_parser(
        "show",
        help="draw a world: map with the route, and what the camera sees at the start",
        description=_describe(
            "Write one PNG: the world's top-down map with walls, obstacles, walkers, start, goal line and the "
            "demonstrator's route, next to the colour and depth images from the start pose.",
            WORLD_HELP,
            "example:\n  fusionnav sim show --family unknown --seed 1000003 --out world.png",
        ),
        formatter_class=formatter_class,
    )
    show.add_argument("--seed", type=int, default=0, help="world seed")
    show.add_argument("--out", required=True, help="PNG file to write")
    _add_world_flags(show)
    show.set_defaults(func=run_show)

    navigate = subparsers.add_parser(
        "navigate",
        help="closed-loop trials of a trained policy in simulated worlds",
        description=_describe(
            f"Drive a trained policy in --trials seeded worlds (seeds from {TRIAL_SEED_START:,} up, never used for "
            "recording) "
            "at 5 Hz through the robot's kinematics. A trial succeeds when the robot crosses the goal line "
            "without touching anything before its time limit. Writes trials.json (success rate with a 95% Wilson "
            "interval, every trial with its path and, when it failed, why), trials.csv and paths.png (paths over "
            "the world maps). --video K replays the first K failed trials and films each into OUT/videos: the "
            "frames the policy got, its angular velocity beside the demonstrator's at the same poses, and the path "
            "over the map.",
            WORLD_HELP,
            _failure_help(),
            "examples:\n  fusionnav navigate runs/netemb --family unknown --trials 20 --modality depth\n"
            "  fusionnav navigate --demonstrator --family known --trials 100 --out demo-check",
        ),
        formatter_class=formatter_class,
    )
    navigate.add_argument("run", nargs="?", metavar="RUN", help="run directory of a trained net, or an exported .onnx")
    navigate.add_argument(
        "--demonstrator",
        action="store_true",
        help="drive the demonstrator instead of a net (it sees the true geometry): a check of the "
        "worlds and the harness",
    )
    _add_steering_flag(navigate)
    _add_route_flags(
        navigate,
        "the demonstrator (with --demonstrator)",
        default=None,
        default_text="the default demonstrator's by default",
    )
    navigate.add_argument("--trials", type=int, default=10, help="how many trials (one world each)")
    navigate.add_argument(
        "--modality",
        default="fused",
        choices=MODALITIES,
        help="fused, or color / depth to zero the other input at run time (a failed sensor)",
    )
    navigate.add_argument("--out", metavar="DIR", help="results directory; without it, RUN/navigate/FAMILY-MODALITY")
    navigate.add_argument(
        "--seed-start",
        type=int,
        default=TRIAL_SEED_START,
        help=f"world seed of the first trial: {TUNING_SEED_START:,}-{HEADLINE_SEED_START - 1:,} is "
        f"the block for tuning recipes, {HEADLINE_SEED_START:,} up the block for figures "
        "you report",
    )
    navigate.add_argument(
        "--time-limit-factor",
        type=float,
        default=1.5,
        help="time limit = this x the demonstrator route's duration + 10 s",
    )
    navigate.add_argument("--plot-trials", type=int, default=12, help="how many trials paths.png draws")
    navigate.add_argument(
        "--video",
        type=int,
        default=0,
        metavar="K",
        help="replay the first K failed trials and write one MP4 each into OUT/videos "
        "(needs imageio-ffmpeg; default 0: no videos)",
    )
    navigate.add_argument(
        "--failure-filter", metavar="CLASS", help="film only failures of this class (see below), with --video"
    )
    navigate.add_argument(
        "--workers",
        type=int,
        default=1,
        help="trial processes, each with its own copy of the policy and renderer; 2 on a 2-core "
        "machine finish in about 0.6x the time of 1, with the same results trial for trial",
    )
    navigate.add_argument(
        "--threads",
        type=int,
        default=1,
        help="CPU threads for the net's inference; more than 1 slows batch-1 inference down many "
        "times over when rendering or other work shares a small machine's cores",
    )
    navigate.add_argument(
        "--backend",
        default="auto",
        help="what runs a RUN directory's net: onnx (ONNX Runtime, on the graph 'fusionnav export' deploys, "
        "exported once into RUN/onnx/ when RUN/model.onnx is missing or stale), torch, or auto (default: "
        "onnx when onnxruntime is installed); trials.json records which",
    )
    _add_world_flags(navigate)
    navigate.add_argument("--no-progress", action="store_true", help="no progress bar")
    navigate.set_defaults(func=run_navigate)


def _route_flags() -> tuple[str, ...]:
    """The DemonstratorParams fields the route flags set: its route's cost settings (m), then `walkers`."""
    from fusionnav.sim.world import ROUTE_SETTINGS

    return (*ROUTE_SETTINGS, "walkers")


def _add_route_flags(parser, who: str, default: float | None = 0.0, default_text: str = "") -> None:
    """The demonstrator's route flags (`_route_flags`); `default_text` says what None (no flag) means."""
    from fusionnav.sim.demonstrator import WALKER_MODES

    shadow_default = default_text or "0, the default: as soon as the obstacle's cost allows"
    berth_default = default_text or "0, the default: obstacles and walls alike"
    person_default = default_text or "0, the default: people as other obstacles"
    approach_default = default_text or "0, the default: as the route's cost allows"
    walkers_default = default_text or "strip, the default"
    parser.add_argument(
        "--obstacle-shadow-m",
        type=float,
        default=default,
        help=f"{who} (route steering) holds its line past a standing obstacle and swings back to the middle only "
        f"once the obstacle lies this far behind (m; {shadow_default})",
    )
    parser.add_argument(
        "--obstacle-berth-m",
        type=float,
        default=default,
        help=f"{who} (route steering) gives standing obstacles this much more berth than walls: its route's "
        f"cost sees their footprints this much larger (m; {berth_default}). A cone's "
        "base plate or a stool's star base reaches further at the floor than a camera sees near it",
    )
    parser.add_argument(
        "--person-berth-m",
        type=float,
        default=default,
        help=f"{who} (route steering) gives standing people this much more berth again, and walkers too with "
        f"--walkers seen (m; {person_default}): a person may step aside at any moment",
    )
    parser.add_argument(
        "--approach-m",
        type=float,
        default=default,
        help=f"{who} (route steering) is on the line it passes each obstacle and walker on this far before it, "
        f"while the camera still shows it (m; {approach_default})",
    )
    parser.add_argument(
        "--walker-approach-m",
        type=float,
        default=default,
        help=f"{who} (route steering) is on its passing line at least this far before each walker's strip "
        f"(m; {approach_default})",
    )
    parser.add_argument(
        "--walkers",
        choices=list(WALKER_MODES),
        default=None if default is None else "strip",
        help=f"how {who} (route steering) sees walking people ({walkers_default}): "
        + "; ".join(f"{k}: {v}" for k, v in WALKER_MODES.items()),
    )


def _add_steering_flag(parser) -> None:
    from fusionnav.sim.demonstrator import STEERING_MODES

    parser.add_argument(
        "--steering",
        choices=list(STEERING_MODES),
        default="route",
        help="how the demonstrator steers: " + "; ".join(f"{k}: {v}" for k, v in STEERING_MODES.items()),
    )


def run_record(args) -> int:
    from fusionnav.sim.demonstrator import DemonstratorParams
    from fusionnav.sim.record import record_dataset

    params, camera, sensor = _settings(args)
    checks.number(args.noise_probability, "--noise-probability", low=0, high=1)
    _check_route_flags(args)
    checks.output_directory(args.out)
    demonstrator = DemonstratorParams(
        noise_probability=args.noise_probability,
        steering=args.steering,
        **{flag: getattr(args, flag) for flag in _route_flags()},
    )
    summary = record_dataset(
        args.out,
        args.family,
        args.episodes,
        args.seed_start,
        args.workers,
        params,
        camera,
        sensor,
        demonstrator=demonstrator,
        progress=not args.no_progress,
    )
    outcomes = ", ".join(f"{count} {name}" for name, count in sorted(summary.outcomes.items()))
    print(
        f"recorded {len(summary.episodes)} {args.family} episodes ({summary.frames} frames; {outcomes}) "
        f"into {summary.out_dir} in {summary.seconds:.0f} s"
    )
    return 0


def run_show(args) -> int:
    import numpy as np

    from fusionnav.sim.camera import DEPTH_SCALE_M, SensorModel
    from fusionnav.sim.plots import save_world_view
    from fusionnav.sim.scene import SceneRenderer
    from fusionnav.sim.worlds import generate_world

    params, camera, sensor = _settings(args)
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise UserError(f"--out must name a .png file, got {out}")
    world = generate_world(args.family, args.seed, params)
    with SceneRenderer(world, camera) as renderer:
        rgb, depth_m = renderer.render(world.start, 0.0)
    model = SensorModel(sensor, camera.width, camera.height, np.random.default_rng(args.seed))
    depth = model.depth(depth_m).astype(np.float32) * DEPTH_SCALE_M
    save_world_view(world, model.color(rgb), depth, out, max_range_m=sensor.max_range_m)
    summary = world.summary()
    print(
        f"{args.family} world {args.seed}: {summary['length_m']} m long, {summary['width_m']} m wide, "
        f"{summary['turns']} turns, obstacles {summary['obstacles'] or 'none'}, {summary['walkers']} walkers; "
        f"wrote {out}"
    )
    return 0


def run_dagger(args) -> int:
    from fusionnav.policy import load_policy, set_torch_threads
    from fusionnav.sim.dagger import aggregate, summarize

    run = Path(args.run)
    if not run.exists():
        raise UserError(f"run {run} does not exist; train one with 'fusionnav train --out {run} ...' first")
    params, camera, sensor = _settings(args, run)
    if args.threads < 1:
        raise UserError(f"--threads must be >= 1, got {args.threads}")
    checks.number(args.beta, "--beta", low=0, high=1)
    checks.number(args.time_limit_factor, "--time-limit-factor", low=0, low_open=True)
    expert, labeller = _labelling_demonstrator(args)
    checks.output_directory(args.out, inputs=[run])
    policy = load_policy(run, onnx_threads=args.threads)
    set_torch_threads(args.threads)
    episodes = aggregate(
        policy,
        args.out,
        args.family,
        args.episodes,
        args.seed_start,
        args.beta,
        params,
        camera,
        sensor,
        time_limit_factor=args.time_limit_factor,
        policy_name=str(run),
        progress=not args.no_progress,
        expert=expert,
    )
    print(f"{summarize(episodes)}; into {args.out}; labelled by {labeller}")
    return 0


def _pose(camera: CameraParams) -> str:
    return f"{camera.height_m:g} m up, pitched {camera.pitch_down_deg:g}° down"


def _recorded_camera(run: Path) -> CameraParams | None:
    """The camera RUN's training demonstrations were recorded with; None when its data set is not at hand or
    holds no simulator recording."""
    from fusionnav.sim.record import recorded_camera

    data_root = _training_data(run)
    return recorded_camera(data_root) if data_root else None


def run_navigate(args) -> int:
    from fusionnav.export.trial_policy import check_backend, trial_policy_maker
    from fusionnav.sim.demonstrator import DemonstratorParams, DemonstratorPolicy
    from fusionnav.sim.failures import check_failure_class
    from fusionnav.sim.seeds import check_trial_seeds
    from fusionnav.sim.trials import run_trials, run_trials_in_processes
    from fusionnav.video import check_mp4_writer

    params, camera, sensor = _settings(args, Path(args.run) if args.run else None)
    check_trial_seeds(args.seed_start, args.trials)
    if args.demonstrator == bool(args.run):
        raise UserError("give either a RUN directory or --demonstrator (exactly one)")
    if args.threads < 1 or args.workers < 1:
        raise UserError(f"--threads and --workers must be >= 1, got {args.threads} and {args.workers}")
    check_backend(args.backend)
    if args.video < 0:
        raise UserError(f"--video must be >= 0 (how many failed trials to film), got {args.video}")
    checks.number(args.time_limit_factor, "--time-limit-factor", low=0, low_open=True)
    checks.count(args.plot_trials, "--plot-trials", minimum=0)
    if args.failure_filter is not None:
        if not args.video:
            raise UserError("--failure-filter picks which failed trials --video films; give --video K as well")
        check_failure_class(args.failure_filter)
    if args.video:
        check_mp4_writer()
    _check_route_flags(args)
    if not args.demonstrator and _route_flags_given(args):
        flags = ", ".join("--" + f.replace("_", "-") for f in _route_flags_given(args))
        raise UserError(f"{flags} set the demonstrator's route: give them with --demonstrator")
    if args.demonstrator:
        if not args.out:
            raise UserError("--demonstrator needs --out DIR for its results")
        make_policy, out = (
            functools.partial(
                DemonstratorPolicy, DemonstratorParams(steering=args.steering, **_route_flags_given(args))
            ),
            Path(args.out),
        )
    else:
        run = Path(args.run)
        if not run.exists():
            raise UserError(f"run {run} does not exist; train one with 'fusionnav train --out {run} ...' first")
        out = (
            Path(args.out)
            if args.out
            else (run if run.is_dir() else run.parent) / "navigate" / f"{args.family}-{args.modality}"
        )
    checks.output_directory(out)
    if not args.demonstrator:  # exports the run first when trials run on ONNX Runtime and no export is current
        make_policy = trial_policy_maker(run, (camera.height, camera.width), args.modality, args.backend, args.threads)
    policy = make_policy()  # also in the parent with --workers: a bad run fails here, in one line
    common = dict(
        family=args.family,
        trials=args.trials,
        seed_start=args.seed_start,
        modality=args.modality,
        out_dir=out,
        world=params,
        camera=camera,
        sensor=sensor,
        time_limit_factor=args.time_limit_factor,
        plot_trials=args.plot_trials,
        progress=not args.no_progress,
    )
    from fusionnav.policy import set_torch_threads

    set_torch_threads(args.threads)  # this process drives the trials, or with --workers the video replays
    if args.workers > 1:
        summary = run_trials_in_processes(
            make_policy, args.workers, policy_name=policy.name, threads=args.threads, **common
        )
    else:
        summary = run_trials(policy, **common)
    if summary.backend:
        print(f"policy on {summary.backend['name']}: {summary.backend.get('file', run)} ({summary.backend['graph']})")
    print(summary.line())
    print(summary.failures_line())
    print(summary.closest_line())
    print(f"wrote {', '.join(summary.files.values())}")
    if args.video:
        _film_failures(args, policy, summary, out / "videos", params, camera, sensor)
    return 0


def _training_data(run: Path) -> str | None:
    """The data set a run (or an ONNX file beside its run) was trained on; None where that is not known."""
    from fusionnav.train.run_config import RunConfig

    try:
        return RunConfig.read(run if run.is_dir() else run.parent).data.root or None
    except UserError:  # an ONNX file away from its run, or a run without its config
        return None


def reference_demonstrator(args):
    """The `DemonstratorParams` a failure video compares the policy with: the one that labelled the run's
    training data where its data set is at hand, else (None) the default one."""
    from fusionnav.sim.demonstrator import DemonstratorParams
    from fusionnav.sim.record import recorded_demonstrator

    if args.demonstrator:
        return DemonstratorParams(steering=args.steering, **_route_flags_given(args))
    data_root = _training_data(Path(args.run))
    return recorded_demonstrator(data_root) if data_root else None


def _route_flags_given(args) -> dict:
    """{DemonstratorParams field: value} of the route flags given (those not None)."""
    return {flag: getattr(args, flag) for flag in _route_flags() if getattr(args, flag) is not None}


def _check_route_flags(args) -> None:
    from fusionnav.sim.world import ROUTE_SETTINGS

    for flag in ROUTE_SETTINGS:  # (distances; `walkers` is a choice argparse checks)
        if getattr(args, flag) is not None:
            checks.number(getattr(args, flag), "--" + flag.replace("_", "-"), low=0)


def _labelling_demonstrator(args):
    """(DemonstratorParams, where they came from) for `sim dagger`'s labels: the demonstrator recorded in
    --out, else in the data RUN was trained on, else the default one; the route flags given override."""
    from dataclasses import replace

    from fusionnav.sim.demonstrator import DemonstratorParams
    from fusionnav.sim.record import recorded_demonstrator

    _check_route_flags(args)
    expert, labeller = None, "the default demonstrator"
    for root in (args.out, _training_data(Path(args.run))):
        expert = recorded_demonstrator(root) if root else None
        if expert is not None:
            labeller = f"the demonstrator recorded in {root}"
            break
    expert = expert or DemonstratorParams()
    given = _route_flags_given(args)
    if given:
        expert = replace(expert, **given)
        labeller += " with " + ", ".join(f"{f} {v:g}" if f != "walkers" else f"walkers {v}" for f, v in given.items())
    return expert, labeller


def _film_failures(args, policy, summary, out_dir: Path, params, camera, sensor) -> None:
    import sys

    from fusionnav.sim.failure_videos import write_failure_videos

    videos = write_failure_videos(
        policy,
        summary,
        out_dir,
        args.video,
        args.failure_filter,
        world=params,
        camera=camera,
        sensor=sensor,
        time_limit_factor=args.time_limit_factor,
        progress=not args.no_progress,
        demonstrator=reference_demonstrator(args),
    )
    for video in videos:
        if not video.reproduced:
            print(
                f"fusionnav: warning: the replay of seed {video.seed} did not end as its trial did (is the policy "
                f"deterministic?); {video.path} shows the replay",
                file=sys.stderr,
            )
    wanted = f" {args.failure_filter}" if args.failure_filter else ""
    failed = sum(r.failure is not None and args.failure_filter in (None, r.failure) for r in summary.results)
    if videos:
        plural = "s" if len(videos) > 1 else ""
        print(f"wrote {len(videos)} video{plural} of {failed}{wanted} failed trials into {out_dir}")
    else:
        print(f"no{wanted} failed trials to film")
