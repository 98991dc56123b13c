"""The PN code: what the numbers of a PN vector mean (docs/configuration.md)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

CHANNELS = ("red", "green", "blue", "gray")  # of the camera image the optic lobes read
NORMALISATIONS = ("none", "ring")  # what the optic lobes do to a PN vector after the mask


@dataclass(frozen=True)
class PNCode:
    """What the numbers of a PN vector mean: the optic-lobe parameters that decide which pixel
    is which PN and how it is scaled. A memory learned under one code gives wrong answers (not
    errors) to views of another, so the code travels in every `Thumbnail` and is stored in the
    memory file's header, and the mushroom service compares them."""

    resolution: int  # R, the side of the PN image
    channel: str
    normalisation: str
    mask_outer: float  # the kept annulus, fractions of R/2
    mask_inner: float

    def to_list(self) -> list:
        """The code as the plain list the memory-file header stores."""
        return [int(self.resolution), self.channel, self.normalisation, float(self.mask_outer),
                float(self.mask_inner)]

    @property
    def n_pn(self) -> int:
        """How many PNs the code has: the pixels its mask keeps."""
        return int(disk_mask(self.resolution, self.mask_outer, self.mask_inner).sum())

    def pns_within(self, outer: float) -> np.ndarray:
        """int (m,): the indices of the PNs whose pixels lie within `outer` (a fraction of R/2,
        as `mask_outer`), in PN order."""
        kept = disk_mask(self.resolution, self.mask_outer, self.mask_inner)
        return np.flatnonzero(disk_mask(self.resolution, outer, self.mask_inner)[kept])

    def __str__(self) -> str:
        return (f"R={self.resolution} {self.channel} normalisation={self.normalisation} "
                f"mask={self.mask_inner}..{self.mask_outer}")


@lru_cache(maxsize=16)
def _disk_mask_cached(size: int, outer: float, inner: float) -> np.ndarray:
    rows, cols = np.mgrid[:size, :size]
    centre = (size - 1) / 2.0
    radius = np.hypot(rows - centre, cols - centre)
    half = size / 2.0
    mask = (radius <= outer * half) & (radius >= inner * half)
    mask.setflags(write=False)
    return mask


def disk_mask(size: int, outer: float = 1.0, inner: float = 0.0) -> np.ndarray:
    """Boolean (size, size) annulus of pixel centres with inner*size/2 <= r <= outer*size/2: the
    pixels that are PNs, in row-major order (the optic lobes' mask)."""
    return _disk_mask_cached(int(size), float(outer), float(inner))
