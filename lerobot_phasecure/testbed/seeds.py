"""Reset seeds: demonstrations and evaluation rollouts draw from disjoint ranges.

Demo seeds lie in [0, 2**30) and evaluation seeds in [2**30, 2**31), so no evaluation
rollout ever starts from a placement a demonstration was recorded on.
"""

from __future__ import annotations

DEMO_SEED_RANGE = (0, 2**30)
EVAL_SEED_RANGE = (2**30, 2**31)
# Retries of one demo slot (a clean expert episode that fails is re-drawn) use
# consecutive seeds; slots are spaced this far apart.
_SLOT_STRIDE = 64
_BASE_STRIDE = 1_000_003  # a prime, so different base seeds rarely collide


def demo_seed(base_seed: int, episode: int, attempt: int = 0) -> int:
    """The reset seed of demo `episode` (attempt `attempt`) of a dataset made with `base_seed`."""
    if not 0 <= attempt < _SLOT_STRIDE:
        raise ValueError(f"attempt must lie in 0..{_SLOT_STRIDE - 1}")
    span = DEMO_SEED_RANGE[1] - DEMO_SEED_RANGE[0]
    return DEMO_SEED_RANGE[0] + (base_seed * _BASE_STRIDE * _SLOT_STRIDE + episode * _SLOT_STRIDE + attempt) % span


def eval_seed(base_seed: int, rollout: int) -> int:
    """The reset seed of evaluation rollout `rollout` of an evaluation made with `base_seed`."""
    span = EVAL_SEED_RANGE[1] - EVAL_SEED_RANGE[0]
    return EVAL_SEED_RANGE[0] + (base_seed * _BASE_STRIDE + rollout) % span
