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

Single-threaded by design (one renderer per process; batch experiments parallelise over worlds
or processes). The kernels are compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .fisheye import body_to_world, pixel_rays
from .shading import ground_color, sky_color
from .world import World

_SKY = -1
_GROUND = -2
_OUTSIDE = -3


@njit(cache=True)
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


@njit(cache=True, error_model="numpy")
def zenith_angle(horizontal, up):
    """atan2(horizontal, up) for horizontal >= 0, within 1e-7 rad, several times faster than
    libm's (whose calls were half the per-triangle cost). It only places triangles' bounds,
    which are padded; pixel coverage is decided by exact ray tests.

    Reduced to atan(x), 0 <= x <= 1, then by atan(x) = pi/6 + atan((sqrt(3) x - 1) / (x +
    sqrt(3))) to |x| <= tan(pi/12), where five odd Taylor terms leave < 0.27**11 / 11 = 5e-8.
    """
    # Selects rather than branches, so that loops over many triangles run several at once.
    a = abs(up)
    flip = horizontal > a
    numerator = a if flip else horizontal
    denominator = horizontal if flip else a
    x = numerator / denominator if denominator > 0.0 else 0.0
    reduced = x > 0.2679491924311227  # tan(pi/12)
    x = (1.7320508075688772 * x - 1.0) / (x + 1.7320508075688772) if reduced else x
    offset = math.pi / 6.0 if reduced else 0.0
    x2 = x * x
    angle = offset + x * (1.0 - x2 * (1.0 / 3.0 - x2 * (0.2 - x2 * (1.0 / 7.0 - x2 / 9.0))))
    angle = math.pi / 2.0 - angle if flip else angle
    return math.pi - angle if up < 0.0 else angle


@njit(cache=True, error_model="numpy")
def _project(x, y, z, fov_half, radius):
    """Image (u, v) and zenith angle of the camera-frame direction (x, y, z), any length."""
    horizontal = math.sqrt(x * x + y * y)
    zenith = zenith_angle(horizontal, z)
    # The zenith or the nadir: the centre (a select, as in `zenith_angle`).
    scale = zenith / fov_half * radius / horizontal if horizontal >= 1e-12 else 0.0
    return radius - scale * y, radius - scale * x, zenith


@njit(cache=True)
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True)
def _arc_bounds(ax, ay, az, bx, by, bz, steps, fov_half, radius, bounds):
    """Grow bounds (u_min, u_max, v_min, v_max) by ``steps`` samples of the image of the arc
    between unit directions a and b (the image of a straight edge), b itself excluded."""
    for k in range(1, steps):
        s = k / steps
        # Interpolating unit directions linearly stays on their great circle (up to length).
        u, v, _ = _project(ax + s * (bx - ax), ay + s * (by - ay), az + s * (bz - az), fov_half,
                           radius)
        bounds[0] = min(bounds[0], u)
        bounds[1] = max(bounds[1], u)
        bounds[2] = min(bounds[2], v)
        bounds[3] = max(bounds[3], v)


# What `_set_up` computes per triangle: rows of its (row, triangle in the block) array.
_UNIT = 0  # 9 rows: unit direction of corner k, axis m, at row _UNIT + 3 k + m
_U_MIN, _U_MAX, _V_MIN, _V_MAX = 9, 10, 11, 12  # image bounds of the corners
_HIGHEST = 13  # smallest zenith angle of a corner
_CHORD = 14  # longest chord between the corners' unit directions
_P, _Q, _S = 15, 18, 21  # 3 rows each: the ray test's vectors (see `_set_up`)
_K = 24  # the ray test's numerator: distance = K / det
_NEAREST = 25  # distance from the lens to the triangle's plane
_N_SETUP = 26
# Triangles set up together; their values stay in L1 cache for the pixel loops. A compile-time
# constant, so that the compiler can see that no row of a block overlaps another and vectorise.
_BLOCK = 256


def corner_blocks(triangles: np.ndarray) -> np.ndarray:
    """Triangles (T, 3 corners, 3 axes) as `_set_up` reads them: float64 (blocks, 9, _BLOCK)
    flattened, row 3 k + m of a block holding axis m of corner k of its triangles. The last
    block is padded with degenerate triangles at the origin, which cover no pixel."""
    count = len(triangles)
    blocks = np.zeros((-(-count // _BLOCK) * _BLOCK, 9))
    blocks[:count] = np.asarray(triangles, np.float64).reshape(count, 9)
    return np.ascontiguousarray(blocks.reshape(-1, _BLOCK, 9).transpose(0, 2, 1)).ravel()


@njit(cache=True)
def _camera_frame(corners, index, origin, rot):
    """The corner at rows index, index + _BLOCK, index + 2 _BLOCK of ``corners`` in the camera
    frame: rot.T @ (vertex - origin), with rot's nine entries row by row."""
    wx = corners[index] - origin[0]
    wy = corners[index + _BLOCK] - origin[1]
    wz = corners[index + 2 * _BLOCK] - origin[2]
    return (rot[0] * wx + rot[3] * wy + rot[6] * wz,
            rot[1] * wx + rot[4] * wy + rot[7] * wz,
            rot[2] * wx + rot[5] * wy + rot[8] * wz)


@njit(cache=True)
def _direction(x, y, z):
    """The unit vector along (x, y, z) (the lens itself: a tiny vector's multiple)."""
    inverse = 1.0 / max(math.sqrt(x ** 2 + y ** 2 + z ** 2), 1e-12)
    return x * inverse, y * inverse, z * inverse


@njit(cache=True)
def _squared_distance(a, b):
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2


@njit(cache=True, error_model="numpy")
def _set_up(corners, block, origin_array, rot_array, fov_half, radius, setup):
    """The per-triangle values (rows `_UNIT` .. `_NEAREST`) of the triangles of one block of
    ``corners`` (`corner_blocks`) into ``setup``, flat (row, triangle in the block).

    Straight-line code with selects, no branches or inner loops, so that the compiler sets up
    several triangles at once (SIMD).
    """
    origin = (origin_array[0], origin_array[1], origin_array[2])
    rot = (rot_array[0, 0], rot_array[0, 1], rot_array[0, 2], rot_array[1, 0], rot_array[1, 1],
           rot_array[1, 2], rot_array[2, 0], rot_array[2, 1], rot_array[2, 2])
    base = block * 9 * _BLOCK
    for c in range(_BLOCK):
        ax, ay, az = _camera_frame(corners, base + c, origin, rot)
        bx, by, bz = _camera_frame(corners, base + 3 * _BLOCK + c, origin, rot)
        cx, cy, cz = _camera_frame(corners, base + 6 * _BLOCK + c, origin, rot)
        a = _direction(ax, ay, az)
        b = _direction(bx, by, bz)
        d = _direction(cx, cy, cz)
        au, av, a_zenith = _project(a[0], a[1], a[2], fov_half, radius)
        bu, bv, b_zenith = _project(b[0], b[1], b[2], fov_half, radius)
        du, dv, d_zenith = _project(d[0], d[1], d[2], fov_half, radius)
        for m in range(3):
            setup[(_UNIT + m) * _BLOCK + c] = a[m]
            setup[(_UNIT + 3 + m) * _BLOCK + c] = b[m]
            setup[(_UNIT + 6 + m) * _BLOCK + c] = d[m]
        setup[_U_MIN * _BLOCK + c] = min(au, bu, du)
        setup[_U_MAX * _BLOCK + c] = max(au, bu, du)
        setup[_V_MIN * _BLOCK + c] = min(av, bv, dv)
        setup[_V_MAX * _BLOCK + c] = max(av, bv, dv)
        setup[_HIGHEST * _BLOCK + c] = min(a_zenith, b_zenith, d_zenith)
        chord2 = max(_squared_distance(a, b), _squared_distance(b, d), _squared_distance(d, a))
        setup[_CHORD * _BLOCK + c] = math.sqrt(chord2)
        e1x, e1y, e1z = bx - ax, by - ay, bz - az
        e2x, e2y, e2z = cx - ax, cy - ay, cz - az
        # Moeller-Trumbore with the ray starting at the lens (s = -a), rearranged so that a
        # pixel's ray d costs three dot products with per-triangle vectors:
        # det = d.P, u * det = d.Q, v * det = d.S and distance = K / det.
        p = _cross(e2x, e2y, e2z, e1x, e1y, e1z)
        q = _cross(e2x, e2y, e2z, -ax, -ay, -az)
        s = _cross(-ax, -ay, -az, e1x, e1y, e1z)
        k_num = e2x * s[0] + e2y * s[1] + e2z * s[2]
        # A ray hits in front of the lens only where det has the sign of K: make both positive.
        sign = -1.0 if k_num < 0 else 1.0
        for m in range(3):
            setup[(_P + m) * _BLOCK + c] = sign * p[m]
            setup[(_Q + m) * _BLOCK + c] = sign * q[m]
            setup[(_S + m) * _BLOCK + c] = sign * s[m]
        setup[_K * _BLOCK + c] = sign * k_num
        # No ray meets the triangle nearer than its plane.
        setup[_NEAREST * _BLOCK + c] = sign * k_num / math.sqrt(p[0] ** 2 + p[1] ** 2 + p[2] ** 2)


@njit(cache=True)
def _chord2(setup, c, k, n):
    """Squared chord between the unit directions of corners k and n of triangle c of a block."""
    total = 0.0
    for m in range(3):
        total += (setup[(_UNIT + 3 * k + m) * _BLOCK + c]
                  - setup[(_UNIT + 3 * n + m) * _BLOCK + c]) ** 2
    return total


@njit(cache=True, error_model="numpy")
def _rasterise(corners, count, origin, rot, planar_rays, fov_half, max_chord, pad, setup,
               depth, ident):
    """Draw the ``count`` triangles of ``corners`` (`corner_blocks`) into the depth buffer (see
    the module docstring), a block at a time: set up (`_set_up`), then bounded and tested."""
    size = depth.shape[0]
    radius = size / 2.0
    bounds = np.empty(4)
    for block in range(-(-count // _BLOCK)):
        _set_up(corners, block, origin, rot, fov_half, radius, setup)
        for c in range(min(_BLOCK, count - block * _BLOCK)):
            chord = setup[_CHORD * _BLOCK + c]
            # The triangle's directions lie within its angular size (<= 1.02 x the longest
            # chord, for chords below 0.6) of every corner: skip it when wholly below the field.
            if chord < 0.6 and setup[_HIGHEST * _BLOCK + c] - 1.02 * chord > fov_half:
                continue
            if setup[_K * _BLOCK + c] < 1e-15:
                continue  # degenerate, or its plane passes through the lens: covers no pixel
            for m in range(4):
                bounds[m] = setup[(_U_MIN + m) * _BLOCK + c]
            if chord > max_chord:
                _bound_long_edges(setup, c, max_chord, fov_half, radius, bounds)
            # Pixel centres are at integer + 0.5; ``pad`` covers the arcs bulging between samples.
            j0 = max(0, math.ceil(bounds[0] - pad - 0.5))
            j1 = min(size - 1, math.floor(bounds[1] + pad - 0.5))
            i0 = max(0, math.ceil(bounds[2] - pad - 0.5))
            i1 = min(size - 1, math.floor(bounds[3] + pad - 0.5))
            _test_pixels(setup, c, block * _BLOCK + c, i0, i1, j0, j1, planar_rays, depth, ident)


@njit(cache=True)
def _bound_long_edges(setup, c, max_chord, fov_half, radius, bounds):
    """Grow the bounds of triangle c of a block by the arcs its long edges draw in the image;
    the whole image when the image wraps round the nadir."""
    unit = np.empty(9)
    for row in range(9):
        unit[row] = setup[(_UNIT + row) * _BLOCK + c]
    for k in range(3):
        n = (k + 1) % 3
        steps = math.ceil(math.sqrt(_chord2(setup, c, k, n)) / max_chord)
        _arc_bounds(unit[3 * k], unit[3 * k + 1], unit[3 * k + 2], unit[3 * n], unit[3 * n + 1],
                    unit[3 * n + 2], steps, fov_half, radius, bounds)
    # If the ray straight down, (0, 0, -1), hits the triangle, its image wraps round the nadir
    # and the boundary no longer bounds it.
    pz = setup[(_P + 2) * _BLOCK + c]
    qz = setup[(_Q + 2) * _BLOCK + c]
    sz = setup[(_S + 2) * _BLOCK + c]
    if -pz > 0 and -qz >= 0 and -sz >= 0 and -qz - sz <= -pz:
        bounds[0], bounds[1], bounds[2], bounds[3] = 0.0, 2.0 * radius, 0.0, 2.0 * radius


@njit(cache=True, error_model="numpy")
def _test_pixels(setup, c, t, i0, i1, j0, j1, planar_rays, depth, ident):
    """The exact ray test of triangle t, c of its block, at pixels i0..i1 x j0..j1."""
    px, py, pz = setup[_P * _BLOCK + c], setup[(_P + 1) * _BLOCK + c], setup[(_P + 2) * _BLOCK + c]
    qx, qy, qz = setup[_Q * _BLOCK + c], setup[(_Q + 1) * _BLOCK + c], setup[(_Q + 2) * _BLOCK + c]
    sx, sy, sz = setup[_S * _BLOCK + c], setup[(_S + 1) * _BLOCK + c], setup[(_S + 2) * _BLOCK + c]
    k_num, nearest = setup[_K * _BLOCK + c], setup[_NEAREST * _BLOCK + c]
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            dx, dy, dz = planar_rays[0, i, j], planar_rays[1, i, j], planar_rays[2, i, j]
            det = dx * px + dy * py + dz * pz
            un = dx * qx + dy * qy + dz * qz
            vn = dx * sx + dy * sy + dz * sz
            distance = k_num / det
            old = depth[i, j]
            wins = ((old > nearest) & (det > 0.0) & (un >= 0.0) & (vn >= 0.0)
                    & (un + vn <= det) & (distance < old))
            depth[i, j] = distance if wins else old
            ident[i, j] = t if wins else ident[i, j]


@njit(cache=True)
def _sky_colours(world_rays, sky, sky_rgb):
    """The sky's colour (3, S, S) along every pixel's ray. It depends only on the rays' world z,
    which pitch and roll set and the heading does not, so it is kept between renders."""
    for i in range(world_rays.shape[1]):
        for j in range(world_rays.shape[2]):
            sky_rgb[0, i, j], sky_rgb[1, i, j], sky_rgb[2, i, j] = sky_color(world_rays[2, i, j],
                                                                             sky)


@njit(cache=True)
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


@njit(cache=True)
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
        self._setup = np.empty(_N_SETUP * _BLOCK)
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
