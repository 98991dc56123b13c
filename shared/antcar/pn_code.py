"""The PN code: what the numbers of a PN vector mean (docs/configuration.md)."""

from __future__ import annotations

from dataclasses import dataclass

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

    def __str__(self) -> str:
        return (f"R={self.resolution} {self.channel} normalisation={self.normalisation} "
                f"mask={self.mask_inner}..{self.mask_outer}")
