"""`fusionnav models`, `fusionnav lr-search`, `fusionnav train` and `fusionnav ablate`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fusionnav import checks, paper
from fusionnav.cli_options import deprecated_alias
from fusionnav.data.inputs import (
    DEPTH_ENCODINGS,
    DEPTH_RESIZES,
    FLOOR_CLEARANCE_M,
    INVERSE_DEPTH_HALF,
    floor_cut_rows_m,
)
from fusionnav.errors import UserError
from fusionnav.modalities import MODALITIES
from fusionnav.models.registry import MODEL_NAMES
from fusionnav.train.config import (
    IN_MEMORY_CHOICES,
    KEEP_WEIGHTS_CHOICES,
    LOGGER_CHOICES,
    LR_SCHEDULES,
    TrainConfig,
    parse_turn_classes,
)

DEFAULTS = TrainConfig()


def _learning_rate(text: str) -> float | str:
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"not a number or 'auto': {text}") from None


def model_sizes(text: str) -> dict:
    """A JSON object of net size overrides."""
    value = json.loads(text)
    if not isinstance(value, dict):
        raise ValueError("expected a JSON object")
    return value


def turn_classes_option(text: str) -> tuple[float, ...] | str:
    try:
        return parse_turn_classes(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_training_flags(parser, with_model: bool = True, with_modality: bool = True) -> None:
    """The knobs of TrainConfig, shared by every command that trains."""
    if with_model:
        parser.add_argument("--model", required=True, choices=list(MODEL_NAMES), help="network to train")
    parser.add_argument("--data", required=True, help="dataset directory (episodes)")
    if with_modality:
        parser.add_argument(
            "--modality",
            default=DEFAULTS.modality,
            choices=list(MODALITIES),
            help="inputs to train on; 'color' or 'depth' zeroes the other, as in the paper's ablation",
        )
    parser.add_argument(
        "--modality-dropout",
        type=float,
        default=DEFAULTS.modality_dropout,
        help="probability of zeroing one input per training sample (robustness to a dead sensor)",
    )
    parser.add_argument(
        "--mirror",
        type=float,
        default=DEFAULTS.mirror_augment,
        metavar="P",
        help="probability of mirroring a training sample left-right with its angular velocity "
        "negated (doubles the data for symmetric worlds)",
    )
    parser.add_argument(
        "--color-jitter",
        type=float,
        default=DEFAULTS.color_jitter,
        metavar="S",
        help="scale each training sample's color by a brightness factor in [1-S, 1+S] and each channel "
        "by one in [1-S/2, 1+S/2] (lighting and white balance the recordings lack; 0 = off)",
    )
    parser.add_argument(
        "--color-shuffle",
        type=float,
        default=DEFAULTS.color_shuffle,
        metavar="P",
        help="probability of putting a training sample's color channels in a random order (after the "
        "jitter), so that hue tells the net nothing; 0 = off",
    )
    parser.add_argument(
        "--input-hw",
        type=int,
        nargs=2,
        default=DEFAULTS.input_hw,
        metavar=("H", "W"),
        help="model input size; frames are resized to it",
    )
    parser.add_argument(
        "--max-depth-m", type=float, default=DEFAULTS.max_depth_m, help="depth clipped here and scaled to [0, 1]"
    )
    parser.add_argument(
        "--depth-encoding",
        choices=DEPTH_ENCODINGS,
        default=DEFAULTS.depth_encoding,
        help="depth input: 'depth' = depth / max, no reading = 0 (default); "
        "'nearness' = 1 - depth / max, no reading = 0, so that it reads as far away; "
        f"'inverse' = {INVERSE_DEPTH_HALF:g} / (depth / max + {INVERSE_DEPTH_HALF:g}), no reading = 0, most of its "
        "range near the lens like a disparity; 'floor' = 'nearness' with every reading within "
        f"{FLOOR_CLEARANCE_M * 100:g} cm of a flat floor read as none, from the camera's mount (a simulator "
        "recording's, or --camera-height-m and --camera-pitch-deg)",
    )
    parser.add_argument(
        "--camera-height-m",
        type=float,
        default=None,
        help="with --depth-encoding floor: the lens's height above the floor (default: the simulator recording's)",
    )
    parser.add_argument(
        "--camera-pitch-deg",
        type=float,
        default=None,
        help="with --depth-encoding floor: the camera's tilt below the horizon (default: the simulator recording's)",
    )
    parser.add_argument(
        "--depth-resize",
        choices=DEPTH_RESIZES,
        default=DEFAULTS.depth_resize,
        help="how depth frames shrink to the input size: 'nearest' = one pixel of each block (default); "
        "'closest' = the closest reading in each block, so that a leg thinner than a block stays in view "
        "and a hole never hides a reading",
    )
    parser.add_argument(
        "--model-config",
        type=model_sizes,
        default={},
        metavar="JSON",
        help='override net sizes, e.g. \'{"trunk_channels": [8, 16, 32, 32], "embed_dim": 128}\'',
    )
    parser.add_argument("--batch-size", type=int, default=DEFAULTS.batch_size, help="frames per training step")
    parser.add_argument("--epochs", type=int, default=DEFAULTS.max_epochs, help="maximum epochs")
    parser.add_argument(
        "--lr-schedule",
        choices=LR_SCHEDULES,
        default=DEFAULTS.lr_schedule,
        help="plateau (the paper's): drop the rate by --plateau-factor when validation stalls; cosine: from the "
        "initial rate down to 0 by the last step of --epochs along half a cosine (the plateau options then do "
        "nothing)",
    )
    parser.add_argument(
        "--plateau-factor",
        type=float,
        default=DEFAULTS.plateau_factor,
        help="ReduceLROnPlateau factor on validation loss",
    )
    parser.add_argument(
        "--plateau-patience",
        type=int,
        default=DEFAULTS.plateau_patience,
        help="epochs without a better validation loss before the learning rate drops by --plateau-factor",
    )
    parser.add_argument(
        "--early-stopping-patience",
        type=int,
        default=DEFAULTS.early_stopping_patience,
        help="epochs without a better validation loss before training stops",
    )
    parser.add_argument(
        "--keep",
        dest="keep_weights",
        choices=list(KEEP_WEIGHTS_CHOICES),
        default=DEFAULTS.keep_weights,
        help="which weights the run keeps: 'best' = the epoch with the lowest validation loss (the "
        "paper's; default), 'last' = the final epoch (a small validation split is a noisy "
        "guide to closed-loop driving)",
    )
    parser.add_argument(
        "--keep-epochs",
        type=int,
        default=DEFAULTS.keep_epochs,
        metavar="N",
        help="also keep the weights after each of the last N epochs, as RUN/epochs/epoch-NN.safetensors "
        "(to drive or compare them; 0 = none)",
    )
    parser.add_argument(
        "--view-ray-weight",
        type=float,
        default=DEFAULTS.view_ray_weight,
        metavar="W",
        help="auxiliary target (beyond the paper; simulator data): a linear layer on the net's last "
        "hidden layer also predicts the free distance along 35 rays across the camera's view, "
        "and W times that MSE joins the loss; 0 = off (the paper's training)",
    )
    parser.add_argument(
        "--turn-weight",
        type=float,
        default=DEFAULTS.turn_weight_per_radps,
        metavar="K",
        help="weigh each training sample by 1 + K x |angular velocity label| in rad/s (beyond the "
        "paper: sharp turns are rare, and a plain MSE learns to under-steer); 0 = plain MSE",
    )
    parser.add_argument(
        "--turn-classes",
        type=turn_classes_option,
        default="none",
        metavar="none|data|RATES",
        help="the net's output layer (beyond the paper): 'none' = one unit, the regression on angular "
        "velocity (the paper's); 'data' = one logit per distinct training label (a teleoperator's or "
        "the simulated demonstrator's few discrete turn rates), trained by cross-entropy, and the most "
        "likely rate drives; or the rates themselves, e.g. -0.5,-0.15,0,0.15,0.5 (labels go to the "
        "nearest). A regression averages two ways past an obstacle into straight ahead; a choice of "
        "rate picks one of them",
    )
    parser.add_argument(
        "--turn-label-sigma",
        type=float,
        default=DEFAULTS.turn_label_sigma_radps,
        metavar="RADPS",
        help="with turn classes: train on soft targets, each rate weighted by exp(-(rate - label)^2 / "
        "2 RADPS^2) (the rates near the label share its weight, so a near miss costs less than a far "
        "one); 0 = the label's nearest rate only",
    )
    parser.add_argument("--weight-decay", type=float, default=DEFAULTS.weight_decay, help="Adam's L2 weight decay")
    parser.add_argument(
        "--weight-ema",
        type=float,
        default=DEFAULTS.weight_ema,
        metavar="DECAY",
        help="validate and keep an exponential moving average of the weights and BatchNorm statistics, "
        "updated after every step with this decay (0.998 averages over about 500 steps; 0 = off, the paper's)",
    )
    parser.add_argument("--lr-grid", type=float, nargs="+", default=paper.LR_GRID, help="rates the grid search tries")
    parser.add_argument(
        "--lr-search-epochs", type=int, default=DEFAULTS.lr_search_epochs, help="epochs per rate in the grid search"
    )
    parser.add_argument("--seed", type=int, default=DEFAULTS.seed, help="weight init and shuffling")
    parser.add_argument("--split-seed", type=int, default=DEFAULTS.split_seed, help="train/val/test split by episode")
    parser.add_argument(
        "--val-fraction", type=float, default=DEFAULTS.val_fraction, help="share of episodes held out for validation"
    )
    parser.add_argument(
        "--test-fraction",
        type=float,
        default=DEFAULTS.test_fraction,
        help="share of episodes held out for the test split",
    )
    parser.add_argument(
        "--loader-workers",
        type=int,
        default=DEFAULTS.num_workers,
        metavar="N",
        help="data loader processes when streaming the data from disk",
    )
    deprecated_alias(parser, "--workers", "--loader-workers", dest="loader_workers", type=int, metavar="N")
    parser.add_argument(
        "--data-in-memory",
        default=DEFAULTS.in_memory,
        choices=list(IN_MEMORY_CHOICES),
        help="preprocess every frame once and train from RAM (no per-sample loading); "
        "auto: when the preprocessed frames take at most 4 GiB and a quarter of the free memory",
    )
    parser.add_argument(
        "--frame-cache",
        default=DEFAULTS.frame_cache,
        metavar="DIR",
        help="when training from memory, keep each episode's preprocessed frames in DIR, so that later runs "
        "on the same episodes and input size read them instead of preprocessing again (about 16 B a pixel); "
        "a re-recorded episode is preprocessed anew",
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=DEFAULTS.threads,
        help="torch threads for training (0: all cores); 1 is fastest for small nets on a shared CPU",
    )
    parser.add_argument("--accelerator", default=DEFAULTS.accelerator, help="cpu, gpu, or auto")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_logger_flag(parser)


def add_logger_flag(parser) -> None:
    """`--logger`, for every command that trains (reproduce too)."""
    parser.add_argument(
        "--logger",
        choices=list(LOGGER_CHOICES),
        default=DEFAULTS.logger,
        help="also log every epoch (losses, learning rate, NetGated's mean gate weights) to logs/ in each "
        "run's directory while it trains: 'csv' (metrics.csv) or 'tensorboard' (tensorboard --logdir OUT)",
    )


def config_from_args(args, **fixed) -> TrainConfig:
    values = dict(
        model=getattr(args, "model", DEFAULTS.model),
        data_dir=args.data,
        out_dir=getattr(args, "out", ""),
        model_overrides=args.model_config,
        input_hw=tuple(args.input_hw),
        max_depth_m=args.max_depth_m,
        depth_encoding=args.depth_encoding,
        depth_resize=args.depth_resize,
        modality=getattr(args, "modality", "fused"),
        modality_dropout=args.modality_dropout,
        mirror_augment=args.mirror,
        color_jitter=args.color_jitter,
        color_shuffle=args.color_shuffle,
        lr=getattr(args, "lr", DEFAULTS.lr),
        lr_grid=tuple(args.lr_grid),
        lr_search_epochs=args.lr_search_epochs,
        batch_size=args.batch_size,
        max_epochs=args.epochs,
        lr_schedule=args.lr_schedule,
        plateau_factor=args.plateau_factor,
        plateau_patience=args.plateau_patience,
        early_stopping_patience=args.early_stopping_patience,
        keep_weights=args.keep_weights,
        keep_epochs=args.keep_epochs,
        view_ray_weight=args.view_ray_weight,
        turn_weight_per_radps=args.turn_weight,
        turn_classes=args.turn_classes,
        turn_label_sigma_radps=args.turn_label_sigma,
        weight_decay=args.weight_decay,
        weight_ema=args.weight_ema,
        seed=args.seed,
        split_seed=args.split_seed,
        val_fraction=args.val_fraction,
        test_fraction=args.test_fraction,
        num_workers=args.loader_workers,
        in_memory=args.data_in_memory,
        frame_cache=args.frame_cache,
        threads=args.threads,
        accelerator=args.accelerator,
        progress=not args.no_progress,
        logger=args.logger,
    )
    values.update(fixed)
    if values["depth_encoding"] == "floor":
        values["floor_cut_m"] = floor_cuts(args, values)
    elif args.camera_height_m is not None or args.camera_pitch_deg is not None:
        raise UserError("--camera-height-m and --camera-pitch-deg are for --depth-encoding floor")
    config = TrainConfig(**values).validate()
    if config.out_dir:
        checks.output_directory(config.out_dir, inputs=[config.data_dir])
    return config


def floor_cuts(args, values: dict) -> tuple[float, ...]:
    """The "floor" encoding's cuts for the data's frames: the first episode's intrinsics, and the mount from
    the flags or else from the simulator recording."""
    from fusionnav.data.episodes import list_episodes
    from fusionnav.sim.record import recorded_camera

    meta = list_episodes(args.data)[0].meta
    if meta.intrinsics is None:
        raise UserError(f"--depth-encoding floor needs the camera's intrinsics, and {args.data}'s episodes hold none")
    camera = recorded_camera(args.data)
    height_m = args.camera_height_m if args.camera_height_m is not None else camera and camera.height_m
    pitch_deg = args.camera_pitch_deg if args.camera_pitch_deg is not None else camera and camera.pitch_down_deg
    if height_m is None or pitch_deg is None:
        raise UserError(
            f"--depth-encoding floor needs the camera's mount, and {args.data} is no simulator recording to read it "
            "from: pass --camera-height-m and --camera-pitch-deg"
        )
    checks.number(height_m, "--camera-height-m", low=FLOOR_CLEARANCE_M, low_open=True)
    checks.number(pitch_deg, "--camera-pitch-deg", low=-90, high=90)
    return floor_cut_rows_m(
        values["input_hw"][0],
        meta.color_shape[0],
        meta.intrinsics.fy,
        meta.intrinsics.cy,
        height_m,
        pitch_deg,
        values["max_depth_m"],
        values["depth_resize"],
    )


def register(subparsers, formatter_class) -> None:
    _add_models_command(subparsers, formatter_class)
    search = subparsers.add_parser(
        "lr-search",
        formatter_class=formatter_class,
        help="the paper's initial learning-rate grid search (Table 1)",
        description="Train a fresh net for a few epochs at each rate of the grid; the lowest final training "
        "loss wins, as in the paper. Writes RUN/lr_search.{json,csv,md}; an interrupted search resumes.",
    )
    search.add_argument("--out", required=True, help="output directory")
    add_training_flags(search)
    search.set_defaults(func=run_lr_search_command)

    train = subparsers.add_parser(
        "train",
        formatter_class=formatter_class,
        help="train one net (MSE, Adam, plateau schedule, early stop)",
        description="Train by imitation on a dataset split by episode. The learning rate drops by --plateau-factor "
        "after --plateau-patience epochs without validation improvement; training stops after "
        "--early-stopping-patience. The best weights (or with --keep last, the final epoch's) go to RUN/model.safetensors with RUN/config.json, "
        "curves to RUN/loss_curve.{csv,png}. Rerun with the same --out and settings to resume an interrupted "
        "run after its last finished epoch (--epochs, --loader-workers, --threads, --data-in-memory, --frame-cache, --logger may change).",
    )
    train.add_argument("--out", required=True, help="run directory")
    train.add_argument(
        "--overwrite",
        action="store_true",
        help="discard the run that --out holds (finished or not) and train anew with these settings",
    )
    train.add_argument(
        "--lr",
        type=_learning_rate,
        default=DEFAULTS.lr,
        help="initial learning rate, or 'auto' to run the grid search first",
    )
    add_training_flags(train)
    train.set_defaults(func=run_train_command)

    ablate = subparsers.add_parser(
        "ablate",
        formatter_class=formatter_class,
        help="single-modality ablation of the nets (Table 3)",
        description="Retrain each net on color only and on depth only (the other input zeroed), evaluate each on "
        "the test split, and write OUT/table3.{json,md}.",
    )
    ablate.add_argument(
        "--models", nargs="+", default=list(MODEL_NAMES), choices=list(MODEL_NAMES), help="nets to ablate"
    )
    ablate.add_argument("--out", required=True, help="output directory (one run per net and modality)")
    ablate.add_argument(
        "--lr", type=_learning_rate, default=DEFAULTS.lr, help="learning rate for every net and modality"
    )
    add_training_flags(ablate, with_model=False, with_modality=False)
    ablate.set_defaults(func=run_ablate_command)


def _add_models_command(subparsers, formatter_class) -> None:
    parser = subparsers.add_parser(
        "models",
        help="list the networks with input shapes and parameter counts",
        description="List NetEmb, NetConEmb and NetGated at the reference sizes (docs/networks.md in the repository) "
        "or at another input size.",
        formatter_class=formatter_class,
    )
    parser.add_argument(
        "--input-hw", type=int, nargs=2, default=(90, 160), metavar=("H", "W"), help="input height and width in pixels"
    )
    parser.set_defaults(func=run_models_command)


def run_models_command(args) -> int:
    from fusionnav.models import MODELS, build_model, count_trainable_parameters, make_config

    height, width = checks.sizes(args.input_hw, "--input-hw H W", length=2)
    parameters = {  # every net is built before the first line, so a bad size prints nothing but its error
        name: count_trainable_parameters(build_model(make_config(name, input_hw=(height, width)))) for name in MODELS
    }
    print(f"{'model':<10} {'color input':<12} {'depth input':<12} {'trainable parameters':>21}  fusion")
    for name, spec in MODELS.items():
        print(
            f"{name:<10} {f'3x{height}x{width}':<12} {f'1x{height}x{width}':<12} "
            f"{parameters[name]:>21,}  {spec.summary}"
        )
    return 0


def run_lr_search_command(args) -> int:
    from fusionnav.train.lr_search import run_lr_search

    result = run_lr_search(config_from_args(args), args.out)
    print((Path(args.out) / "lr_search.md").read_text())
    print(f"best initial learning rate: {result.best_lr:g}")
    return 0


def run_train_command(args) -> int:
    from fusionnav.train.trainer import train_model

    run_dir = train_model(config_from_args(args), overwrite=args.overwrite)
    from fusionnav.train.run_config import RunConfig

    summary = RunConfig.read(run_dir)
    print(
        f"{run_dir}: best val loss {summary.best_val_loss:.6g} at epoch {summary.best_epoch} "
        f"of {summary.epochs_run}; weights in {run_dir / 'model.safetensors'}"
    )
    return 0


def run_ablate_command(args) -> int:
    from fusionnav.evaluate.ablation import run_ablation

    run_ablation(config_from_args(args), args.models, args.out)
    print((Path(args.out) / "table3.md").read_text())
    return 0
