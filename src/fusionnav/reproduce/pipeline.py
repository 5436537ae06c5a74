"""The paper's study end to end, as resumable stages that each leave files in the study directory.

DIR/profile.json               the profile that made this directory (a rerun must match it)
DIR/stages/<stage>.json        written when a stage finishes: rerunning skips it
DIR/data/                      demonstrations (episodes)
DIR/lr_search/<net>/           Table 1 rows
DIR/runs/<net>[-color|-depth|-dropout]/   trained runs (onnx/: the export trials drive on ONNX Runtime)
DIR/tables/                    Table 1, 2, 3 as JSON and Markdown
DIR/trials/<run>/<family>-<modality>/     closed-loop trials (results, path plots, failure classes)
DIR/trials-full/<net>/<family>-fused/     the same in each family's full-length default worlds
DIR/dagger/                    DAgger rounds: data-round-<k>/, <net>-round-<k>/, trials/<run>/
DIR/latency.json               control latency per net
DIR/report.md + DIR/figures/   the report
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, is_dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fusionnav import checks
from fusionnav.atomic import write_json_atomic
from fusionnav.data.episodes import link_dataset
from fusionnav.errors import UserError
from fusionnav.evaluate.metrics import evaluate_run, table2_markdown, write_table
from fusionnav.modalities import MODALITIES
from fusionnav.parallel import child_environment, run_side_by_side
from fusionnav.reproduce.profiles import NETS, Profile
from fusionnav.train.config import parse_turn_classes
from fusionnav.train.lr_search import STATE_FILE, read_state
from fusionnav.train.run_config import CONFIG_FILE, RunConfig
from fusionnav.train.trainer import TrainConfig, train_model

log = logging.getLogger("fusionnav.reproduce")


@dataclass
class Study:
    profile: Profile
    out_dir: Path
    progress: bool = True
    logger: str = "none"  # TrainConfig.logger of every run and grid search

    @property
    def data_dir(self) -> Path:
        return self.out_dir / "data"

    def run_dir(self, net: str, variant: str = "") -> Path:
        return self.out_dir / "runs" / (f"{net}-{variant}" if variant else net)

    @property
    def turn_classes(self) -> tuple[float, ...] | str:
        try:
            return parse_turn_classes(self.profile.train.turn_classes)
        except ValueError as err:
            raise UserError(f"train.turn_classes: {err}") from None

    def train_config(self, net: str, out_dir: Path, **overrides) -> TrainConfig:
        p = self.profile
        sizes = dict(p.nets.sizes)
        if net == "netconemb":
            sizes["fusion_dims"] = list(p.nets.netconemb_fusion_dims)
        values = dict(
            model=net,
            data_dir=str(self.data_dir),
            out_dir=str(out_dir),
            model_overrides=sizes,
            input_hw=tuple(p.nets.input_hw),
            batch_size=p.train.batch_size,
            max_epochs=p.train.max_epochs,
            lr_grid=tuple(p.train.lr_grid),
            lr_search_epochs=p.train.lr_search_epochs,
            lr_schedule=p.train.lr_schedule,
            plateau_patience=p.train.plateau_patience,
            mirror_augment=p.train.mirror_augment,
            color_jitter=p.train.color_jitter,
            color_shuffle=p.train.color_shuffle,
            weight_ema=p.train.weight_ema,
            early_stopping_patience=p.train.early_stopping_patience,
            keep_weights=p.train.keep_weights,
            view_ray_weight=p.train.view_ray_weight,
            depth_encoding=p.train.depth_encoding,
            depth_resize=p.train.depth_resize,
            floor_cut_m=_camera(self).floor_cut_rows_m(
                p.nets.input_hw[0], TrainConfig.max_depth_m, p.train.depth_resize
            )
            if p.train.depth_encoding == "floor"
            else (),
            turn_weight_per_radps=p.train.turn_weight_per_radps,
            turn_classes=self.turn_classes,
            turn_label_sigma_radps=p.train.turn_label_sigma_radps,
            num_workers=p.train.workers,
            frame_cache=str(self.out_dir / "frame_cache"),  # the study's runs preprocess each episode once
            threads=p.train.threads,
            progress=self.progress and p.train.parallel <= 1,
            logger=self.logger,
        )  # side-by-side runs would mix their bars
        values.update(overrides)
        return TrainConfig(**values)

    def processes(self, runs: int) -> int:
        """Training processes for `runs` independent runs: `train.parallel`, and one more when the runs
        do not share out evenly. Three one-thread runs on two cores keep 96-98 % of two runs'
        throughput (measured on the 2-core host), where a lone last run would leave a core idle."""
        parallel = self.profile.train.parallel
        return parallel + 1 if parallel > 1 and runs > parallel and runs % parallel else parallel

    def train_runs(self, configs: list[TrainConfig], what: str) -> None:
        """Train independent runs, `processes(runs to train)` at a time. Finished runs are checked and
        skipped by `train_model` here, so no process starts just to skip one."""
        finished = [c for c in configs if _finished(Path(c.out_dir))]
        for config in finished:
            train_model(config)
        todo = [c for c in configs if c not in finished]
        parallel = self.processes(len(todo))
        bar = tqdm(total=len(todo), unit="run", desc=what, disable=not self.progress or parallel <= 1 or not todo)
        for config, run in run_side_by_side(train_model, todo, parallel):
            summary = RunConfig.read(run)
            bar.write(
                f"{run.name}: best val loss {summary.best_val_loss:.6g} at epoch {summary.best_epoch} "
                f"of {summary.epochs_run}"
            )
            bar.update()
        bar.close()

    def best_lr(self, net: str) -> float:
        path = self.out_dir / "lr_search" / net / STATE_FILE
        state = read_state(path)
        if "best_lr" not in state:
            raise UserError(
                f"{path} holds no best_lr; delete {self.out_dir / 'stages' / 'lr_search.json'} to search again"
            )
        return state["best_lr"]

    def trial_runs(self) -> list[tuple[str, str, tuple[str, ...]]]:
        """(label, run directory name, inputs it is driven with) of every net that goes into closed-loop trials."""
        t = self.profile.trials
        return [(net, net, t.modalities) for net in NETS] + [
            (f"{net}+dropout", f"{net}-dropout", t.dropout_modalities) for net in NETS
        ]


def _finished(run_dir: Path) -> bool:
    return (run_dir / CONFIG_FILE).exists() and RunConfig.read(run_dir).complete


# ---- stages -------------------------------------------------------------------------------------


def stage_record(study: Study) -> dict:
    from fusionnav.sim.record import record_dataset

    p = study.profile.record
    summary = record_dataset(
        study.data_dir,
        family="known",
        episodes=p.episodes,
        seed_start=p.seed_start,
        workers=p.workers,
        world=study.profile.worlds.get("known"),
        camera=_camera(study),
        demonstrator=p.demonstrator(),
        progress=study.progress,
    )
    return {
        "episodes": len(summary.episodes),
        "frames": summary.frames,
        "outcomes": summary.outcomes,
        "seconds": round(summary.seconds, 1),
    }


def _camera(study: Study):
    from fusionnav.sim.camera import CameraParams

    record = study.profile.record
    height, width = record.camera_hw
    return CameraParams(
        width=width, height=height, pitch_down_deg=record.camera_pitch_deg, height_m=record.camera_height_m
    )


def stage_lr_search(study: Study) -> dict:
    from fusionnav.train.lr_search import run_lr_search

    rows = {}
    for net in NETS:
        out = study.out_dir / "lr_search" / net
        config = study.train_config(net, out)
        result = run_lr_search(config, out, processes=study.processes(len(config.lr_grid)))
        state = read_state(out / STATE_FILE)
        write_json_atomic(out / STATE_FILE, {**state, "best_lr": result.best_lr})
        rows[net] = {
            "train_loss_by_lr": {f"{lr:g}": v for lr, v in result.train_loss_by_lr.items()},
            "best_lr": result.best_lr,
        }
    (study.out_dir / "tables").mkdir(parents=True, exist_ok=True)
    write_json_atomic(study.out_dir / "tables" / "table1.json", rows)
    return rows


def stage_train(study: Study) -> dict:
    """The three nets and, in the same pool, their modality-dropout twins: six runs share out over two
    processes, where three would leave a core idle or oversubscribed."""
    configs = [study.train_config(net, study.run_dir(net), lr=study.best_lr(net)) for net in NETS]
    study.train_runs(configs + _dropout_configs(study), "training")
    return {net: _run_summary(study.run_dir(net)) for net in NETS}


def _dropout_configs(study: Study) -> list[TrainConfig]:
    dropout = study.profile.train.modality_dropout
    return [
        study.train_config(net, study.run_dir(net, "dropout"), lr=study.best_lr(net), modality_dropout=dropout)
        for net in NETS
    ]


def stage_evaluate(study: Study) -> dict:
    rows = [evaluate_run(study.run_dir(net), study.data_dir, progress=study.progress) for net in NETS]
    write_table(rows, study.out_dir / "tables", "table2", table2_markdown(rows, with_paper=True))
    return {"rows": rows}


def stage_ablate(study: Study) -> dict:
    """The single-modality nets of Table 3, trained in one pool with DAgger round 1's net when its
    episodes are ready (`stage_dagger_data`): seven runs keep both cores busy, where the DAgger
    stage's lone training run would leave one idle."""
    from fusionnav.evaluate.ablation import ABLATION_MODALITIES, ablate

    configs = [
        study.train_config(net, study.run_dir(net, modality), lr=study.best_lr(net), modality=modality)
        for net in NETS
        for modality in ABLATION_MODALITIES
    ]
    beside = [_dagger_config(study, 1)] if _round_1_summary(study) else []
    rows = ablate(
        configs,
        study.out_dir / "tables",
        # the fused DAgger run first: the longest run started last would finish alone
        lambda todo: study.train_runs(
            beside + todo, "single-modality training" + (" and DAgger round 1" * bool(beside))
        ),
        with_paper=True,
        progress=study.progress,
    )
    return {"rows": rows}


def stage_train_dropout(study: Study) -> dict:
    """The modality-dropout nets' offline metrics per input (the train stage trains them; a study
    directory from before that trains them here)."""
    study.train_runs(_dropout_configs(study), "modality-dropout training")
    results = {}
    for net in NETS:
        run = study.run_dir(net, "dropout")
        results[net] = {
            **_run_summary(run),
            "offline": {
                modality: evaluate_run(run, study.data_dir, modality=modality, progress=study.progress)
                for modality in MODALITIES
            },
        }
    return results


def _trial_cell(task: tuple) -> dict:
    """One net x family x modality cell of closed-loop trials (run in a worker process)."""
    from fusionnav.policy import set_torch_threads
    from fusionnav.sim.trials import run_trials

    make_policy, out_dir, family, modality, trials, seed_start, world, camera, label, progress = task
    set_torch_threads(1)
    summary = run_trials(
        make_policy(),
        family=family,
        trials=trials,
        seed_start=seed_start,
        modality=modality,
        out_dir=out_dir,
        world=world,
        camera=camera,
        policy_name=label,
        progress=progress,
    )
    return {"line": f"{summary.line()}; {summary.failures_line()}"}


def stage_navigate(study: Study) -> dict:
    p = study.profile.trials
    camera = _camera(study)
    cells = [
        (label, run_name, family, modality, study.out_dir / "trials" / run_name / f"{family}-{modality}")
        for label, run_name, modalities in study.trial_runs()
        for family in p.families
        for modality in modalities
    ]
    todo = [cell for cell in cells if not (cell[4] / "trials.json").exists()]  # finished cells survive a crash
    runs = sorted({run_name for _, run_name, *_ in todo})
    _prepare_trial_policies(study, [study.out_dir / "runs" / name for name in runs], camera)
    policies = {name: _trial_policy(study, study.out_dir / "runs" / name, camera) for name in runs}
    tasks = [
        (
            policies[run_name],
            out,
            family,
            modality,
            p.per_cell,
            p.seed_start,
            study.profile.worlds.get(family),
            camera,
            label,
            False,
        )
        for label, run_name, family, modality, out in todo
    ]
    return {"cells": _run_trial_cells(study, tasks, cells, "closed-loop trials")}


def stage_navigate_full(study: Study) -> dict:
    """Every net, fused, in each family's default full-length worlds (what `fusionnav navigate` gives
    without --world-param): the quick profile's short worlds are not all a user's robot will meet."""
    p = study.profile.trials
    if p.full_length_trials < 1:
        return {"cells": []}
    camera = _camera(study)
    tasks, cells, policies = [], [], {}
    for net in NETS:
        for family in p.families:
            out = study.out_dir / "trials-full" / net / f"{family}-fused"
            cells.append((net, net, family, "fused", out))
            if not (out / "trials.json").exists():
                if net not in policies:  # one check of the run's export, not one per cell
                    policies[net] = _trial_policy(study, study.run_dir(net), camera)
                tasks.append(
                    (
                        policies[net],
                        out,
                        family,
                        "fused",
                        p.full_length_trials,
                        p.seed_start,
                        None,
                        camera,
                        net,
                        False,
                    )
                )
    return {"cells": _run_trial_cells(study, tasks, cells, "full-length trials")}


def stage_navigate_demonstrator(study: Study) -> dict:
    """The demonstrator that labelled the study's data (noise off) in the same worlds as the nets: the
    yardstick for their success and for how close they pass things. It steers by the world's
    geometry, so its trials drive without rendering, here in this process (seconds a cell)."""
    from fusionnav.sim.demonstrator import DemonstratorParams, DemonstratorPolicy
    from fusionnav.sim.record import recorded_demonstrator
    from fusionnav.sim.trials import run_trials

    p = study.profile.trials
    labeller = recorded_demonstrator(study.data_dir)
    if labeller is None:
        log.warning(
            f"fusionnav: warning: {study.data_dir} does not say which demonstrator labelled it; the default one drives"
        )
    policy = DemonstratorPolicy(labeller or DemonstratorParams())
    world_sets = [("profile", p.per_cell)] + ([("full-length", p.full_length_trials)] if p.full_length_trials else [])
    cells, worlds_of_cells = [], []
    for worlds, trials in world_sets:
        for family in p.families:
            out = study.out_dir / "trials-demonstrator" / f"{family}-{worlds}"
            cells.append(("demonstrator", "demonstrator", family, "fused", out))
            worlds_of_cells.append(worlds)
            if not (out / "trials.json").exists():
                world = study.profile.worlds.get(family) if worlds == "profile" else None
                summary = run_trials(
                    policy,
                    family,
                    trials,
                    p.seed_start,
                    out_dir=out,
                    world=world,
                    camera=_camera(study),
                    progress=False,
                )
                log.info(f"{summary.line()}; {summary.failures_line()}")
    rows = _cell_rows(study, cells)
    return {
        "demonstrator": policy.params.to_json(),
        "cells": [{**row, "worlds": worlds} for row, worlds in zip(rows, worlds_of_cells)],
    }


def _prepare_trial_policy(task: tuple) -> None:
    """Export one run for its trials (run in a worker process; `_trial_policy` then finds the export)."""
    study, run_dir, camera = task
    _trial_policy(study, run_dir, camera)


def _prepare_trial_policies(study: Study, run_dirs: list[Path], camera) -> None:
    """The runs' trial exports, `trials.workers` at a time: one export takes about 10 s of one core."""
    if study.profile.trials.backend != "torch" and len(run_dirs) > 1:
        for _ in run_side_by_side(
            _prepare_trial_policy, [(study, run, camera) for run in run_dirs], study.profile.trials.workers
        ):
            pass


def _trial_policy(study: Study, run_dir: Path, camera, modality: str | None = None):
    """`make_policy()` of a run's trials on `trials.backend`, one inference thread (the cells share
    the cores); on ONNX Runtime the run is exported here, once, before the cells that drive it start."""
    from fusionnav.export.trial_policy import trial_policy_maker

    backend = study.profile.trials.backend
    return trial_policy_maker(run_dir, (camera.height, camera.width), modality, backend, threads=1)


def _run_trial_cells(study: Study, tasks: list[tuple], cells: list[tuple], what: str) -> list[dict]:
    """Run the unfinished cells' trials (`trials.workers` cells side by side) and collect every cell's row."""
    p = study.profile.trials
    if tasks:
        bar = tqdm(total=len(tasks), unit="cell", desc=what, disable=not study.progress)
        with child_environment(LP_NUM_THREADS="1"):  # one Mesa thread per renderer: the workers share the cores
            for _, result in run_side_by_side(_trial_cell, tasks, p.workers):
                bar.write(result["line"])
                bar.update()
        bar.close()
    return _cell_rows(study, cells)


def _cell_rows(study: Study, cells: list[tuple]) -> list[dict]:
    """Every cell's row for the report, from its trials.json."""
    rows = []
    for label, run_name, family, modality, out in cells:
        summary = checks.read_json(out / "trials.json", "trial results")
        rows.append(
            {
                "net": label,
                "run": run_name,
                "family": family,
                "modality": modality,
                "successes": summary["successes"],
                "trials": summary["trials"],
                "success_rate": summary["success_rate"],
                "ci95": summary["ci95"],
                "collisions": summary["collisions"],
                "timeouts": summary["timeouts"],
                "failures": summary.get("failures"),  # absent in trial files from before failures were classified
                "side_on": summary.get("side_on"),  # absent in trial files from before contacts were located
                "obstacle_kinds": summary.get("obstacle_kinds"),  # absent in files from before kinds were named
                "closest_approach_m": summary.get("closest_approach_m"),  # absent in files from before clearances
                "plot": str((out / "paths.png").relative_to(study.out_dir)),
            }
        )
    return rows


def _dagger_round_data(study: Study, k: int) -> Path:
    return study.out_dir / "dagger" / f"data-round-{k}"


def _dagger_config(study: Study, k: int) -> TrainConfig:
    """DAgger round k's net: trained like the base net, on round k's aggregated data."""
    net = study.profile.dagger.net
    run = study.out_dir / "dagger" / f"{net}-round-{k}"
    return study.train_config(net, run, lr=study.best_lr(net), data_dir=str(_dagger_round_data(study, k)))


def _round_1_summary(study: Study) -> str | None:
    """The summary line of round 1's episodes when their own stage aggregated them (`stage_dagger_data`);
    None before it, with no DAgger rounds, or in a study directory from before that stage."""
    marker = study.out_dir / "stages" / "dagger_data.json"
    return checks.read_json(marker, "stage marker")["result"].get("summary") if marker.exists() else None


def _aggregate_round(study: Study, k: int, previous: tuple[str, Path]) -> str:
    """Round k's data: round k-1's (hard links) plus episodes driven by the previous round's net
    (`previous`: label, run) and labelled by the demonstrator; returns their summary line."""
    from fusionnav.sim.dagger import aggregate, summarize

    d = study.profile.dagger
    source = study.data_dir if k == 1 else _dagger_round_data(study, k - 1)
    round_data = _dagger_round_data(study, k)
    if not round_data.exists():
        link_dataset(source, round_data)
    episodes = aggregate(
        _trial_policy(study, previous[1], _camera(study))(),
        round_data,
        "known",
        d.episodes_per_round,
        d.seed_start + (k - 1) * d.episodes_per_round,
        d.beta,
        study.profile.worlds.get("known"),
        _camera(study),
        policy_name=f"{d.net} ({previous[0]})",
        progress=study.progress,
        expert=study.profile.record.demonstrator(),  # (its noise injection off)
    )
    return summarize(episodes)


def stage_dagger_data(study: Study) -> dict:
    """Beyond the paper: DAgger round 1's episodes, driven by the base net and labelled by the
    demonstrator, ahead of the ablation stage, which trains round 1's net beside its own."""
    d = study.profile.dagger  # its net was checked with the profile, before any stage
    if d.rounds < 1:
        return {}
    return {"summary": _aggregate_round(study, 1, ("demonstrations only", study.run_dir(d.net)))}


def stage_dagger(study: Study) -> dict:
    """Beyond the paper: DAgger rounds for one net. Round k's data is round k-1's (demonstrations
    at first; hard links, not copies) plus episodes driven by round k-1's net and labelled by the
    demonstrator; each round's net is trained like the base net and every net drives the same
    known-family worlds, compared with the base net world by world (McNemar's exact test). Nets
    drive on the backend trials use (`_trial_policy`)."""
    from fusionnav.sim.trials import paired_comparison, run_trials_in_processes, successes_by_seed

    d, p = study.profile.dagger, study.profile
    if d.rounds < 1:
        return {"net": d.net, "rows": []}
    runs, rounds = [("demonstrations only", study.run_dir(d.net))], []
    for k in range(1, d.rounds + 1):
        aggregated = _round_1_summary(study) if k == 1 else None  # before the ablation stage
        rounds.append(aggregated or _aggregate_round(study, k, runs[-1]))
        config = _dagger_config(study, k)
        study.train_runs([config], f"DAgger round {k} training")  # round 1's was trained beside the ablation
        runs.append((f"DAgger round {k}", Path(config.out_dir)))
    rows, by_seed = [], []
    for label, run in runs:
        out = study.out_dir / "dagger" / "trials" / run.name
        if (
            run == study.run_dir(d.net)
            and d.trials == p.trials.per_cell
            and "known" in p.trials.families
            and "fused" in p.trials.modalities
        ):
            out = study.out_dir / "trials" / d.net / "known-fused"  # the same net on the same worlds: trials done
        if not (out / "trials.json").exists():
            run_trials_in_processes(
                _trial_policy(study, run, _camera(study), "fused"),
                p.trials.workers,
                "known",
                d.trials,
                p.trials.seed_start,
                "fused",
                out,
                p.worlds.get("known"),
                _camera(study),
                policy_name=f"{d.net} ({label})",
                progress=study.progress,
            )
        trials = checks.read_json(out / "trials.json", "trial results")
        config = RunConfig.read(run)
        rows.append(
            {
                "label": label,
                "run": str(run.relative_to(study.out_dir)),
                "successes": trials["successes"],
                "trials": trials["trials"],
                "ci95": trials["ci95"],
                "collisions": trials["collisions"],
                "frames": sum(config.data.frames.values()),
                "plot": str((out / "paths.png").relative_to(study.out_dir)),
            }
        )
        by_seed.append(successes_by_seed(trials))
    for row, successes in zip(rows[1:], by_seed[1:]):
        row["only_this"], row["only_base"], row["mcnemar_p"] = paired_comparison(successes, by_seed[0])
    return {"net": d.net, "rows": rows, "rounds": rounds}


def stage_latency(study: Study) -> dict:
    """Per net: time from raw frames to angular velocity (preprocess + forward), batch 1, this CPU."""
    import torch

    from fusionnav.data.dataset import FrameDataset
    from fusionnav.policy import load_policy

    results = {}
    for net in NETS:
        policy = load_policy(study.run_dir(net))
        dataset = FrameDataset(study.data_dir, policy.run_config.data.episodes("test"), policy.input_config)
        frames = [
            dataset.raw_frame(i) for i in np.linspace(0, len(dataset) - 1, study.profile.latency_frames, dtype=int)
        ]
        policy(*frames[0])  # warm-up
        times_ms = []
        for color, depth, scale in frames:
            started = time.perf_counter()
            policy(color, depth, scale)
            times_ms.append(1e3 * (time.perf_counter() - started))
        results[net] = {
            "p50_ms": float(np.percentile(times_ms, 50)),
            "p99_ms": float(np.percentile(times_ms, 99)),
            "frames": len(times_ms),
            "torch_threads": torch.get_num_threads(),
            "parameters": policy.run_config.trainable_parameters,
        }
    write_json_atomic(study.out_dir / "latency.json", results)
    return results


def stage_report(study: Study) -> dict:
    from fusionnav.reproduce.report import write_report

    path = write_report(study)
    return {"report": str(path)}


def _run_summary(run: Path) -> dict:
    config = RunConfig.read(run).to_json()
    return {
        key: config[key]
        for key in (
            "best_epoch",
            "best_val_loss",
            "epochs_run",
            "stopped_early",
            "final_lr",
            "train_seconds",
            "trainable_parameters",
        )
    }


@dataclass(frozen=True)
class Stage:
    name: str
    title: str
    weight: float  # rough share of the study's time, for the estimate of time left
    run: Callable[[Study], dict]


STAGES = (
    Stage("record", "record demonstrations in the known family", 0.08, stage_record),
    Stage("lr_search", "learning-rate grid search per net (Table 1)", 0.12, stage_lr_search),
    Stage("train", "train NetEmb, NetConEmb, NetGated (Fig. 7) and their modality-dropout twins", 0.24, stage_train),
    Stage("evaluate", "test-split metrics (Table 2)", 0.01, stage_evaluate),
    Stage(
        "dagger_data", "DAgger round 1's episodes, driven by the base net (beyond the paper)", 0.03, stage_dagger_data
    ),
    Stage("ablate", "single-modality ablation (Table 3), DAgger round 1's net beside it", 0.2, stage_ablate),
    Stage("train_dropout", "the modality-dropout nets' offline metrics (beyond the paper)", 0.01, stage_train_dropout),
    Stage("navigate", "closed-loop trials: nets x modality x family", 0.33, stage_navigate),
    Stage("navigate_full", "closed-loop trials in full-length worlds: nets x family, fused", 0.15, stage_navigate_full),
    Stage(
        "navigate_demonstrator",
        "the demonstrator in the same worlds: the yardstick for success and clearance",
        0.01,
        stage_navigate_demonstrator,
    ),
    Stage("dagger", "DAgger rounds vs the demonstrations-only net (beyond the paper)", 0.12, stage_dagger),
    Stage("latency", "control latency per net", 0.01, stage_latency),
    Stage("report", "write the report", 0.01, stage_report),
)


def _format_minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f} min"


# settings that change only how fast a study runs, not what it computes: a resumed study may change them
HOW_FAST = ("record.workers", "train.workers", "train.parallel", "trials.workers")


def _flat(settings: dict, prefix: str = "") -> dict:
    """{'section.key': value} for a profile's nested JSON."""
    flat = {}
    for key, value in settings.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _setting_defaults() -> dict:
    """{'section.key': default} of every profile section's settings (a setting added later defaults to what
    studies did before it existed)."""
    sections = {f.name: asdict(f.default) for f in fields(Profile) if is_dataclass(f.default)}
    return _flat(json.loads(json.dumps(sections)))


def profile_differences(stored: dict, asked: dict) -> list[str]:
    """'key: stored -> asked' for every setting but those in HOW_FAST in which two profiles differ; a
    setting the stored profile does not hold (one added since) differs only where it is asked off its default."""
    if not isinstance(stored, dict):
        return ["profile.json: not a settings object"]
    before, after = _flat(stored), _flat(json.loads(json.dumps(asked)))
    defaults = _setting_defaults()
    for key in after.keys() - before.keys():
        if key in defaults and after[key] == defaults[key]:
            before[key] = after[key]
    return [
        f"{key}: {before.get(key)!r} -> {after.get(key)!r}"
        for key in sorted(before.keys() | after.keys(), key=lambda k: (k != "name", k))
        if key not in HOW_FAST and before.get(key) != after.get(key)
    ]


def _check_stage_marker(marker: Path) -> None:
    """A finished stage's marker must be whole; a corrupt one is refused rather than trusted."""
    done = checks.read_json(marker, "stage marker")
    if not isinstance(done.get("seconds"), (int, float)) or "result" not in done:
        raise UserError(f"stage marker {marker} is incomplete; delete it to run the stage again")


def run_study(profile: Profile, out_dir: str | Path, progress: bool = True, logger: str = "none") -> Path:
    """Run every unfinished stage, each training run and grid search logging to `logger`
    (TrainConfig.logger); return the report's path."""
    out_dir = checks.output_directory(out_dir, "--out")
    profile.validate()  # bad settings fail now, not after minutes of training
    study = Study(profile, out_dir, progress, logger)
    for net in NETS:  # and every net's training settings, as each stage will train it
        study.train_config(net, out_dir / "runs" / net).validate()
    profile_file = out_dir / "profile.json"
    if profile_file.exists():
        differences = profile_differences(checks.read_json(profile_file, "study profile"), profile.to_json())
        if differences:
            more = f" (and {len(differences) - 1} more)" if len(differences) > 1 else ""
            raise UserError(
                f"{out_dir} was made with different settings ({differences[0]}{more}); "
                "rerun with the same --profile and --set values, or use a new --out"
            )
    elif out_dir.exists() and any(out_dir.iterdir()):
        raise UserError(f"{out_dir} exists and is not a fusionnav study directory; use a new --out")
    (out_dir / "stages").mkdir(parents=True, exist_ok=True)
    write_json_atomic(profile_file, profile.to_json())
    # One torch thread everywhere: training shares the cores with a loader process and trials run
    # two processes; a second thread would only wait for a descheduled one at every layer.
    import torch

    torch.set_num_threads(1)
    started = time.perf_counter()
    weight_done = 0.0
    total_weight = sum(s.weight for s in STAGES)
    ran_a_stage = False
    for index, stage in enumerate(STAGES, 1):
        marker = out_dir / "stages" / f"{stage.name}.json"
        head = f"[{index}/{len(STAGES)}] {stage.title}"
        if marker.exists() and not (stage is STAGES[-1] and ran_a_stage):  # a stage that ran needs a new report
            _check_stage_marker(marker)
            log.info(f"{head}: done earlier, skipping")
            total_weight -= stage.weight
            continue
        ran_a_stage = True
        elapsed = time.perf_counter() - started
        eta = (
            f", about {_format_minutes(elapsed / weight_done * (total_weight - weight_done))} left"
            if weight_done
            else ""
        )
        log.info(f"{head} (elapsed {_format_minutes(elapsed)}{eta})")
        stage_started = time.perf_counter()
        result = stage.run(study)
        stage_seconds = time.perf_counter() - stage_started
        write_json_atomic(marker, {"seconds": round(stage_seconds, 1), "result": result})
        log.info(f"{head}: done in {_format_minutes(stage_seconds)}")
        weight_done += stage.weight
    log.info(f"study finished in {_format_minutes(time.perf_counter() - started)}; report: {out_dir / 'report.md'}")
    return out_dir / "report.md"
