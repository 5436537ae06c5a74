"""What makes the quick nets drive? Levers compared on the same worlds, McNemar's exact test per pair.

Each *arm* is one recipe (data, demonstrator, training); every arm records its own demonstrations
(cached by data settings), trains the quick profile's NetEmb (or another net) and drives the same
trial worlds of the tuning block (seeds from 1,000,000): the quick profile's short known and unknown
worlds and the known family's full-length default worlds. Paired results go to OUT/results.json and
a Markdown table to OUT/study.md.

    .venv/bin/python scripts/drive_study.py OUT                      # every arm in ARMS
    .venv/bin/python scripts/drive_study.py OUT --arms base delay0   # some arms
    .venv/bin/python scripts/drive_study.py OUT --trials 50 --full-trials 30

Arms are cached: a rerun skips finished recordings, trainings and trial cells.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import sys
import time
from functools import partial
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

BASE = dict(
    episodes=20,
    noise=0.04,
    reaction_delay_s=0.2,
    lookahead_m=0.5,
    turn_rates=None,
    record_seed_start=0,
    record_worlds="short",
    net="netemb",
    mirror=0.5,
    val_fraction=0.15,
    max_epochs=8,
    plateau=2,
    early_stop=3,
    batch_size=64,
    lr=3e-4,
    train_seed=0,
    sizes=None,
    input_hw=(45, 80),
    dagger_rounds=0,
    dagger_episodes=10,
    modality_dropout=0.0,
    noise_duration_s=(0.4, 1.4),
    centring_weight=None,
    demo=None,
    depth_encoding="depth",
    weights="best",
    view_ray_weight=0.0,
    turn_weight=0.0,
    dagger_worlds="short",
    command_gain=1.0,
    mirror_average=False,
    turn_decode="argmax",  # turn classes: "side_mean" picks a side by probability mass, then its expected rate;
    # "mirror_mean" averages the probabilities of the frame and of its mirror image
    logit_adjust=0.0,  # turn classes: the output bias lowered by this x log(the training labels' class prior)
    run_of=None,
    # runs (arm names with their suffixes, as trained) driven as one: the most likely rate of their mean
    # turn-class probabilities; no --suffix, and nothing else about how a net is driven
    ensemble_of=None,
    lr_schedule="plateau",
    weight_decay=0.0,
    color_jitter=0.0,
    weight_ema=0.0,
    color_shuffle=0.0,
    turn_label_sigma=0.0,
    depth_resize="nearest",
    keep_epochs=0,
    camera_pitch_deg=None,  # the camera's tilt below the horizon, recording and trials alike; None: CameraParams'
    camera_height_m=None,  # the lens's height above the floor, likewise
)
STUDY_SEED_START = 1_100_000  # the study's trial worlds, in the tuning block
BASELINE = "cls_cjit09"  # what study.md pools each lever against by default (the quick profile adds the 15° camera)
QUICK_SIZES = {"trunk_channels": [8, 16, 32, 32], "embed_dim": 128, "head_dims": [64, 32]}
SHORT_WORLDS = {
    "known": {"length_m": [5.0, 7.0], "turns": [0, 1]},
    "unknown": {"length_m": [5.0, 7.0], "turns": [1, 1]},
}
# the `fit` training: 15 epochs with no early stop or LR drop within them, the last epoch's weights, nearness depth
FIT = dict(max_epochs=15, early_stop=99, plateau=99, weights="last", depth_encoding="nearness")
TURN_CLASSES = [-0.5, -0.3, -0.15, -0.05, 0.0, 0.05, 0.15, 0.3, 0.5]  # the demonstrator's rates
CLASSES = {**FIT, "sizes": {**QUICK_SIZES, "turn_classes_radps": TURN_CLASSES}}  # the quick profile's recipe
RECIPE = {
    **CLASSES,
    "episodes": 60,
    "max_epochs": 10,
    "color_jitter": 0.9,
}  # its 60 x 10 with color jitter (cls_cjit09)
CONTINUOUS = tuple(round(x * 0.05, 2) for x in range(-10, 11))  # 21 rates, 0.05 rad/s apart

ARMS = {
    "base": {},
    "delay0": dict(reaction_delay_s=0.0),
    "nomirror": dict(mirror=0.0),
    "look08": dict(lookahead_m=0.8),
    "fine_rates": dict(turn_rates=CONTINUOUS),
    "ep60": dict(episodes=60),
    "epochs20": dict(max_epochs=20, early_stop=6, plateau=3, val_fraction=0.2),
    "noise10": dict(noise=0.10),
    "full60": dict(episodes=60, record_worlds="full"),
    "lr1e4": dict(lr=1e-4, max_epochs=12, early_stop=5, plateau=3),
    "corners": dict(record_worlds="short-corners"),
    "combo": dict(episodes=60, reaction_delay_s=0.0),
    "dagger2": dict(dagger_rounds=2),
    "mdrop": dict(modality_dropout=0.3),
    "noise_long": dict(noise=0.06, noise_duration_s=(1.0, 3.0)),
    "centre30": dict(centring_weight=30.0),
    "field": dict(demo=dict(steering="free_space")),
    "progress": dict(demo=dict(steering="progress", view_power=1.0)),
    "ep150": dict(episodes=150, max_epochs=12, early_stop=4, plateau=2, depth_encoding="nearness"),
    "fit60": {**FIT, "episodes": 60},
    # the fit recipe at the paper's input size: does a corner's one-edge cue show at 90x160?
    "fit60_hw90": {**FIT, "episodes": 60, "input_hw": (90, 160)},
    "fit20_hw90": {**FIT, "input_hw": (90, 160)},
    "fit150": {**FIT, "episodes": 150},
    "rays60": {**FIT, "episodes": 60, "view_ray_weight": 1.0},
    "rays150": {**FIT, "episodes": 150, "view_ray_weight": 1.0},
    "turn60": {**FIT, "episodes": 60, "turn_weight": 10.0},
    "daggerfit": {**FIT, "episodes": 60, "dagger_rounds": 2, "dagger_worlds": "mixed"},
    "daggerfit1": {**FIT, "episodes": 60, "dagger_rounds": 1, "dagger_worlds": "mixed"},
    "drop60": {**FIT, "episodes": 60, "sizes": {**QUICK_SIZES, "dropout": 0.3}},
    "fit60_lr1e3": {**FIT, "episodes": 60, "lr": 1e-3},
    "fit60_e40": {**FIT, "episodes": 60, "max_epochs": 40},
    "fit20": FIT,
    # the fit60 net, its command multiplied by a gain (no retraining): is it under-steering?
    "fit60_gain13": dict(run_of="fit60", command_gain=1.3),
    "fit60_gain16": dict(run_of="fit60", command_gain=1.6),
    "fit60_gain20": dict(run_of="fit60", command_gain=2.0),
    # the fit60 net driven antisymmetric: (f(frame) - f(mirrored frame)) / 2, exactly mirror-consistent
    "fit60_mavg": dict(run_of="fit60", mirror_average=True),
    # the fit recipe on labels from demonstrators that steer by the geometry in view (turn while the opening shows)
    "fitprog60": {**FIT, "episodes": 60, "demo": dict(steering="progress", view_power=1.0)},
    "fitfield60": {**FIT, "episodes": 60, "demo": dict(steering="free_space")},
    # turn classes: one logit per demonstrator rate, cross-entropy, the most likely rate drives
    "cls20": CLASSES,
    "cls_base": dict(sizes=CLASSES["sizes"]),
    "cls60": {**CLASSES, "episodes": 60},
    "cls20_e10": {**CLASSES, "max_epochs": 10},
    # the samples seen (epochs x demonstrations) at the cost of cls20 (cls60_e5), a third more (cls40_e10), 1.6x (cls60_e8), 2x (cls60_e10)
    "cls60_e5": {**CLASSES, "episodes": 60, "max_epochs": 5},
    "cls40_e10": {**CLASSES, "episodes": 40, "max_epochs": 10},
    "cls60_e8": {**CLASSES, "episodes": 60, "max_epochs": 8},
    "cls60_e10": {**CLASSES, "episodes": 60, "max_epochs": 10},
    # the quick recipe on labels from a demonstrator whose route holds its line past an obstacle and swings
    # back only once the obstacle is 0.5 / 1.0 m behind (obstacles are hit side-on after they leave the view)
    "shadow05": {**CLASSES, "episodes": 60, "max_epochs": 10, "demo": {"obstacle_shadow_m": 0.5}},
    "shadow10": {**CLASSES, "episodes": 60, "max_epochs": 10, "demo": {"obstacle_shadow_m": 1.0}},
    # the quick recipe with labels that are the decision at the frame itself (no reaction delay), and with
    # twice, half or none of the noise injection (more or fewer recovery states)
    "cls_delay0": {**CLASSES, "episodes": 60, "max_epochs": 10, "reaction_delay_s": 0.0},
    "cls_noise08": {**CLASSES, "episodes": 60, "max_epochs": 10, "noise": 0.08},
    "cls_noise02": {**CLASSES, "episodes": 60, "max_epochs": 10, "noise": 0.02},
    "cls_noise0": {**CLASSES, "episodes": 60, "max_epochs": 10, "noise": 0.0},
    # cls60_e10's cost in samples (630 against 600 episode-epochs) spread over 1.5x the demonstrations
    "cls90_e7": {**CLASSES, "episodes": 90, "max_epochs": 7},
    # the quick recipe with the frames' view rays as an auxiliary target (as rays60 did for the regression)
    "cls_rays": {**CLASSES, "episodes": 60, "max_epochs": 10, "view_ray_weight": 1.0},
    # the same samples in twice the steps (batch 32), or the same steps with twice the rate
    "cls_b32": {**CLASSES, "episodes": 60, "max_epochs": 10, "batch_size": 32},
    "cls_lr6e4": {**CLASSES, "episodes": 60, "max_epochs": 10, "lr": 6e-4},
    # regularised: Adam's L2 weight decay 1e-4; modality dropout 0.3 (as the profile's dropout nets), driven fused
    "cls_wd1e4": {**CLASSES, "episodes": 60, "max_epochs": 10, "weight_decay": 1e-4},
    "cls_mdrop": {**CLASSES, "episodes": 60, "max_epochs": 10, "modality_dropout": 0.3},
    # photometric augmentation (train --color-jitter): brightness in [1-S, 1+S], each channel in [1-S/2, 1+S/2]
    "cls_cjit03": {**CLASSES, "episodes": 60, "max_epochs": 10, "color_jitter": 0.3},
    "cls_cjit06": {**CLASSES, "episodes": 60, "max_epochs": 10, "color_jitter": 0.6},
    "cls_cjit09": RECIPE,
    # does the jittered recipe use more epochs? (1.2x the training time of the profile)
    "cls_cjit09_e12": {**CLASSES, "episodes": 60, "max_epochs": 12, "color_jitter": 0.9},
    # the profile's recipe with the rate annealed to 0 along half a cosine over its 10 epochs (train --lr-schedule
    # cosine): one run's last epochs differ as much as training seeds do at a constant rate (cls_keep4)
    "cls_cjit09_cos": {**RECIPE, "lr_schedule": "cosine"},
    # the profile's recipe on 60 other demonstrations (world seeds 100,000-100,059): the recipe was chosen with
    # seeds 0-59 recorded, so how much of its score belongs to those 60 worlds rather than to the recipe?
    "cls_cjit09_rec2": {**RECIPE, "record_seed_start": 100000},
    # ... on a third set (world seeds 200,000-200,059), and the recipe without color jitter on the second set: does
    # the one lever that held over training seeds hold over recordings?
    "cls_cjit09_rec3": {**RECIPE, "record_seed_start": 200000},
    "cls_cjit09_rec4": {**RECIPE, "record_seed_start": 300000},
    "cls60_e10_rec2": {**CLASSES, "episodes": 60, "max_epochs": 10, "record_seed_start": 100000},
    # twice the demonstrations for half the epochs (the recipe's training samples) on each of the three sets:
    # over recordings, rather than on the one the recipe was chosen with, do more worlds help?
    "cls120_e5": {**CLASSES, "episodes": 120, "max_epochs": 5, "color_jitter": 0.9},
    "cls120_e5_rec2": {**CLASSES, "episodes": 120, "max_epochs": 5, "color_jitter": 0.9, "record_seed_start": 100000},
    "cls120_e5_rec3": {**CLASSES, "episodes": 120, "max_epochs": 5, "color_jitter": 0.9, "record_seed_start": 200000},
    # the camera tilted further down (10° in CameraParams): it sees the floor from closer ahead, so an obstacle's
    # base stays in view for longer as the robot passes it; recorded and driven with that camera
    "cls_pitch20": {**RECIPE, "camera_pitch_deg": 20.0},
    "cls_pitch30": {**RECIPE, "camera_pitch_deg": 30.0},
    "cls_pitch25": {**RECIPE, "camera_pitch_deg": 25.0},
    # the lens 0.25 m above the floor instead of 0.4, tilted 10° as before: the floor from 0.42 m ahead
    # (0.67 m before, 0.32 m at 30° tilt) and the same view above the horizon
    "cls_low25": {**RECIPE, "camera_height_m": 0.25},
    # 0.25 m up and tilted 15°: the floor from 0.34 m (0.32 m at 30° from 0.4 m), the view's top edge 6° above the horizon
    "cls_low25_p15": {**RECIPE, "camera_height_m": 0.25, "camera_pitch_deg": 15.0},
    "cls_low25_p15_rec2": {**RECIPE, "camera_height_m": 0.25, "camera_pitch_deg": 15.0, "record_seed_start": 100000},
    "cls_low25_rec2": {**RECIPE, "camera_height_m": 0.25, "record_seed_start": 100000},
    "cls_pitch20_rec2": {**RECIPE, "camera_pitch_deg": 20.0, "record_seed_start": 100000},
    "cls_pitch20_rec3": {**RECIPE, "camera_pitch_deg": 20.0, "record_seed_start": 200000},
    "cls_pitch25_rec2": {**RECIPE, "camera_pitch_deg": 25.0, "record_seed_start": 100000},
    # pure pursuit 0.8 m ahead instead of 0.5 (corners turned earlier and wider), on two recordings
    "cls_look08": {**RECIPE, "lookahead_m": 0.8},
    "cls_look08_rec2": {**RECIPE, "lookahead_m": 0.8, "record_seed_start": 100000},
    # and 0.3 m ahead: corners turned later and tighter, when more of the corner is in view (look08 lost)
    "cls_look03": {**RECIPE, "lookahead_m": 0.3},
    "cls_look03_rec2": {**RECIPE, "lookahead_m": 0.3, "record_seed_start": 100000},
    # 0.3 m ahead only within 1 m of a corner, 0.5 m elsewhere: look03's corners without its weaving on the straights?
    "cls_clook03": {**RECIPE, "demo": {"corner_lookahead_m": 0.3}},
    "cls_clook03_rec2": {**RECIPE, "demo": {"corner_lookahead_m": 0.3}, "record_seed_start": 100000},
    # a third of the 60 demonstrations in short worlds with one 90° corner (about 13 % of short worlds hold one):
    # the recordings that hold more corners drove better (8, 7, 6, 5 of 60 -> 324, 284, 306, 258 of 390)
    "cls_corner3": {**RECIPE, "record_worlds": "short+corners"},
    "cls_corner3_rec2": {**RECIPE, "record_worlds": "short+corners", "record_seed_start": 100000},
    # a tighter pursuit (fewer corner failures, more at obstacles) with the camera tilted further down (fewer
    # obstacle failures, more at corners): do the two trades cancel?
    "cls_p20_look03": {**RECIPE, "camera_pitch_deg": 20.0, "lookahead_m": 0.3},
    "cls_p20_look03_rec2": {**RECIPE, "camera_pitch_deg": 20.0, "lookahead_m": 0.3, "record_seed_start": 100000},
    "cls_p30_look03": {**RECIPE, "camera_pitch_deg": 30.0, "lookahead_m": 0.3},
    "cls_p30_look03_rec2": {**RECIPE, "camera_pitch_deg": 30.0, "lookahead_m": 0.3, "record_seed_start": 100000},
    # between the profile's 10° and the 20° that came out 2.2 worlds ahead over three recordings (p 0.08)
    "cls_pitch15": {**RECIPE, "camera_pitch_deg": 15.0},
    "cls_pitch15_rec2": {**RECIPE, "camera_pitch_deg": 15.0, "record_seed_start": 100000},
    "cls_pitch15_rec3": {**RECIPE, "camera_pitch_deg": 15.0, "record_seed_start": 200000},
    # the pursuit 0.4 m ahead (0.3 fixed corners and cost straights; 0.5 in the recipe), with the 15° camera,
    # whose known-family failures are mostly corners
    "cls_p15_look04": {**RECIPE, "camera_pitch_deg": 15.0, "lookahead_m": 0.4},
    "cls_p15_look04_rec2": {**RECIPE, "camera_pitch_deg": 15.0, "lookahead_m": 0.4, "record_seed_start": 100000},
    # dropout 0.2 on the fully connected layers (the recipe overfits: more epochs or more steps drive worse),
    # on top of the 15° camera and against it
    "cls_p15_fcdrop02": {**RECIPE, "camera_pitch_deg": 15.0, "sizes": {**RECIPE["sizes"], "dropout": 0.2}},
    "cls_p15_fcdrop02_rec2": {
        **RECIPE,
        "camera_pitch_deg": 15.0,
        "sizes": {**RECIPE["sizes"], "dropout": 0.2},
        "record_seed_start": 100000,
    },
    "cls_pitch30_rec2": {**RECIPE, "camera_pitch_deg": 30.0, "record_seed_start": 100000},
    # the profile's recipe with depth fed as an inverse, like a disparity (train --depth-encoding inverse): most of
    # the input's range lies within a metre of the lens, where the nets pass walls and walkers too close
    "cls_inv": {**RECIPE, "depth_encoding": "inverse"},
    # the profile's recipe keeping an exponential moving average of its weights (train --weight-ema; about
    # 170 steps an epoch, so 0.998 averages over the last 3 epochs or so)
    # the profile's recipe with the color channels in a random order for half the samples (train --color-shuffle)
    "cls_cshuf05": {**RECIPE, "color_shuffle": 0.5},
    # soft turn-class targets (train --turn-label-sigma): the rates near the label share its weight
    "cls_soft10": {**RECIPE, "turn_label_sigma": 0.1},
    # each depth block's closest reading instead of one pixel of it (train --depth-resize closest)
    "cls_closest": {**RECIPE, "depth_resize": "closest"},
    # the demonstrator gives obstacles a wider berth (footprints 0.1 m larger in its route's cost): the
    # unknown family's cones and stools reach further at the floor than the camera sees near them
    "cls_berth10": {**RECIPE, "demo": {"obstacle_berth_m": 0.1}},
    "cls_berth20": {**RECIPE, "demo": {"obstacle_berth_m": 0.2}},
    # the profile's recipe keeping the weights of epochs 7-10 (train --keep-epochs 4), to drive each of them
    "cls_keep4": {**RECIPE, "keep_epochs": 4},
    "cls_ema998": {**RECIPE, "weight_ema": 0.998},
    # the profile's nets driven with their turn rates chosen otherwise (no retraining): they pick +-0.05 where
    # the labels say +-0.15 (offline mean |command| 0.055 against the labels' 0.065 rad/s); do they drive
    # better turning as much as the labels do?
    "cls_side_mean": {"run_of": "cls_cjit09", "turn_decode": "side_mean"},
    "cls_logit_adjust03": {"run_of": "cls_cjit09", "logit_adjust": 0.3},
    # the same nets seeing each frame and its mirror image, their class probabilities averaged side for side
    "cls_mirror_mean": {"run_of": "cls_cjit09", "turn_decode": "mirror_mean"},
    # the three training seeds' nets of the profile's recipe driven as one policy (no retraining): are the failures
    # the spread between runs, which an ensemble (or a net distilled from one) would average away?
    "cls_cjit09_ens3": {"ensemble_of": ["cls_cjit09", "cls_cjit09-s1", "cls_cjit09-s2"]},
    # the profile's recipe on 1.5x the demonstrations (1.5x the training samples)
    "cls90_e10": {**CLASSES, "episodes": 90, "max_epochs": 10, "color_jitter": 0.9},
    # the mix of demonstrations, at about the recipe's training samples: walkers (the most failures in full-length
    # known worlds) 2.5x as often in the recorded worlds; or 30 demonstrations in full-length worlds (8-12 m,
    # 0-2 corners, about twice a short world's frames) in place of 60 short ones
    "cls_walk05": {**RECIPE, "record_worlds": "short-walkers"},
    "cls_full30": {**CLASSES, "episodes": 30, "max_epochs": 10, "color_jitter": 0.9, "record_worlds": "full"},
    # the demonstrator passes standing people 0.5 m wider (its route sees their footprints larger), as it must
    # pass walkers: one frame shows a standing person and a walking one alike, and walkers cause the most failures
    "cls_pberth05": {**RECIPE, "demo": {"person_berth_m": 0.5}},
    # the demonstrator reaches the line it passes each obstacle and walker on 1 m before it (an upstream shadow in
    # its route's cost), while the camera still shows it: no late swerve for something out of view
    "cls_appr10": {**RECIPE, "demo": {"approach_m": 1.0}},
    "cls_wappr10": {**RECIPE, "demo": {"walker_approach_m": 1.0}},
    # the demonstrator plans around walkers where they are now (replanned as they move), giving people 0.15 m more
    # room: its decision depends on what a frame can show, not on the strip a walker will sweep
    "cls_seen15": {**RECIPE, "demo": {"walkers": "seen", "person_berth_m": 0.15}},
    # the profile's recipe with twice the width (half the reference's channels, 256-unit embeddings): capacity
    "cls_wide": {
        **CLASSES,
        "episodes": 60,
        "max_epochs": 10,
        "color_jitter": 0.9,
        "sizes": {
            "trunk_channels": [16, 32, 64, 64],
            "embed_dim": 256,
            "head_dims": [128, 64],
            "turn_classes_radps": TURN_CLASSES,
        },
    },
    # the profile's recipe at the paper's 90x160 input (4x the pixels): does a stool's base, 2-6 cm above the
    # floor, show at twice the resolution?
    "cls_hw90": {**RECIPE, "input_hw": (90, 160)},
    # cheaper samples: 36x64 input costs about 0.66x a 45x80 step, so 30 demonstrations cost what cls20 does
    "cls30_hw36": {**CLASSES, "episodes": 30, "input_hw": (36, 64)},
    # cls60 at 36x64: about twice cls20's cost (3x the samples at 0.6x the cost each), so it could fit the quick profile
    "cls60_hw36": {**CLASSES, "episodes": 60, "input_hw": (36, 64)},
    # the same training samples as cls20, the rate annealed to 0 along half a cosine (step by step)
    "cls20_cos": {**CLASSES, "lr_schedule": "cosine"},
    "cls20_cos1e3": {**CLASSES, "lr_schedule": "cosine", "lr": 1e-3},
    # cls60's 60 demonstrations at cls20's cost (5 epochs): does an annealed rate converge in a third of the epochs?
    "cls60_e5_cos": {**CLASSES, "episodes": 60, "max_epochs": 5, "lr_schedule": "cosine"},
    "cls60_e5_cos1e3": {**CLASSES, "episodes": 60, "max_epochs": 5, "lr_schedule": "cosine", "lr": 1e-3},
    "near": dict(depth_encoding="nearness"),
    "near_ep60": dict(depth_encoding="nearness", episodes=60),
    "wide": dict(sizes={"trunk_channels": [16, 32, 64, 64], "embed_dim": 256, "head_dims": [128, 64]}),
    # one DAgger round on the profile's recipe: its net drives 10 short and 10 full-length known worlds (beta 0.3),
    # the demonstrator labels them, and the recipe retrains on all 80 episodes (round 0 is cls_cjit09's net)
    "cls_dagger1m": {**RECIPE, "dagger_rounds": 1, "dagger_worlds": "mixed"},
    "cls_dagger1m_rec2": {**RECIPE, "dagger_rounds": 1, "dagger_worlds": "mixed", "record_seed_start": 100000},
    # the profile's recipe with the floor taken out of the depth input (train --depth-encoding floor): readings
    # within 3 cm of the floor plane read as none, so that only what stands above the floor shows
    "cls_floor": {**RECIPE, "depth_encoding": "floor"},
    "cls_floor_rec2": {**RECIPE, "depth_encoding": "floor", "record_seed_start": 100000},
}


def arm_settings(name: str, extra: dict | None = None) -> dict:
    spec = {**BASE, **ARMS.get(name, {}), **(extra or {})}
    spec["sizes"] = spec["sizes"] or QUICK_SIZES
    return spec


def data_key(spec: dict) -> str:
    keys = ("episodes", "noise", "reaction_delay_s", "lookahead_m", "turn_rates", "record_seed_start", "record_worlds")
    if tuple(spec["noise_duration_s"]) != tuple(BASE["noise_duration_s"]):
        keys += ("noise_duration_s",)
    if spec["centring_weight"] is not None:
        keys += ("centring_weight",)
    if spec["demo"]:
        keys += ("demo",)
    if spec["camera_pitch_deg"] is not None:
        keys += ("camera_pitch_deg",)
    if spec["camera_height_m"] is not None:
        keys += ("camera_height_m",)
    text = "-".join(str(spec[k]).replace(" ", "").replace(",", "_").replace("(", "").replace(")", "") for k in keys)
    return f"data-{text[:80]}-{hashlib.sha1(text.encode()).hexdigest()[:8]}"  # readable, and unique when cut


def study_camera(spec: dict):
    """The simulated D415 at 160x90, tilted as the arm says."""
    from fusionnav.sim.camera import CameraParams

    pose = {"pitch_down_deg": spec["camera_pitch_deg"], "height_m": spec["camera_height_m"]}
    return CameraParams(width=160, height=90, **{k: v for k, v in pose.items() if v is not None})


def demonstrator_params(spec: dict):
    from fusionnav.sim.demonstrator import DemonstratorParams

    kwargs = dict(
        noise_probability=spec["noise"],
        reaction_delay_s=spec["reaction_delay_s"],
        lookahead_m=spec["lookahead_m"],
        noise_duration_s=tuple(spec["noise_duration_s"]),
    )
    if spec["turn_rates"]:
        kwargs["turn_rates_radps"] = tuple(spec["turn_rates"])
    kwargs.update(spec["demo"] or {})
    return DemonstratorParams(**kwargs)


def record(out: Path, spec: dict) -> Path:
    from fusionnav.sim.record import record_dataset

    data = out / data_key(spec)
    marker = data / "complete"
    if not marker.exists():
        workers = 2
        if spec["centring_weight"] is not None:  # the demonstrator's route keeps harder to the middle of free space
            import fusionnav.sim.planning as planning

            planning.CLEARANCE_WEIGHT, workers = spec["centring_weight"], 1  # (a spawned worker would not see it)
        corners = {"length_m": [6.4, 7.0], "turns": [1, 1]}
        # (worlds, episodes, first seed) per part: "short+corners" records a third of its episodes in
        # short worlds with one corner (seeds from 50,000 past the recording's start), the rest as "short"
        n = spec["episodes"]
        parts = {
            "short": [(SHORT_WORLDS["known"], n, 0)],
            "full": [(None, n, 0)],
            "short-corners": [(corners, n, 0)],
            "short-walkers": [({**SHORT_WORLDS["known"], "walker_fraction": 0.5}, n, 0)],
            "short+corners": [(SHORT_WORLDS["known"], n - n // 3, 0), (corners, n // 3, 50_000)],
        }[spec["record_worlds"]]
        for world, episodes, offset in parts:
            record_dataset(
                data,
                "known",
                episodes,
                spec["record_seed_start"] + offset,
                workers=workers,
                world=world,
                camera=study_camera(spec),
                demonstrator=demonstrator_params(spec),
                progress=False,
            )
        marker.write_text("")
    return data


def train(out: Path, arm: str, spec: dict, data: Path) -> Path:
    """The arm's net; with dagger_rounds, each round's net drives `dagger_episodes` new worlds (beta 0.3),
    the demonstrator labels them, and the next net trains on everything so far."""
    from fusionnav.data.episodes import link_dataset
    from fusionnav.export.trial_policy import trial_policy_maker
    from fusionnav.sim.dagger import aggregate

    run = _train_one(out / f"run-{arm}" if not spec["dagger_rounds"] else out / f"run-{arm}-round0", spec, data)
    for k in range(1, spec["dagger_rounds"] + 1):
        round_data = out / f"data-{arm}-round{k}"
        if not (round_data / "complete").exists():
            link_dataset(data, round_data)  # hard links: the frame cache knows them
            (round_data / "complete").unlink(missing_ok=True)  # the source's marker; this round's comes last
            n = spec["dagger_episodes"]
            aggregate(
                trial_policy_maker(run, (90, 160))(),
                round_data,
                "known",
                n,
                500_000 + (k - 1) * n,
                0.3,
                SHORT_WORLDS["known"],
                study_camera(spec),
                progress=False,
                expert=demonstrator_params(spec),
            )
            if spec["dagger_worlds"] == "mixed":  # as many again in the family's full-length worlds
                aggregate(
                    trial_policy_maker(run, (90, 160))(),
                    round_data,
                    "known",
                    n,
                    700_000 + (k - 1) * n,
                    0.3,
                    None,
                    study_camera(spec),
                    progress=False,
                    expert=demonstrator_params(spec),
                )
            (round_data / "complete").write_text("")
        data = round_data
        run = _train_one(out / (f"run-{arm}" if k == spec["dagger_rounds"] else f"run-{arm}-round{k}"), spec, data)
    return run


def _train_one(run_dir: Path, spec: dict, data: Path) -> Path:
    from fusionnav.train.config import TrainConfig
    from fusionnav.train.trainer import train_model

    sizes = dict(spec["sizes"])
    if spec["net"] == "netconemb":
        sizes["fusion_dims"] = [256]
    config = TrainConfig(
        model=spec["net"],
        data_dir=str(data),
        out_dir=str(run_dir),
        model_overrides=sizes,
        input_hw=tuple(spec["input_hw"]),
        mirror_augment=spec["mirror"],
        lr=spec["lr"],
        lr_schedule=spec["lr_schedule"],
        weight_decay=spec["weight_decay"],
        color_jitter=spec["color_jitter"],
        weight_ema=spec["weight_ema"],
        color_shuffle=spec["color_shuffle"],
        turn_label_sigma_radps=spec["turn_label_sigma"],
        modality_dropout=spec["modality_dropout"],
        depth_encoding=spec["depth_encoding"],
        depth_resize=spec["depth_resize"],
        floor_cut_m=study_camera(spec).floor_cut_rows_m(spec["input_hw"][0], 6.0, spec["depth_resize"])
        if spec["depth_encoding"] == "floor"
        else (),
        keep_epochs=spec["keep_epochs"],
        keep_weights=spec["weights"],
        view_ray_weight=spec["view_ray_weight"],
        turn_weight_per_radps=spec["turn_weight"],
        batch_size=spec["batch_size"],
        max_epochs=spec["max_epochs"],
        plateau_patience=spec["plateau"],
        early_stopping_patience=spec["early_stop"],
        val_fraction=spec["val_fraction"],
        seed=spec["train_seed"],
        num_workers=0,
        frame_cache=str(run_dir.parent / "frame_cache"),  # arms on one recording preprocess each episode once
        threads=1,
        progress=False,
    )
    return train_model(config)


class GainedPolicy:
    """A policy whose angular velocity is multiplied by `gain` (before the robot's clip)."""

    def __init__(self, policy, gain: float):
        self.policy, self.gain = policy, gain

    def __getattr__(self, name):  # name, modality, input_config, ... of the wrapped policy
        if name == "policy":
            raise AttributeError(name)
        return getattr(self.policy, name)

    def __call__(self, color, depth, depth_scale_m: float = 0.001) -> float:
        return self.gain * float(self.policy(color, depth, depth_scale_m=depth_scale_m))


class MirrorAveragedPolicy(GainedPolicy):
    """(f(frame) - f(frame mirrored left-right)) / 2: the part of the command that flips with the view."""

    def __call__(self, color, depth, depth_scale_m: float = 0.001) -> float:
        direct = float(self.policy(color, depth, depth_scale_m=depth_scale_m))
        mirrored = float(self.policy(color[:, ::-1].copy(), depth[:, ::-1].copy(), depth_scale_m=depth_scale_m))
        return self.gain * 0.5 * (direct - mirrored)


def gained_policy(make_policy, gain: float, mirror_average: bool = False) -> GainedPolicy:
    return (MirrorAveragedPolicy if mirror_average else GainedPolicy)(make_policy(), gain)


class SideMeanPolicy(GainedPolicy):
    """A turn-class net (torch) that turns left, right or not by which holds most probability, then at
    the expected rate of that side's classes, instead of at the single most likely rate."""

    def __init__(self, run: Path):
        import torch

        from fusionnav.policy.torch_policy import TorchPolicy

        torch.set_num_threads(1)
        super().__init__(TorchPolicy.from_run(run), 1.0)

    def __call__(self, color, depth, depth_scale_m: float = 0.001) -> float:
        import torch

        from fusionnav.data.transforms import preprocess

        color_t, depth_t = preprocess(color, depth, depth_scale_m, self.policy.input_config, self.policy.modality)
        with torch.no_grad():
            p = torch.softmax(self.policy.model.outputs(color_t[None], depth_t[None])[0], dim=0)
        rates = self.policy.model.turn_rates_radps
        left, right = rates < 0, rates > 0
        mass = {"left": float(p[left].sum()), "right": float(p[right].sum()), "straight": float(p[rates == 0].sum())}
        side = max(mass, key=mass.get)
        if side == "straight":
            return 0.0
        chosen = left if side == "left" else right
        return float((p[chosen] * rates[chosen]).sum() / p[chosen].sum())


class MirrorMeanPolicy(SideMeanPolicy):
    """A turn-class net (torch) that also sees the frame mirrored left-right: the most likely rate of the mean
    of its class probabilities and the mirrored frame's, side for side (the rates are symmetric)."""

    def __call__(self, color, depth, depth_scale_m: float = 0.001) -> float:
        import torch

        from fusionnav.data.transforms import preprocess

        color_t, depth_t = preprocess(color, depth, depth_scale_m, self.policy.input_config, self.policy.modality)
        both_color, both_depth = torch.stack([color_t, color_t.flip(-1)]), torch.stack([depth_t, depth_t.flip(-1)])
        with torch.no_grad():
            p = torch.softmax(self.policy.model.outputs(both_color, both_depth), dim=1)
        rates = self.policy.model.turn_rates_radps
        return float(rates[(p[0] + p[1].flip(0)).argmax()])


class EnsemblePolicy(GainedPolicy):
    """Turn-class nets (torch) driven as one: the most likely rate of their mean class probabilities."""

    def __init__(self, runs: list[Path]):
        import torch

        from fusionnav.policy.torch_policy import TorchPolicy

        torch.set_num_threads(1)
        self.members = [TorchPolicy.from_run(run) for run in runs]
        first = self.members[0]
        for member in self.members[1:]:  # one preprocessing and one set of rates serve them all
            if (member.input_config, member.modality) != (first.input_config, first.modality) or not torch.equal(
                member.model.turn_rates_radps, first.model.turn_rates_radps
            ):
                raise ValueError(f"{member.name} does not take the inputs or give the rates of {first.name}")
        super().__init__(first, 1.0)

    def __call__(self, color, depth, depth_scale_m: float = 0.001) -> float:
        import torch

        from fusionnav.data.transforms import preprocess

        color_t, depth_t = preprocess(color, depth, depth_scale_m, self.policy.input_config, self.policy.modality)
        with torch.no_grad():
            p = sum(torch.softmax(m.model.outputs(color_t[None], depth_t[None])[0], dim=0) for m in self.members)
        return float(self.policy.model.turn_rates_radps[p.argmax()])


def logit_adjusted_run(out: Path, run: Path, tau: float) -> Path:
    """A copy of a turn-class run whose output bias is lowered by tau x log(prior): the prior of the turn
    classes among its training labels, mirrored as its training mirrored them (post-hoc logit adjustment)."""
    import numpy as np
    import torch
    from safetensors.numpy import load_file, save_file

    from fusionnav.data.dataset import FrameDataset
    from fusionnav.policy.torch_policy import TorchPolicy

    adjusted = out / f"{run.name}-logit-adjust{tau:g}"
    if (adjusted / "model.safetensors").exists():
        return adjusted
    policy = TorchPolicy.from_run(run)
    config = policy.run_config
    labels = FrameDataset(config.data.root, config.data.episodes("train"), policy.input_config, policy.modality)
    classes = policy.model.turn_class_of(
        torch.as_tensor(np.asarray(labels.angular_velocity_radps), dtype=torch.float32)
    )
    counts = np.bincount(classes.numpy(), minlength=policy.model.output_units)
    mirror = config.mirror_augment
    prior = (1 - mirror) * counts + mirror * counts[::-1]
    shift = np.zeros(len(prior))
    seen = prior > 0  # a class no label holds keeps its bias (its log prior would be -inf)
    shift[seen] = -tau * np.log(prior[seen] / prior.sum())
    weights = load_file(str(run / "model.safetensors"))
    output_bias = f"head.{len(policy.model.head) - 1}.bias"  # the output layer's (load_file sorts keys as text)
    weights[output_bias] = (weights[output_bias] + shift).astype(np.float32)
    adjusted.mkdir(exist_ok=True)
    (adjusted / "config.json").write_text((run / "config.json").read_text())
    save_file(weights, str(adjusted / "model.safetensors"))
    return adjusted


def drive(
    out: Path,
    arm: str,
    run: Path,
    cell: str,
    trials: int,
    seed_start: int,
    gain: float = 1.0,
    mirror_average: bool = False,
    turn_decode: str = "argmax",
    ensemble: list[Path] | None = None,
    *,
    camera,
) -> dict[int, bool]:
    from fusionnav.export.trial_policy import trial_policy_maker
    from fusionnav.sim.trials import run_trials_in_processes, successes_by_seed

    family, worlds = cell.split("-")
    target = out / f"trials-{arm}" / cell
    if not (target / "trials.json").exists():
        world = SHORT_WORLDS[family] if worlds == "short" else None
        make_policy = trial_policy_maker(run, (90, 160))  # ONNX Runtime when installed, as navigate
        if turn_decode == "side_mean":
            make_policy = partial(SideMeanPolicy, run)  # the logits, on torch
        if turn_decode == "mirror_mean":
            make_policy = partial(MirrorMeanPolicy, run)
        if ensemble:
            make_policy = partial(EnsemblePolicy, ensemble)
        if gain != 1.0 or mirror_average:
            make_policy = partial(gained_policy, make_policy, gain, mirror_average)
        run_trials_in_processes(
            make_policy,
            2,
            family,
            trials,
            seed_start,
            out_dir=target,
            world=world,
            camera=camera,
            progress=False,
        )
    return successes_by_seed(json.loads((target / "trials.json").read_text()))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path)
    parser.add_argument(
        "--arms", nargs="+", default=list(ARMS), help=f"arms to run (default: all of {', '.join(ARMS)})"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="change a setting for every arm named here, e.g. --set train_seed=1",
    )
    parser.add_argument("--suffix", default="", help="appended to every arm's name (for --set variants)")
    parser.add_argument(
        "--baseline",
        default=BASELINE,
        help=f"the arm every lever is pooled against in study.md's last table (default {BASELINE}: the quick "
        "profile's recipe); each run is paired with the baseline's run of the same recording and training seed",
    )
    parser.add_argument(
        "--table-only", action="store_true", help="run nothing: write study.md from OUT/results.json and print it"
    )
    parser.add_argument("--cells", nargs="+", default=["known-short", "unknown-short", "known-full"])
    parser.add_argument("--trials", type=int, default=50, help="trials per short-world cell (default: 50)")
    parser.add_argument("--full-trials", type=int, default=30, help="trials per full-length cell (default: 30)")
    parser.add_argument(
        "--seed-start",
        type=int,
        default=STUDY_SEED_START,
        help=f"first trial seed, in the tuning block (default {STUDY_SEED_START:,}); another start drives the arms' "
        "nets (trained once) in other worlds, as ARM-wSEED, to check a finding on worlds no arm was chosen on",
    )
    args = parser.parse_args(argv)
    unknown = [a for a in args.arms if a not in ARMS]
    if unknown:
        parser.error(f"unknown arm(s) {', '.join(unknown)}; choose from {', '.join(ARMS)}")
    from fusionnav.sim.seeds import HEADLINE_SEED_START, TUNING_SEED_START

    last_seed = args.seed_start + max(args.trials, args.full_trials) - 1
    if args.seed_start < TUNING_SEED_START or last_seed >= HEADLINE_SEED_START:
        parser.error(
            f"a study tunes recipes, so its trials stay in the tuning block {TUNING_SEED_START:,}-"
            f"{HEADLINE_SEED_START - 1:,}; seeds {args.seed_start:,}-{last_seed:,} do not"
        )
    extra = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.set)}
    args.out.mkdir(parents=True, exist_ok=True)
    results_file = args.out / "results.json"
    results = json.loads(results_file.read_text()) if results_file.exists() else {}
    for arm in [] if args.table_only else args.arms:
        name = arm + args.suffix
        driven = name if args.seed_start == STUDY_SEED_START else f"{name}-w{args.seed_start}"
        spec = arm_settings(arm, extra)
        started = time.perf_counter()
        ensemble = [args.out / f"run-{member}" for member in spec["ensemble_of"] or ()]
        missing = [run.name for run in ensemble if not (run / "config.json").exists()]
        if missing:
            parser.error(f"arm {arm} drives the nets {', '.join(missing)} together; train them first")
        if ensemble and (args.suffix or spec["run_of"] or spec["logit_adjust"] or spec["turn_decode"] != "argmax"):
            parser.error(
                f"arm {arm} drives the runs it names as they are: no --suffix, run_of, logit_adjust or turn_decode"
            )
        members_file = args.out / f"trials-{driven}" / "members.json"
        if ensemble and members_file.exists() and json.loads(members_file.read_text()) != spec["ensemble_of"]:
            parser.error(f"{members_file.parent} holds trials of other runs; remove it to drive {arm} anew")
        if ensemble:
            run = ensemble[0]
            members_file.parent.mkdir(parents=True, exist_ok=True)
            members_file.write_text(json.dumps(spec["ensemble_of"]))
        elif spec["run_of"]:  # another arm's net, driven differently
            run = args.out / f"run-{spec['run_of']}{args.suffix}"
            if not (run / "config.json").exists():
                parser.error(f"arm {arm} drives the net of arm {spec['run_of']}{args.suffix}; run that arm first")
        else:
            run = train(args.out, name, spec, record(args.out, spec))
        if spec["logit_adjust"]:
            run = logit_adjusted_run(args.out, run, spec["logit_adjust"])
        # the camera the driven net was trained with: another arm's, for run_of and ensemble_of arms
        trained_from = spec["run_of"] or (spec["ensemble_of"] or [None])[0]
        trained_spec = arm_settings(re.sub(r"-s\d+$", "", trained_from), extra) if trained_from else spec
        config = json.loads((run / "config.json").read_text())
        entry = {
            "spec": spec,
            **({"members": spec["ensemble_of"]} if ensemble else {}),  # the epochs below are the first member's
            "epochs_run": config["epochs_run"],
            "best_epoch": config["best_epoch"],
            "best_val_loss": config["best_val_loss"],
            "cells": {},
        }
        for cell in args.cells:
            n = args.full_trials if cell.endswith("full") else args.trials
            by_seed = drive(
                args.out,
                driven,
                run,
                cell,
                n,
                args.seed_start,
                spec["command_gain"],
                spec["mirror_average"],
                spec["turn_decode"],
                ensemble,
                camera=study_camera(trained_spec),
            )
            entry["cells"][cell] = {str(s): ok for s, ok in by_seed.items()}
        entry["seconds"] = round(time.perf_counter() - started, 1)
        results = add_result(results_file, driven, entry)
        line = ", ".join(f"{c} {sum(v.values())}/{len(v)}" for c, v in entry["cells"].items())
        print(
            f"{driven}: {line} (epochs {entry['epochs_run']}, best {entry['best_epoch']}, {entry['seconds']:.0f} s)",
            flush=True,
        )
    write_table(args.out, results, args.baseline)
    return 0


def add_result(results_file: Path, arm: str, entry: dict) -> dict:
    """All results with `arm`'s entry set, read and written under a lock: studies running side by side
    each add their arms without losing another's."""
    import fcntl

    from fusionnav.atomic import write_json_atomic

    with open(results_file.with_name(results_file.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        results = json.loads(results_file.read_text()) if results_file.exists() else {}
        results[arm] = entry
        write_json_atomic(results_file, results, indent=1)
    return results


def write_table(out: Path, results: dict, baseline: str = BASELINE) -> None:
    from fusionnav.sim.trials import mcnemar_exact_p

    cells = sorted({c for e in results.values() for c in e["cells"]})
    lines = [
        "| arm | " + " | ".join(cells) + " | vs base: only arm / only base, McNemar p |",
        "|---|" + "---|" * (len(cells) + 1),
    ]
    base = results.get("base")
    for name, entry in results.items():
        row = [
            f"{sum(entry['cells'][c].values())}/{len(entry['cells'][c])}" if c in entry["cells"] else "" for c in cells
        ]
        paired = ""
        if base and name != "base":
            a, b = paired_counts(entry, base)
            paired = f"{a} / {b}, p = {mcnemar_exact_p(a, b):.3g}"
        lines.append(f"| {name} | " + " | ".join(row) + f" | {paired} |")
    lines += ["", *feature_table(out, results), "", *pooled_table(results, baseline)]
    (out / "study.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


RUN_NAME = re.compile(r"^(?P<lever>.+?)(?P<recording>_rec\d+)?(?P<seed>-s\d+)?(?P<worlds>-w\d+)?$")


def paired_counts(entry: dict, other: dict) -> tuple[int, int]:
    """(worlds only `entry` succeeded in, worlds only `other` did) over the cells and seeds both drove."""
    a = b = 0
    for cell, outcomes in entry["cells"].items():
        theirs = other["cells"].get(cell, {})
        for seed, ok in outcomes.items():
            if seed in theirs:
                a += ok and not theirs[seed]
                b += theirs[seed] and not ok
    return a, b


def successes(entry: dict, other: dict | None = None) -> int:
    """`entry`'s successes; with `other`, over the cells and seeds both drove."""
    return sum(
        ok
        for cell, outcomes in entry["cells"].items()
        for seed, ok in outcomes.items()
        if other is None or seed in other["cells"].get(cell, {})
    )


def pooled_table(results: dict, baseline: str) -> list[str]:
    """Each lever (an arm over its training seeds `-sN` and recordings `_recK`) against `baseline`: every run
    paired world by world with the baseline's run of the same recording, training seed and trial worlds, and
    McNemar's exact test on the discordant worlds pooled over all of them (runs without that partner are left out)."""
    from fusionnav.sim.trials import mcnemar_exact_p

    levers: dict[str, list[tuple[str, str]]] = {}
    for name in results:
        parts = RUN_NAME.match(name)
        if parts["lever"] == baseline:
            continue
        partner = baseline + "".join(parts[k] or "" for k in ("recording", "seed", "worlds"))
        if partner in results:
            levers.setdefault(parts["lever"], []).append((name, partner))
    lines = [
        f"Levers against {baseline}, each run paired with {baseline}'s run of the same recording, training seed and "
        "worlds, McNemar's exact test pooled over the runs:",
        "",
        "| lever | runs | successes, run / baseline | only lever / only baseline | p |",
        "|---|---|---|---|---|",
    ]
    for lever, pairs in levers.items():
        counts = [paired_counts(results[name], results[partner]) for name, partner in pairs]
        a, b = sum(c[0] for c in counts), sum(c[1] for c in counts)
        per_run = ", ".join(
            f"{successes(results[name], results[partner])} / {successes(results[partner], results[name])}"
            for name, partner in pairs
        )
        lines.append(f"| {lever} | {len(pairs)} | {per_run} | {a} / {b} | {mcnemar_exact_p(a, b):.2g} |")
    if not levers:
        lines.append(f"| (no run has a partner run of {baseline}) | | | | |")
    return lines


WORLD_KINDS = {  # which worlds a trial's world summary puts it in (a world may be in several)
    "no turn, no obstacle, no walker": lambda w: not w["turns"] and not w["obstacles"] and not w["walkers"],
    "a turn or bend": lambda w: w["turns"] > 0,
    "an obstacle": lambda w: bool(w["obstacles"]),
    "a walker": lambda w: w["walkers"] > 0,
}


def feature_table(out: Path, results: dict) -> list[str]:
    """Successes per arm and cell in worlds with a turn, an obstacle, a walker, or none of them."""
    lines = ["| arm | cell | " + " | ".join(WORLD_KINDS) + " |", "|---|---|" + "---|" * len(WORLD_KINDS)]
    for name, entry in results.items():
        for cell, by_seed in entry["cells"].items():
            path = out / f"trials-{name}" / cell / "trials.json"
            if not path.exists():
                continue
            worlds = {str(t["seed"]): t["world"] for t in json.loads(path.read_text())["results"]}
            counts = []
            for kind in WORLD_KINDS.values():
                seeds = [seed for seed in by_seed if kind(worlds[seed])]
                counts.append(f"{sum(by_seed[seed] for seed in seeds)}/{len(seeds)}" if seeds else "")
            lines.append(f"| {name} | {cell} | " + " | ".join(counts) + " |")
    return lines


if __name__ == "__main__":
    sys.exit(main())
