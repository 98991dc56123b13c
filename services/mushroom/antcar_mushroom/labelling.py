"""Which views are learned, and under which label (the mushroom service's learn mode).

- `Labeller`: the label of a view, from the nest spin, an operator label for a whole walk, or
  the paired `HomeVector` (refused when invalid, missing, stale or unlabelled).
- `ViewSpacing`: one view learned per `learn_every` offered.
"""

from __future__ import annotations

import math
from collections import Counter

from antcar.messages import HomeVector, Thumbnail
from antcar_mushroom.labels import Label


class Labeller:
    """Which label, if any, a view is learned under in learn mode (see the module docstring)."""

    SOURCES = ("pi", "left", "right")

    def __init__(self, staleness_s: float):
        self.source = "pi"
        self.learning_nest = False
        self.staleness_ns = int(staleness_s * 1e9)
        self.refused: Counter[str] = Counter()

    def label(self, thumbnail: Thumbnail, vector: HomeVector | None) -> Label | None:
        if self.learning_nest:
            return Label.NEST
        if self.source != "pi":
            return Label.parse(self.source)
        if vector is None:
            return self._refuse("no_home_vector")
        if not vector.valid:
            return self._refuse("invalid_home_vector")
        if abs(thumbnail.header.stamp_ns - vector.header.stamp_ns) > self.staleness_ns:
            return self._refuse("stale_home_vector")
        if vector.label == "none":
            return self._refuse("unlabelled_home_vector")
        return Label.parse(vector.label)

    def _refuse(self, reason: str) -> None:
        self.refused[reason] += 1
        return None


class ViewSpacing:
    """Which of the views offered for learning are learned: one per `every` (a float >= 1).

    Offered view i is learned when floor(i / every) steps up, so the first one always is and
    n offered views give ceil(n / every) learned ones, evenly spread.
    """

    def __init__(self, every: float = 1.0):
        if not every >= 1.0:
            raise ValueError(f"learn_every must be >= 1, got {every}")
        self.every = every
        self.offered = 0

    def take(self) -> bool:
        """Offer the next view: whether it is to be learned."""
        i = self.offered
        self.offered += 1
        return math.floor(i / self.every) != math.floor((i - 1) / self.every)
