"""A z-buffer triangle rasteriser that draws straight into the 220-degree fisheye image.

How it works (one call of the compiled kernel per view):

1. Every pixel of the supersampled image has a fixed view ray in the camera frame
   (`fisheye.pixel_rays`); turned into the world by the robot's attitude, rays pointing down hit
   the ground plane z = 0, whose distance seeds the depth buffer, and rays pointing up see the
   sky (infinite depth).
2. Each triangle is moved into the camera frame and its corners are projected with the
   equidistant model. The projection bends straight edges into curves, so an edge longer than
   ``arc_step_deg`` of visual angle is sampled along its arc every ``arc_step_deg``; the
   bounding box of these image points, padded by the worst bulge of an arc between samples, is
   where the triangle can be. A triangle round the nadir (the straight-down ray hits it) has a
   wrapped image and gets the whole image as its box; triangles wholly below the 220-degree
   field are skipped.
3. Inside that box every pixel's ray is tested against the triangle exactly (Moeller-Trumbore,
   rearranged to three dot products per pixel) and the hit distance goes through the depth test.
   We chose this over subdividing triangles into small flat pieces (tried first): coverage and
   depth are exact whatever the edge curvature, triangles behind or round the lens need no
   clipping, and it was faster (subdivision made tens of thousands of pieces for a city view).
4. Pixels are coloured by what won the depth test (a triangle's flat colour, the ground shader
   or the sky shader, `shading`) and averaged over ``supersample`` x ``supersample`` blocks.
   Pixels outside the image circle are black, as on the real camera.

What makes it fast (each change kept the images bit-identical against the renderer before it,
checked on 40 views of each of the five worlds of the suite and on tilted views in Seville):
the per-triangle work of step 2 runs for a block of triangles at a time in straight-line code
without branches (`triangle_setup`), which the compiler turns into SIMD code over several
triangles; and the sky's colours, which depend on the attitude but not on the position or
heading, are kept between renders. What was tried and not kept: branch-free pixel tests
(the same speed: rows are 3-4 pixels, too short for SIMD), a coarser arc step, and rendering without
supersampling (0.6 ms instead of 1.0 ms in Seville, but the PN vector moves by 26%).

Single-threaded by design (one renderer per process; batch experiments parallelise over worlds
or processes). The kernels are compiled on first use and cached on disk where the process can
write (`antcar.jit.compiled`).
"""

from __future__ import annotations

import math

import numpy as np

from antcar.jit import compiled

from .fisheye import body_to_world, pixel_rays
from .shading import ground_color, sky_color
from .triangle_setup import (
    BLOCK,
    CHORD,
    HIGHEST,
    N_SETUP,
    NEAREST,
    U_MIN,
    K,
    P,
    Q,
    S,
    bound_long_edges,
    corner_blocks,
    set_up,
)
from .world import World

_SKY = -1
_GROUND = -2
_OUTSIDE = -3


@compiled
def _init_buffers(rays, inside, rot, height, world_rays, depth, ident):
    """World-frame rays; depth and what is seen before any triangle: ground, sky or nothing."""
    size = rays.shape[1]
    for i in range(size):
        for j in range(size):
            x, y, z = rays[0, i, j], rays[1, i, j], rays[2, i, j]
            for m in range(3):
                world_rays[m, i, j] = rot[m, 0] * x + rot[m, 1] * y + rot[m, 2] * z
            up = world_rays[2, i, j]
            if not inside[i, j]:
                depth[i, j] = 0.0  # nothing can be nearer: no triangle is drawn here
                ident[i, j] = _OUTSIDE
            elif up < 0.0:
                depth[i, j] = height / -up
                ident[i, j] = _GROUND
            else:
                depth[i, j] = np.inf
                ident[i, j] = _SKY


@compiled(error_model="numpy")
def _rasterise(corners, count, origin, rot, planar_rays, fov_half, max_chord, pad, setup,
               depth, ident):
    """Draw the ``count`` triangles of ``corners`` (`corner_blocks`) into the depth buffer (see
    the module docstring), a block at a time: set up (`set_up`), then bounded and tested."""
    size = depth.shape[0]
    radius = size / 2.0
    bounds = np.empty(4)
    for block in range(-(-count // BLOCK)):
        set_up(corners, block, origin, rot, fov_half, radius, setup)
        for c in range(min(BLOCK, count - block * BLOCK)):
            chord = setup[CHORD * BLOCK + c]
            # The triangle's directions lie within its angular size (<= 1.02 x the longest
            # chord, for chords below 0.6) of every corner: skip it when wholly below the field.
            if chord < 0.6 and setup[HIGHEST * BLOCK + c] - 1.02 * chord > fov_half:
                continue
            if setup[K * BLOCK + c] < 1e-15:
                continue  # degenerate, or its plane passes through the lens: covers no pixel
            for m in range(4):
                bounds[m] = setup[(U_MIN + m) * BLOCK + c]
            if chord > max_chord:
                bound_long_edges(setup, c, max_chord, fov_half, radius, bounds)
            # Pixel centres are at integer + 0.5; ``pad`` covers the arcs bulging between samples.
            j0 = max(0, math.ceil(bounds[0] - pad - 0.5))
            j1 = min(size - 1, math.floor(bounds[1] + pad - 0.5))
            i0 = max(0, math.ceil(bounds[2] - pad - 0.5))
            i1 = min(size - 1, math.floor(bounds[3] + pad - 0.5))
            _test_pixels(setup, c, block * BLOCK + c, i0, i1, j0, j1, planar_rays, depth, ident)


@compiled(error_model="numpy")
def _test_pixels(setup, c, t, i0, i1, j0, j1, planar_rays, depth, ident):
    """The exact ray test of triangle t, c of its block, at pixels i0..i1 x j0..j1."""
    px, py, pz = setup[P * BLOCK + c], setup[(P + 1) * BLOCK + c], setup[(P + 2) * BLOCK + c]
    qx, qy, qz = setup[Q * BLOCK + c], setup[(Q + 1) * BLOCK + c], setup[(Q + 2) * BLOCK + c]
    sx, sy, sz = setup[S * BLOCK + c], setup[(S + 1) * BLOCK + c], setup[(S + 2) * BLOCK + c]
    k_num, nearest = setup[K * BLOCK + c], setup[NEAREST * BLOCK + c]
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            if depth[i, j] <= nearest:
                continue  # no ray meets the triangle nearer than its plane
            dx, dy, dz = planar_rays[0, i, j], planar_rays[1, i, j], planar_rays[2, i, j]
            det = dx * px + dy * py + dz * pz
            if det <= 0.0:
                continue
            un = dx * qx + dy * qy + dz * qz
            vn = dx * sx + dy * sy + dz * sz
            if un < 0.0 or vn < 0.0 or un + vn > det:
                continue
            distance = k_num / det
            if distance < depth[i, j]:
                depth[i, j] = distance
                ident[i, j] = t


@compiled
def _sky_colours(world_rays, sky, sky_rgb):
    """The sky's colour (3, S, S) along every pixel's ray. It depends only on the rays' world z,
    which pitch and roll set and the heading does not, so it is kept between renders."""
    for i in range(world_rays.shape[1]):
        for j in range(world_rays.shape[2]):
            sky_rgb[0, i, j], sky_rgb[1, i, j], sky_rgb[2, i, j] = sky_color(world_rays[2, i, j],
                                                                             sky)


@compiled
def _shade(colors, origin, world_rays, depth, ident, ground, sky_rgb, out):
    """Colour each supersampled pixel and average blocks into the uint8 image ``out``."""
    size = out.shape[0]
    factor = world_rays.shape[1] // size
    norm = 255.0 / (factor * factor)
    for oi in range(size):
        for oj in range(size):
            r = 0.0
            g = 0.0
            b = 0.0
            for si in range(factor):
                for sj in range(factor):
                    i = oi * factor + si
                    j = oj * factor + sj
                    what = ident[i, j]
                    if what >= 0:
                        r += colors[what, 0]
                        g += colors[what, 1]
                        b += colors[what, 2]
                    elif what == _GROUND:
                        t = depth[i, j]
                        pr, pg, pb = ground_color(origin[0] + t * world_rays[0, i, j],
                                                  origin[1] + t * world_rays[1, i, j], t, ground)
                        r += pr
                        g += pg
                        b += pb
                    elif what == _SKY:
                        r += sky_rgb[0, i, j]
                        g += sky_rgb[1, i, j]
                        b += sky_rgb[2, i, j]
            out[oi, oj, 0] = min(255, int(r * norm + 0.5))
            out[oi, oj, 1] = min(255, int(g * norm + 0.5))
            out[oi, oj, 2] = min(255, int(b * norm + 0.5))


@compiled
def _render(corners, count, colors, origin, rot, rays, inside, fov_half, max_chord, pad,
            ground, sky, new_attitude, setup, world_rays, depth, ident, sky_rgb, out):
    _init_buffers(rays, inside, rot, origin[2], world_rays, depth, ident)
    if new_attitude:
        _sky_colours(world_rays, sky, sky_rgb)
    _rasterise(corners, count, origin, rot, rays, fov_half, max_chord, pad, setup, depth, ident)
    _shade(colors, origin, world_rays, depth, ident, ground, sky_rgb, out)


class FisheyeRenderer:
    """Renders the robot's fisheye view of a `World` (image convention: `optic_lobes`).

    size: output side in pixels (the image circle is inscribed).
    supersample: the view is drawn at size * supersample and area-averaged (anti-aliasing).
    fov_deg: lens field of view, edge to edge.
    camera_height: lens height above the ground, metres.
    arc_step_deg: sampling step along the image of long edges when bounding a triangle.
    """

    def __init__(self, world: World, size: int = 64, supersample: int = 2,
                 fov_deg: float = 220.0, camera_height: float = 0.3,
                 arc_step_deg: float = 6.0) -> None:
        if size < 2 or supersample < 1:
            raise ValueError(f"size={size} must be >= 2 and supersample={supersample} >= 1")
        if not 0 < fov_deg < 360:
            raise ValueError(f"fov_deg={fov_deg} must be in (0, 360)")
        if not camera_height > 0:
            raise ValueError(f"camera_height={camera_height} must be > 0 (above the ground)")
        self.world = world
        self.size = size
        self.supersample = supersample
        self.fov_deg = fov_deg
        self.camera_height = camera_height
        self._n_triangles = len(world.triangles)
        self._corners = corner_blocks(world.triangles)
        self._colors = world.colors.astype(np.float64)
        self._ground = world.ground.params()
        self._sky = world.sky.params()
        rays, self._inside = pixel_rays(size * supersample, fov_deg)
        # Planar (3, S, S): each component contiguous for the per-pixel loops.
        self._rays = np.ascontiguousarray(rays.transpose(2, 0, 1))
        self._fov_half = math.radians(fov_deg) / 2.0
        self._max_chord = 2.0 * math.sin(math.radians(arc_step_deg) / 2.0)
        # Worst bulge of a sampled edge arc beyond its chord, measured over random arcs in the
        # field: 0.12 px for 6-degree arcs in a 128 px image, growing with size * angle^2.
        self._pad = 1e-3 * size * supersample * (arc_step_deg / 6.0) ** 2 + 0.05
        full = size * supersample
        self._world_rays = np.empty((3, full, full))
        self._depth = np.empty((full, full))
        self._ident = np.empty((full, full), np.int64)
        self._setup = np.empty(N_SETUP * BLOCK)
        self._sky_rgb = np.empty((3, full, full))
        self._sky_attitude: tuple[float, float] | None = None  # (pitch, roll) of _sky_rgb

    @property
    def n_triangles(self) -> int:
        return self._n_triangles

    def render(self, x: float, y: float, heading: float, pitch: float = 0.0,
               roll: float = 0.0) -> np.ndarray:
        """The RGB uint8 (size, size, 3) view from (x, y) at ``heading`` (rad, CCW from world x);
        pitch (nose down) and roll (right side down) in radians."""
        pose = (x, y, heading, pitch, roll)
        if not all(math.isfinite(v) for v in pose):
            raise ValueError(f"render pose must be finite numbers; got {pose}")
        out = np.empty((self.size, self.size, 3), np.uint8)
        origin = np.array([x, y, self.camera_height], float)
        new_attitude = (pitch, roll) != self._sky_attitude
        self._sky_attitude = (pitch, roll)
        _render(self._corners, self._n_triangles, self._colors, origin,
                body_to_world(heading, pitch, roll), self._rays, self._inside, self._fov_half,
                self._max_chord, self._pad, self._ground, self._sky, new_attitude, self._setup,
                self._world_rays, self._depth, self._ident, self._sky_rgb, out)
        return out

    def render_batch(self, poses: np.ndarray) -> np.ndarray:
        """Views (B, size, size, 3) for poses (B, 3) of (x, y, heading) or (B, 5) with pitch,
        roll."""
        poses = np.asarray(poses, float)
        if poses.ndim != 2 or poses.shape[1] not in (3, 5):
            raise ValueError(f"poses must be (B, 3) or (B, 5); got shape {poses.shape}")
        frames = np.empty((len(poses), self.size, self.size, 3), np.uint8)
        for k, pose in enumerate(poses):
            frames[k] = self.render(*pose)
        return frames
