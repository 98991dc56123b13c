"""The rasteriser's per-triangle work, a block of triangles at a time (`FisheyeRenderer`,
antcar_camera.sim.render, has the method).

For each triangle of a block, `set_up` computes where its corners fall in the image, its
angular size and the vectors of its exact ray test, in straight-line code without branches
(only selects), so that the compiler runs it on several triangles at once (SIMD). The triangles
are laid out for it once per world (`corner_blocks`); `bound_long_edges` widens the bounds of
a triangle whose edges are long enough to bend in the image.
"""

from __future__ import annotations

import math

import numpy as np

from antcar.jit import compiled


@compiled(error_model="numpy")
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


@compiled(error_model="numpy")
def project(x, y, z, fov_half, radius):
    """Image (u, v) and zenith angle of the camera-frame direction (x, y, z), any length."""
    horizontal = math.sqrt(x * x + y * y)
    zenith = zenith_angle(horizontal, z)
    # The zenith or the nadir: the centre (a select, as in `zenith_angle`).
    scale = zenith / fov_half * radius / horizontal if horizontal >= 1e-12 else 0.0
    return radius - scale * y, radius - scale * x, zenith


@compiled
def cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@compiled
def arc_bounds(ax, ay, az, bx, by, bz, steps, fov_half, radius, bounds):
    """Grow bounds (u_min, u_max, v_min, v_max) by ``steps`` samples of the image of the arc
    between unit directions a and b (the image of a straight edge), b itself excluded."""
    for k in range(1, steps):
        s = k / steps
        # Interpolating unit directions linearly stays on their great circle (up to length).
        u, v, _ = project(ax + s * (bx - ax), ay + s * (by - ay), az + s * (bz - az), fov_half,
                           radius)
        bounds[0] = min(bounds[0], u)
        bounds[1] = max(bounds[1], u)
        bounds[2] = min(bounds[2], v)
        bounds[3] = max(bounds[3], v)


# What `set_up` computes per triangle: rows of its (row, triangle in the block) array.
UNIT = 0  # 9 rows: unit direction of corner k, axis m, at row UNIT + 3 k + m
U_MIN, U_MAX, V_MIN, V_MAX = 9, 10, 11, 12  # image bounds of the corners
HIGHEST = 13  # smallest zenith angle of a corner
CHORD = 14  # longest chord between the corners' unit directions
P, Q, S = 15, 18, 21  # 3 rows each: the ray test's vectors (see `set_up`)
K = 24  # the ray test's numerator: distance = K / det
NEAREST = 25  # distance from the lens to the triangle's plane
N_SETUP = 26
# Triangles set up together; their values stay in L1 cache for the pixel loops. A compile-time
# constant, so that the compiler can see that no row of a block overlaps another and vectorise.
BLOCK = 256


def corner_blocks(triangles: np.ndarray) -> np.ndarray:
    """Triangles (T, 3 corners, 3 axes) as `set_up` reads them: float64 (blocks, 9, BLOCK)
    flattened, row 3 k + m of a block holding axis m of corner k of its triangles. The last
    block is padded with degenerate triangles at the origin, which cover no pixel."""
    count = len(triangles)
    blocks = np.zeros((-(-count // BLOCK) * BLOCK, 9))
    blocks[:count] = np.asarray(triangles, np.float64).reshape(count, 9)
    return np.ascontiguousarray(blocks.reshape(-1, BLOCK, 9).transpose(0, 2, 1)).ravel()


@compiled
def camera_frame(corners, index, origin, rot):
    """The corner at rows index, index + BLOCK, index + 2 BLOCK of ``corners`` in the camera
    frame: rot.T @ (vertex - origin), with rot's nine entries row by row."""
    wx = corners[index] - origin[0]
    wy = corners[index + BLOCK] - origin[1]
    wz = corners[index + 2 * BLOCK] - origin[2]
    return (rot[0] * wx + rot[3] * wy + rot[6] * wz,
            rot[1] * wx + rot[4] * wy + rot[7] * wz,
            rot[2] * wx + rot[5] * wy + rot[8] * wz)


@compiled
def direction(x, y, z):
    """The unit vector along (x, y, z) (the lens itself: a tiny vector's multiple)."""
    inverse = 1.0 / max(math.sqrt(x ** 2 + y ** 2 + z ** 2), 1e-12)
    return x * inverse, y * inverse, z * inverse


@compiled
def squared_distance(a, b):
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2


@compiled(error_model="numpy")
def set_up(corners, block, origin_array, rot_array, fov_half, radius, setup):
    """The per-triangle values (rows `UNIT` .. `NEAREST`) of the triangles of one block of
    ``corners`` (`corner_blocks`) into ``setup``, flat (row, triangle in the block).

    Straight-line code with selects, no branches or inner loops, so that the compiler sets up
    several triangles at once (SIMD).
    """
    origin = (origin_array[0], origin_array[1], origin_array[2])
    rot = (rot_array[0, 0], rot_array[0, 1], rot_array[0, 2], rot_array[1, 0], rot_array[1, 1],
           rot_array[1, 2], rot_array[2, 0], rot_array[2, 1], rot_array[2, 2])
    base = block * 9 * BLOCK
    for c in range(BLOCK):
        ax, ay, az = camera_frame(corners, base + c, origin, rot)
        bx, by, bz = camera_frame(corners, base + 3 * BLOCK + c, origin, rot)
        cx, cy, cz = camera_frame(corners, base + 6 * BLOCK + c, origin, rot)
        a = direction(ax, ay, az)
        b = direction(bx, by, bz)
        d = direction(cx, cy, cz)
        au, av, a_zenith = project(a[0], a[1], a[2], fov_half, radius)
        bu, bv, b_zenith = project(b[0], b[1], b[2], fov_half, radius)
        du, dv, d_zenith = project(d[0], d[1], d[2], fov_half, radius)
        for m in range(3):
            setup[(UNIT + m) * BLOCK + c] = a[m]
            setup[(UNIT + 3 + m) * BLOCK + c] = b[m]
            setup[(UNIT + 6 + m) * BLOCK + c] = d[m]
        setup[U_MIN * BLOCK + c] = min(au, bu, du)
        setup[U_MAX * BLOCK + c] = max(au, bu, du)
        setup[V_MIN * BLOCK + c] = min(av, bv, dv)
        setup[V_MAX * BLOCK + c] = max(av, bv, dv)
        setup[HIGHEST * BLOCK + c] = min(a_zenith, b_zenith, d_zenith)
        chord2 = max(squared_distance(a, b), squared_distance(b, d), squared_distance(d, a))
        setup[CHORD * BLOCK + c] = math.sqrt(chord2)
        e1x, e1y, e1z = bx - ax, by - ay, bz - az
        e2x, e2y, e2z = cx - ax, cy - ay, cz - az
        # Moeller-Trumbore with the ray starting at the lens (s = -a), rearranged so that a
        # pixel's ray d costs three dot products with per-triangle vectors:
        # det = d.P, u * det = d.Q, v * det = d.S and distance = K / det.
        p = cross(e2x, e2y, e2z, e1x, e1y, e1z)
        q = cross(e2x, e2y, e2z, -ax, -ay, -az)
        s = cross(-ax, -ay, -az, e1x, e1y, e1z)
        k_num = e2x * s[0] + e2y * s[1] + e2z * s[2]
        # A ray hits in front of the lens only where det has the sign of K: make both positive.
        sign = -1.0 if k_num < 0 else 1.0
        for m in range(3):
            setup[(P + m) * BLOCK + c] = sign * p[m]
            setup[(Q + m) * BLOCK + c] = sign * q[m]
            setup[(S + m) * BLOCK + c] = sign * s[m]
        setup[K * BLOCK + c] = sign * k_num
        # No ray meets the triangle nearer than its plane.
        setup[NEAREST * BLOCK + c] = sign * k_num / math.sqrt(p[0] ** 2 + p[1] ** 2 + p[2] ** 2)


@compiled
def chord2(setup, c, k, n):
    """Squared chord between the unit directions of corners k and n of triangle c of a block."""
    total = 0.0
    for m in range(3):
        total += (setup[(UNIT + 3 * k + m) * BLOCK + c]
                  - setup[(UNIT + 3 * n + m) * BLOCK + c]) ** 2
    return total


@compiled
def bound_long_edges(setup, c, max_chord, fov_half, radius, bounds):
    """Grow the bounds of triangle c of a block by the arcs its long edges draw in the image;
    the whole image when the image wraps round the nadir."""
    unit = np.empty(9)
    for row in range(9):
        unit[row] = setup[(UNIT + row) * BLOCK + c]
    for k in range(3):
        n = (k + 1) % 3
        steps = math.ceil(math.sqrt(chord2(setup, c, k, n)) / max_chord)
        arc_bounds(unit[3 * k], unit[3 * k + 1], unit[3 * k + 2], unit[3 * n], unit[3 * n + 1],
                    unit[3 * n + 2], steps, fov_half, radius, bounds)
    # If the ray straight down, (0, 0, -1), hits the triangle, its image wraps round the nadir
    # and the boundary no longer bounds it.
    pz = setup[(P + 2) * BLOCK + c]
    qz = setup[(Q + 2) * BLOCK + c]
    sz = setup[(S + 2) * BLOCK + c]
    if -pz > 0 and -qz >= 0 and -sz >= 0 and -qz - sz <= -pz:
        bounds[0], bounds[1], bounds[2], bounds[3] = 0.0, 2.0 * radius, 0.0, 2.0 * radius
