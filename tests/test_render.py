"""The fisheye renderer: agreement with the ray-cast reference, the image convention (where a
landmark appears, how yaw rotates the view), attitude, noise and the benchmark helper."""

from __future__ import annotations

import math

import numpy as np
import pytest

from antcar_camera.optic_lobes import OpticLobes, rotate_yaw
from antcar_camera.sim.bench import renders_per_second
from antcar_camera.sim.noise import SensorNoise
from antcar_camera.sim.reference import reference_render
from antcar_camera.sim.render import FisheyeRenderer
from antcar_camera.sim.shapes import box, prism
from antcar_camera.sim.triangle_setup import zenith_angle
from antcar_camera.sim.world import World, get_world, seville

RED = (0.9, 0.1, 0.1)


def _world(parts, name="test"):
    triangles = np.concatenate([t for t, _ in parts])
    colors = np.concatenate([np.tile(c, (len(t), 1)) for t, c in parts])
    return World(triangles, colors, (-10.0, -10.0, 10.0, 10.0), name=name)


@pytest.fixture(scope="module")
def small_world():
    """A few objects chosen to stress the rasteriser: big triangles across much of the view, a
    roof over the zenith, a plate under the lens (round the nadir, seen at the image rim), a
    near post and tiny far boxes."""
    roof = np.array([[[-1.0, -1.0, 3.0], [2.0, -0.5, 3.0], [0.0, 2.0, 3.0]]])
    plate = np.array([[[-1.0, -1.0, 0.1], [1.5, -0.5, 0.1], [0.0, 1.5, 0.1]]])
    ramp = np.array([[[1.0, -2.0, 0.0], [2.5, -2.0, 0.0], [1.5, -3.5, 1.2]]])
    far = np.concatenate([box(40 * math.cos(a), 40 * math.sin(a), 1.0, 1.0, 3.0)
                          for a in np.linspace(0, 2 * math.pi, 7)[:-1]])
    return _world([
        (box(0.0, 2.5, 1.0, 1.0, 1.5), RED),
        (box(6.0, 0.0, 0.3, 20.0, 2.0, yaw=0.2), (0.3, 0.3, 0.7)),
        (roof, (0.9, 0.9, 0.2)),
        (plate, (0.2, 0.6, 0.2)),
        (ramp, (0.6, 0.4, 0.2)),
        (prism(-0.8, -0.6, 0.05, 2.0, sides=6), (0.1, 0.1, 0.1)),
        (far, (0.5, 0.5, 0.5)),
    ])


def _agreement(image, reference, tolerance=2):
    return float((np.abs(image.astype(int) - reference).max(axis=-1) <= tolerance).mean())


@pytest.mark.parametrize("pose", [
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (0.3, -0.4, 1.0, 0.1, -0.05),
    (-1.0, 1.0, 2.5, 0.0, 0.0),
    (1.0, -1.0, -2.0, -0.15, 0.12),
])
def test_rasteriser_agrees_with_the_ray_caster(small_world, pose):
    x, y, heading, pitch, roll = pose
    renderer = FisheyeRenderer(small_world, size=40, supersample=1)
    image = renderer.render(x, y, heading, pitch, roll)
    reference = reference_render(small_world, x, y, heading, size=40, pitch=pitch, roll=roll)
    assert _agreement(image, reference) >= 0.97


def test_rasteriser_agrees_with_the_ray_caster_in_seville(kit):
    world = seville()
    x, y = world.open_spots(1, seed=3, clearance_m=1.0, margin_m=10.0)[0]
    image = FisheyeRenderer(world, size=32, supersample=1).render(x, y, 0.4)
    reference = reference_render(world, x, y, 0.4, size=32)
    assert _agreement(image, reference) >= 0.97
    # A real view: tussocks cover part of it (neither only sky/ground nor all triangles).
    assert 0.02 < (np.abs(image.astype(int) - image[16, 16]).max(-1) > 20).mean() < 0.9


def _red_centroid(image):
    red = (image[..., 0] > 150) & (image[..., 1] < 80)
    assert red.sum() > 5, "the red landmark is not in view"
    rows, cols = np.nonzero(red)
    return cols.mean() + 0.5, rows.mean() + 0.5  # (u, v) in continuous pixel coordinates


def test_landmark_on_the_left_appears_on_the_image_left():
    world = _world([(box(0.0, 3.0, 0.5, 0.5, 2.0), RED)])
    renderer = FisheyeRenderer(world, size=64, supersample=1)
    u, v = _red_centroid(renderer.render(0.0, 0.0, 0.0))
    assert u < 16 and abs(v - 32) < 2
    u, v = _red_centroid(renderer.render(0.0, 0.0, math.pi / 2))  # now straight ahead
    assert v < 16 and abs(u - 32) < 2
    u, v = _red_centroid(renderer.render(0.0, 0.0, -math.pi / 2))  # now behind
    assert v > 48 and abs(u - 32) < 2


def test_landmark_position_follows_the_equidistant_formula():
    # A small cube 4 m away at azimuth 30 deg (left of ahead), centre 1.3 m up; 256 px images
    # have 0.86 deg per pixel.
    azimuth = math.radians(30)
    centre = 4.0 * np.array([math.cos(azimuth), math.sin(azimuth)])
    world = _world([(box(*centre, 0.3, 0.3, 0.3, z0=1.15), RED)])
    u, v = _red_centroid(FisheyeRenderer(world, size=256, supersample=1).render(0, 0, 0))
    zenith = math.pi / 2 - math.atan2(1.3 - 0.3, 4.0)
    rho = 128 * zenith / math.radians(110)
    assert u == pytest.approx(128 - rho * math.sin(azimuth), abs=1.0)
    assert v == pytest.approx(128 - rho * math.cos(azimuth), abs=1.0)


def test_empty_world_shows_sky_inside_the_horizon_and_ground_outside():
    world = _world([(box(50.0, 50.0, 0.1, 0.1, 0.1), RED)])  # far away, below a pixel
    image = FisheyeRenderer(world, size=110, supersample=1).render(0.0, 0.0, 0.0)
    # 110 px across 220 deg: the radius grows 2 deg per pixel from the centre (55, 55); pixel
    # column j is centred 55 - (j + 0.5) px left of it.
    sky, ground = image[55, 12], image[55, 6]  # zenith 85 deg and 97 deg
    assert sky[2] > sky[0] + 30  # blue
    assert ground[0] > ground[2]  # earthy
    np.testing.assert_allclose(image[54, 54] / 255.0, world.sky.zenith_rgb, atol=0.02)
    assert not image[0, 0].any(), "outside the image circle is black"


def test_pitch_and_roll_move_the_view_as_rep103_says():
    world = _world([(box(3.0, 0.0, 0.5, 0.5, 1.0, z0=1.5), RED)])  # ahead and above the lens
    renderer = FisheyeRenderer(world, size=64, supersample=1)

    def rho(image):
        u, v = _red_centroid(image)
        return math.hypot(u - 32, v - 32)

    level = rho(renderer.render(0, 0, 0))
    assert rho(renderer.render(0, 0, 0, pitch=0.2)) < level - 2  # nose down: lens tips forward
    assert rho(renderer.render(0, 0, 0, pitch=-0.2)) > level + 2
    u_level, _ = _red_centroid(renderer.render(0, 0, 0))
    u_rolled, _ = _red_centroid(renderer.render(0, 0, 0, roll=0.3))
    # Right side down tilts the lens to the right: the landmark (ahead, up) shifts left.
    assert u_rolled < u_level - 2


@pytest.fixture(scope="module")
def city_views():
    world = get_world("city", seed=0)
    renderer = FisheyeRenderer(world, size=64, supersample=2)
    x, y = world.open_spots(1, seed=5, clearance_m=1.0, margin_m=2.0)[0]
    return renderer, x, y


@pytest.mark.parametrize("delta_deg", [15, 40, 90, -70, 160])
def test_rotate_yaw_matches_rendering_at_the_new_heading(city_views, delta_deg):
    renderer, x, y = city_views
    lobes = OpticLobes()
    heading, delta = 0.3, math.radians(delta_deg)
    frame = renderer.render(x, y, heading)
    target = lobes.process(renderer.render(x, y, heading + delta))
    rotated = lobes.process(rotate_yaw(frame, delta))
    wrong_way = lobes.process(rotate_yaw(frame, -delta))
    unrotated = lobes.process(frame)

    def corr(a, b):
        return float(np.corrcoef(a, b)[0, 1])

    assert corr(rotated, target) > 0.9
    assert corr(rotated, target) > corr(unrotated, target) + 0.2
    assert corr(rotated, target) > corr(wrong_way, target) + 0.2
    error = np.abs(rotated - target).mean()
    assert error < 0.5 * np.abs(unrotated - target).mean()


def test_render_batch_equals_single_renders(small_world):
    renderer = FisheyeRenderer(small_world, size=32)
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.2, 1.0], [-1.0, 0.5, -2.0]])
    batch = renderer.render_batch(poses)
    assert batch.shape == (3, 32, 32, 3) and batch.dtype == np.uint8
    for frame, pose in zip(batch, poses, strict=True):
        np.testing.assert_array_equal(frame, renderer.render(*pose))
    tilted = renderer.render_batch(np.array([[0.0, 0.0, 0.0, 0.1, -0.1]]))
    np.testing.assert_array_equal(tilted[0], renderer.render(0, 0, 0, 0.1, -0.1))
    with pytest.raises(ValueError, match="poses"):
        renderer.render_batch(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="finite"):
        renderer.render(float("nan"), 0.0, 0.0)


def test_views_do_not_depend_on_the_views_rendered_before(small_world):
    """The renderer keeps the sky's colours between renders of one attitude: each view must be
    the one a fresh renderer draws, whatever attitudes and headings came before it."""
    poses = [(0.0, 0.0, 0.0, 0.0, 0.0), (0.5, 0.2, 1.0, 0.12, 0.0), (0.5, 0.2, 2.0, 0.0, -0.1),
             (-1.0, 0.5, -2.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0)]
    renderer = FisheyeRenderer(small_world, size=32)
    for pose in poses:
        np.testing.assert_array_equal(renderer.render(*pose),
                                      FisheyeRenderer(small_world, size=32).render(*pose))


def test_fast_zenith_angle_matches_atan2():
    rng = np.random.default_rng(0)
    horizontal = np.abs(rng.normal(size=20000))
    up = rng.normal(size=20000)
    horizontal[:5] = 0.0
    up[5:10] = 0.0
    worst = max(abs(zenith_angle(h, z) - math.atan2(h, z)) for h, z in zip(horizontal, up,
                                                                           strict=True))
    assert worst < 1e-6


def test_default_noise_changes_nothing(small_world):
    renderer = FisheyeRenderer(small_world, size=32)
    noise = SensorNoise()
    assert noise.attitude() == (0.0, 0.0)
    np.testing.assert_array_equal(noise.render(renderer, 0.2, 0.1, 0.5),
                                  renderer.render(0.2, 0.1, 0.5))


def test_pixel_noise_and_gain_have_the_asked_spread():
    frame = np.full((200, 200, 3), 120, np.uint8)
    noisy = SensorNoise(pixel_sigma=5.0, seed=1).apply(frame).astype(float) - 120
    assert noisy.std() == pytest.approx(5.0, rel=0.05)
    assert abs(noisy.mean()) < 0.1
    gains = SensorNoise(gain_jitter=0.1, seed=2)
    means = np.array([gains.apply(frame).mean() for _ in range(400)]) / 120
    assert means.std() == pytest.approx(0.1, rel=0.15)
    np.testing.assert_array_equal(SensorNoise(pixel_sigma=3, seed=7).apply(frame),
                                  SensorNoise(pixel_sigma=3, seed=7).apply(frame))


def test_tilt_noise_draws_bounded_attitudes(small_world):
    noise = SensorNoise(tilt_deg=3.0, seed=4)
    attitudes = np.array([noise.attitude() for _ in range(500)])
    assert np.abs(attitudes).max() <= math.radians(3.0)
    assert np.abs(attitudes).max() > math.radians(2.5)
    renderer = FisheyeRenderer(small_world, size=32)
    pitch, roll = SensorNoise(tilt_deg=3.0, seed=9).attitude()
    np.testing.assert_array_equal(SensorNoise(tilt_deg=3.0, seed=9).render(renderer, 0, 0, 1),
                                  renderer.render(0, 0, 1, pitch, roll))
    with pytest.raises(ValueError, match="tilt_deg"):
        SensorNoise(tilt_deg=-1.0)


def test_bench_reports_renders_per_second():
    result = renders_per_second("seville", size=32, n=5)
    assert result["triangles"] == len(seville().triangles) == 5000
    assert result["renders_per_second"] > 0
    assert result["median_ms"] == pytest.approx(1e3 / result["renders_per_second"], rel=0.01)
