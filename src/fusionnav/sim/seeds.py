"""World seed ranges, in one place: which seeds record training data and which test a policy.

    0 .. 999,999            recording (demonstrations; DAgger rounds from 500,000 by default)
    1,000,000 .. 1,999,999  closed-loop trials for tuning: choosing data, demonstrator and recipe
    2,000,000 ..            closed-loop trials for headline figures, which no tuning ever saw

A trial world is therefore never a world some net was trained in, and a reported success rate
comes from worlds no choice of recipe was made on.
"""

from __future__ import annotations

from fusionnav.errors import UserError

DAGGER_SEED_START = 500_000
TRIAL_SEED_START = 1_000_000
TUNING_SEED_START = TRIAL_SEED_START
HEADLINE_SEED_START = 2_000_000


def check_recording_seeds(seed_start: int, episodes: int) -> None:
    if seed_start < 0 or episodes < 1:
        raise UserError(f"need --episodes >= 1 and --seed-start >= 0, got {episodes} and {seed_start}")
    if seed_start + episodes > TRIAL_SEED_START:
        raise UserError(
            f"recording seeds must stay below {TRIAL_SEED_START:,} (trial worlds start there); "
            f"seeds {seed_start}..{seed_start + episodes - 1} do not"
        )


def check_trial_seeds(seed_start: int, trials: int) -> None:
    if trials < 1:
        raise UserError(f"--trials must be >= 1, got {trials}")
    if seed_start < TRIAL_SEED_START:
        raise UserError(
            f"trial seeds start at {TRIAL_SEED_START:,} so that no trial world was recorded for "
            f"training; got --seed-start {seed_start}"
        )


def seed_block(seed_start: int) -> str:
    """'tuning' (1,000,000-1,999,999) or 'headline' (2,000,000 up) for a trial's first seed."""
    return "headline" if seed_start >= HEADLINE_SEED_START else "tuning"
