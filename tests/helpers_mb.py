"""Views and configurations shared by the mushroom-body model tests."""

from __future__ import annotations

import numpy as np

from antcar_mushroom import MBConfig

N_PN = 800
# Both learning options that keep state beyond one-shot depression.
PARTIAL_ADAPTING = MBConfig(learning_rule="partial_depression", depression_rate=0.25,
                            depression_levels=4, pn_adaptation="mean")


def random_views(count: int, seed: int = 0, n_pn: int = N_PN) -> np.ndarray:
    return np.random.default_rng(seed).random((count, n_pn), dtype=np.float32)


def grey_level_views(count: int, seed: int = 0, n_pn: int = N_PN, levels: int = 16) -> np.ndarray:
    """Integer-valued views with few levels: exact float32 sums and many tied KC drives."""
    rng = np.random.default_rng(seed)
    return rng.integers(0, levels, size=(count, n_pn)).astype(np.float32)
