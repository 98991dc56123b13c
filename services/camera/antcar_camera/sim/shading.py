"""Per-pixel colours of the ground plane and the sky, shared by the renderer and the reference.

Both are functions of the view ray only, so the rasteriser and the ray caster colour every ground
and sky pixel with the same formula. They are compiled with numba (they run once per pixel inside
the renderer) and are ordinary callables from Python for the reference.

Ground: the plane z = 0 with a two-octave value-noise texture over ground coordinates (cells of
``cell_m`` and 4 x ``cell_m``), so the near field has patches that move with the robot like real
soil or tarmac. Its contrast fades as exp(-distance / fade_m): far ground carries detail finer than
a pixel, and fading it stands in for the averaging a real lens does. Beyond FADE_CUTOFF fade
lengths the texture is skipped (it is below 0.1 % contrast there).

Sky: horizon colour blending to zenith colour with sin(elevation) ** exponent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from antcar.jit import compiled

FADE_CUTOFF = 7.0


@dataclass(frozen=True)
class GroundModel:
    """The ground plane's mean colour and texture. ``seed`` picks the texture pattern."""

    rgb: tuple[float, float, float] = (0.45, 0.40, 0.32)
    contrast: float = 0.3
    cell_m: float = 0.25
    fade_m: float = 15.0
    seed: int = 0

    def params(self) -> np.ndarray:
        """Packed for the compiled shader: r, g, b, contrast, cell_m, fade_m, seed."""
        return np.array([*self.rgb, self.contrast, self.cell_m, self.fade_m, self.seed], float)


@dataclass(frozen=True)
class SkyModel:
    """Sky colour gradient from the horizon to the zenith."""

    zenith_rgb: tuple[float, float, float] = (0.30, 0.50, 0.85)
    horizon_rgb: tuple[float, float, float] = (0.78, 0.84, 0.92)
    exponent: float = 0.5

    def params(self) -> np.ndarray:
        """Packed for the compiled shader: zenith rgb, horizon rgb, exponent."""
        return np.array([*self.zenith_rgb, *self.horizon_rgb, self.exponent], float)


@compiled
def _lattice_value(ix, iy, seed):
    """A pseudo-random value in [0, 1) per integer lattice point (integer hash, exact anywhere)."""
    h = (ix * 374761393 + iy * 668265263 + seed * 1442695041) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return h / 4294967296.0


@compiled
def value_noise(x, y, seed):
    """Smooth noise in [0, 1): lattice values blended with a smoothstep."""
    ix = math.floor(x)
    iy = math.floor(y)
    fx = x - ix
    fy = y - iy
    sx = fx * fx * (3.0 - 2.0 * fx)
    sy = fy * fy * (3.0 - 2.0 * fy)
    top = _lattice_value(ix, iy, seed) * (1 - sx) + _lattice_value(ix + 1, iy, seed) * sx
    bottom = _lattice_value(ix, iy + 1, seed) * (1 - sx) + _lattice_value(ix + 1, iy + 1, seed) * sx
    return top * (1 - sy) + bottom * sy


@compiled
def ground_color(gx, gy, distance, params):
    """RGB in [0, 1] of the ground at (gx, gy) seen from ``distance`` m (GroundModel.params)."""
    r, g, b = params[0], params[1], params[2]
    contrast, cell, fade = params[3], params[4], params[5]
    if contrast == 0.0 or distance > FADE_CUTOFF * fade:
        return r, g, b
    seed = int(params[6])
    fine = value_noise(gx / cell, gy / cell, seed)
    coarse = value_noise(gx / (4.0 * cell), gy / (4.0 * cell), seed + 1)
    gain = 1.0 + contrast * (2.0 * (0.65 * fine + 0.35 * coarse) - 1.0) * math.exp(-distance / fade)
    return min(max(r * gain, 0.0), 1.0), min(max(g * gain, 0.0), 1.0), min(max(b * gain, 0.0), 1.0)


@compiled
def sky_color(up, params):
    """RGB in [0, 1] of the sky along a ray whose world z component is ``up`` (SkyModel.params)."""
    mix = max(up, 0.0) ** params[6]
    return (
        params[3] + (params[0] - params[3]) * mix,
        params[4] + (params[1] - params[4]) * mix,
        params[5] + (params[2] - params[5]) * mix,
    )
