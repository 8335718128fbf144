"""The seed layout of every run: which seeds train, clone, validate and evaluate, so that no two
uses ever share an env seed.

=====================  ================================================  =========================
use                    seeds                                             who draws them
=====================  ================================================  =========================
training envs          ``seed`` .. ``seed + n_envs``, seed in [0, 400000)  SB3, RLlib, BenchMARL runs
demonstrations (BC)    ``seed + DEMO_SEED_OFFSET`` onwards                 warm starts, DAgger
validation             ``VALIDATION_SEED_BASE`` onwards (< 1,000,000)      best-model selection
evaluation bank        ``EVAL_SEED_BASE`` (10,000,000) onwards             ``enclose evaluate``, study
=====================  ================================================  =========================

RLlib's env runner k seeds its envs from ``seed + k * RUNNER_SEED_STRIDE``.
"""

from __future__ import annotations

#: a run's seed lies in [0, DEMO_SEED_OFFSET); its demonstrations start at seed + DEMO_SEED_OFFSET
DEMO_SEED_OFFSET = 400_000
#: validation episodes (best-model selection) use seeds from here up, below TRAIN_SEED_LIMIT
VALIDATION_SEED_BASE = 900_000
#: every seed a training run draws stays below this
TRAIN_SEED_LIMIT = 1_000_000
#: the evaluation bank's seeds start here: disjoint from every training seed
EVAL_SEED_BASE = 10_000_000
#: RLlib's env runner k seeds its envs from seed + k * RUNNER_SEED_STRIDE
RUNNER_SEED_STRIDE = 10_000


def check_run_seed(seed: object, name: str = "seed") -> int:
    """A training run's seed as an int in [0, DEMO_SEED_OFFSET), else a one-line ValueError."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < DEMO_SEED_OFFSET:
        raise ValueError(f"{name} = {seed!r} is outside the allowed range [0, {DEMO_SEED_OFFSET})")
    return seed
