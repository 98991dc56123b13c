"""Learning rules for the KC -> MBON synapses.

Each synapse has a small number of levels: level 0 is intact (weight 1, the view unfamiliar),
and every learning event in which the synapse's KC is active moves it one level down, until the
last level. A rule says how many levels there are and what weight each level has (`gains`); it
changes one MBON's row of levels (uint8, n_kc) given the KCs active in the views learned under
that MBON's label. Levels rather than float weights keep the memory file at a few bits per
synapse. Add a rule by subclassing `LearningRule` and registering it in `LEARNING_RULES`; memory
files record its name and parameters.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np


class LearningRule(ABC):
    name: str
    levels: int

    @property
    @abstractmethod
    def gains(self) -> np.ndarray:
        """float32 (levels,): the weight of a synapse at each level; gains[0] = 1."""

    def update(self, depression: np.ndarray, kc_active: np.ndarray) -> None:
        """Lower `depression` (uint8 (n_kc,) levels, in place) for views whose active KCs are
        the rows of `kc_active` (int (m, k)). Saturating counts add up in any order, so a batch
        is one bincount."""
        events = np.bincount(np.asarray(kc_active).ravel(), minlength=depression.size)
        np.minimum(depression + events, self.levels - 1, out=depression, casting="unsafe")


class OneShotDepression(LearningRule):
    """Dopamine-gated one-shot depression (the paper's rule): a synapse from an active KC drops
    from 1 to 0 at once. Learning is idempotent, so one bit per synapse holds the memory."""

    name = "one_shot_depression"
    levels = 2

    @property
    def gains(self) -> np.ndarray:
        return np.array([1.0, 0.0], dtype=np.float32)


class PartialDepression(LearningRule):
    """Each learning event multiplies the synapse's weight by (1 - rate), for `levels` - 1
    events at most: weights 1, (1-rate), (1-rate)^2, ...

    Why: with one-shot depression an MBON's familiarity is the overlap of a view's KCs with the
    UNION of every code it learned, which saturates as views are added (half the synapses of
    a walk's left MBON are gone), and a KC active in twenty left views and one right view
    counts the same on both sides. Graded weights keep that count, so the left/right difference
    stays informative as the memory fills (docs/exp1.md, "The mushroom body in other worlds").
    """

    name = "partial_depression"

    def __init__(self, rate: float = 0.25, levels: int = 4) -> None:
        if not 0.0 < rate <= 1.0:
            raise ValueError(f"mushroom.depression_rate must be in (0, 1]; got {rate!r}")
        if isinstance(levels, bool) or not isinstance(levels, int) or not 2 <= levels <= 256:
            raise ValueError(f"mushroom.depression_levels must be an integer 2..256; got "
                             f"{levels!r}")
        self.rate = float(rate)
        self.levels = levels

    @property
    def gains(self) -> np.ndarray:
        return ((1.0 - self.rate) ** np.arange(self.levels)).astype(np.float32)


def bits_per_synapse(levels: int) -> int:
    """Bits a memory file spends on a synapse with this many levels."""
    return max(1, math.ceil(math.log2(levels)))


LEARNING_RULES: dict[str, type[LearningRule]] = {
    rule.name: rule for rule in (OneShotDepression, PartialDepression)}


def make_learning_rule(name: str, rate: float = 0.25, levels: int = 4) -> LearningRule:
    """The rule `name`; `rate` and `levels` are used by partial depression only."""
    if name == PartialDepression.name:
        return PartialDepression(rate, levels)
    try:
        return LEARNING_RULES[name]()
    except KeyError:
        raise ValueError(
            f"unknown learning_rule {name!r}; expected one of {', '.join(LEARNING_RULES)}"
        ) from None
