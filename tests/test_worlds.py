"""Worlds: loaders (Seville .mat from the data kit, Wavefront .obj), procedural presets, nest
spots on open ground, and clear errors for bad files."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.io

from antcar_camera.sim.shapes import box
from antcar_camera.sim.world import (
    World,
    WorldFileError,
    get_world,
    load_mat,
    load_obj,
    load_world,
    procedural,
    seville,
    world_from_file,
)


@pytest.fixture(scope="module")
def seville_mat(kit):
    path = kit / "worlds" / "seville2009" / "world5000_gray.mat"
    if not path.is_file():
        pytest.fail(f"Seville world missing from the data kit: {path}")
    return path


def test_seville_mat_loads_5000_triangles(seville_mat):
    world = load_mat(seville_mat)
    raw = scipy.io.loadmat(seville_mat)
    assert world.triangles.shape == (5000, 3, 3)
    assert world.colors.shape == (5000, 3)
    # Row t is triangle t, column k its vertex k; heights are abs(Z) as in the MATLAB code.
    np.testing.assert_allclose(world.triangles[17, 2], [raw["X"][17, 2], raw["Y"][17, 2],
                                                        abs(raw["Z"][17, 2])], rtol=1e-6)
    assert world.triangles[..., 2].min() >= 0
    np.testing.assert_allclose(world.colors[:, 1], raw["colp"][:, 0], rtol=1e-6)
    # The README's extent: about -0.16..10.24 m in x and -0.23..10.09 m in y.
    x_min, y_min, x_max, y_max = world.bounds
    assert abs(x_min + 0.16) < 0.02 and abs(x_max - 10.24) < 0.02
    assert abs(y_min + 0.23) < 0.02 and abs(y_max - 10.09) < 0.02


def test_seville_scale_scales_bounds_and_heights(seville_mat):
    unit = load_mat(seville_mat, scale=1.0)
    default = seville()
    assert default.name == "seville"
    np.testing.assert_allclose(np.array(default.bounds), 30 * np.array(unit.bounds), rtol=1e-5)
    np.testing.assert_allclose(default.triangles, 30 * unit.triangles, rtol=1e-5)
    np.testing.assert_allclose(np.array(seville(scale=10).bounds), 10 * np.array(unit.bounds),
                               rtol=1e-5)


def test_obj_loader_triangulates_and_reads_materials(tmp_path):
    (tmp_path / "scene.mtl").write_text("newmtl brick\nKd 0.8 0.2 0.1\nnewmtl leaf\nKd 0 0.6 0\n")
    (tmp_path / "scene.obj").write_text(
        "# a quad wall and a triangle\n"
        "mtllib scene.mtl\n"
        "v 0 0 0\nv 2 0 0\nv 2 0 1\nv 0 0 1\n"
        "v 5 5 0\nv 6 5 0\nv 5.5 5 2\n"
        "vn 0 1 0\nvt 0 0\n"
        "usemtl brick\n"
        "f 1/1/1 2/1/1 3/1/1 4/1/1\n"
        "usemtl leaf\n"
        "f -3 -2 -1\n"
    )
    world = load_obj(tmp_path / "scene.obj", scale=2.0)
    assert world.triangles.shape == (3, 3, 3)
    np.testing.assert_allclose(world.colors, [[0.8, 0.2, 0.1], [0.8, 0.2, 0.1], [0, 0.6, 0]])
    np.testing.assert_allclose(world.triangles[2], [[10, 10, 0], [12, 10, 0], [11, 10, 4]])
    assert world.bounds == (0.0, 0.0, 12.0, 10.0)
    # The quad's two triangles cover its area exactly (fan triangulation, no overlap).
    areas = 0.5 * np.linalg.norm(np.cross(world.triangles[:2, 1] - world.triangles[:2, 0],
                                          world.triangles[:2, 2] - world.triangles[:2, 0]), axis=1)
    assert areas.sum() == pytest.approx((2 * 2) * (1 * 2))  # the 2 x 1 m wall, scaled by 2


def test_bad_world_files_name_the_path(tmp_path):
    missing = tmp_path / "nowhere.mat"
    with pytest.raises(FileNotFoundError, match="nowhere.mat"):
        load_mat(missing)
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"not a matlab file at all" * 10)
    with pytest.raises(WorldFileError, match="junk.mat"):
        load_mat(junk)
    partial = tmp_path / "partial.mat"
    scipy.io.savemat(partial, {"X": np.zeros((4, 3)), "Z": np.zeros((4, 3))})
    with pytest.raises(WorldFileError, match=r"partial\.mat.*Y"):
        load_mat(partial)
    shapes = tmp_path / "shapes.mat"
    scipy.io.savemat(shapes, {"X": np.zeros((4, 3)), "Y": np.zeros((4, 2)), "Z": np.zeros((4, 3))})
    with pytest.raises(WorldFileError, match="shapes.mat"):
        load_mat(shapes)
    broken = tmp_path / "broken.obj"
    broken.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(WorldFileError, match=r"broken\.obj:4"):
        load_obj(broken)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\nv 0 0 0\n")
    with pytest.raises(WorldFileError, match="empty.obj.*no faces"):
        load_obj(empty)
    with pytest.raises(WorldFileError, match="scene.3ds"):
        world_from_file(tmp_path / "scene.3ds")


def test_a_textured_obj_takes_its_texture_colours(tmp_path, caplog):
    """A texture whose left half is red and right half blue: a face mapped onto the left half
    is red times its material's Kd, one on the right blue, one with no texture coordinates
    keeps Kd, and a material whose texture file is missing keeps Kd with a warning."""
    import cv2

    texture = np.zeros((8, 16, 3), np.uint8)
    texture[:, :8] = (0, 0, 255)  # BGR: red
    texture[:, 8:] = (255, 0, 0)  # blue
    cv2.imwrite(str(tmp_path / "half.png"), texture)
    (tmp_path / "scene.mtl").write_text(
        "newmtl painted\nKd 0.5 1 1\nmap_Kd -s 1 1 1 half.png\n"
        "newmtl lost\nKd 0.2 0.3 0.4\nmap_Kd nowhere.png\n")
    (tmp_path / "scene.obj").write_text(
        "mtllib scene.mtl\n"
        "v 0 0 0\nv 1 0 0\nv 0 1 1\nv 3 0 0\nv 4 0 0\nv 3 1 1\n"
        "vt 0.1 0.1\nvt 0.4 0.1\nvt 0.1 0.9\nvt 0.6 0.1\nvt 0.9 0.1\nvt 0.6 0.9\nvt 1.1 0.5\n"
        "usemtl painted\n"
        "f 1/1 2/2 3/3\nf 4/4/1 5/5/1 6/6/1\nf 1 2 3\nf 4/7 5/7 6/-3\n"
        "usemtl lost\nf 1/1 2/2 3/3\n")
    with caplog.at_level("WARNING"):
        world = load_obj(tmp_path / "scene.obj")
    np.testing.assert_allclose(world.colors, [
        [0.5, 0, 0],  # the left half, red, times Kd
        [0, 0, 1],  # the right half, blue
        [0.5, 1, 1],  # no vt: Kd alone
        # two corners at u = 1.1, wrapped to 0.1 (red), the third (vt -3) at 0.9 (blue), the
        # centre at 1.03 (red): three red samples, one blue
        [0.5 * 0.75, 0, 0.25],
        [0.2, 0.3, 0.4],  # the texture is missing
    ], atol=1e-9)
    assert "nowhere.png" in caplog.text


def test_world_from_file_checks_that_a_nest_is_inside_it(tmp_path, seville_mat):
    world = world_from_file(seville_mat, scale=30.0, nest=(150.0, 140.0))
    x_min, y_min, x_max, y_max = world.bounds
    assert x_min <= 150.0 <= x_max and y_min <= 140.0 <= y_max
    with pytest.raises(WorldFileError, match="world5000_gray.mat: the nest .* lies outside"):
        world_from_file(seville_mat, scale=1.0, nest=(150.0, 140.0))


def test_a_nest_off_a_suite_world_or_not_finite_is_refused():
    world = load_world("city", 3, nest=(20.0, 20.0))
    x_min, y_min, x_max, y_max = world.bounds
    for nest in ((x_max + 1.0, 20.0), (20.0, y_min - 1.0), (math.nan, 20.0), (20.0, math.inf)):
        with pytest.raises(ValueError, match="the nest"):
            load_world("city", 3, nest=nest)
    world.check_nest((x_max, y_min))  # the edge is on it


@pytest.mark.parametrize("preset", ["city", "field", "woodland"])
def test_procedural_worlds_are_seeded(preset):
    first, again, other = procedural(preset, 3), procedural(preset, 3), procedural(preset, 4)
    np.testing.assert_array_equal(first.triangles, again.triangles)
    np.testing.assert_array_equal(first.colors, again.colors)
    assert first.triangles.shape != other.triangles.shape or not np.array_equal(
        first.triangles, other.triangles)
    assert 5000 <= len(first.triangles) <= 30000  # the renderer's cost grows with triangles
    assert first.colors.min() >= 0 and first.colors.max() <= 1


@pytest.mark.parametrize("preset", ["city", "field", "woodland"])
def test_procedural_worlds_have_near_middle_and_far_structure(preset):
    world = procedural(preset, 1)
    centroids = world.triangles.mean(axis=1)
    distance = np.hypot(centroids[:, 0], centroids[:, 1])
    half = world.bounds[2]
    assert (distance < half + 3).sum() > 100, "near: clutter, tussocks or bushes in the arena"
    assert ((distance > 15) & (distance < half + 40)).sum() > 500, "middle: buildings or trees"
    assert (distance > half + 50).sum() > 500, "far: skyline or treeline"
    # No single giant landmark: nothing towers over the rest.
    tallest = world.triangles[..., 2].max()
    assert tallest < 40
    assert (world.triangles[..., 2].max(axis=1) > 0.5 * tallest).sum() > 20


def test_get_world_names_and_scale():
    assert get_world("city", seed=2).name == "city-2"
    doubled = get_world("field", seed=2, scale=2.0)
    np.testing.assert_allclose(doubled.triangles, 2 * get_world("field", seed=2).triangles)
    with pytest.raises(ValueError, match="nowhere.*seville.*forest"):
        get_world("nowhere")


def _square_world(half_side=1.0):
    triangles = box(0.0, 0.0, 2 * half_side, 2 * half_side, 1.5)
    return World(triangles, np.full((len(triangles), 3), 0.5), (-5.0, -5.0, 5.0, 5.0))


def test_open_spots_keep_their_clearance_from_a_box():
    world = _square_world()
    spots = world.open_spots(40, seed=1, clearance_m=1.0, margin_m=0.5)
    assert spots.shape == (40, 2)
    # Distance to the 2 x 2 m square footprint, computed independently.
    outside = np.maximum(np.abs(spots) - 1.0, 0.0)
    assert (np.hypot(outside[:, 0], outside[:, 1]) >= 1.0 - 1e-9).all()
    assert (np.abs(spots) <= 4.5).all()
    np.testing.assert_array_equal(spots, world.open_spots(40, seed=1, clearance_m=1.0,
                                                          margin_m=0.5))
    assert not np.array_equal(spots, world.open_spots(40, seed=2, clearance_m=1.0, margin_m=0.5))


def test_open_spots_are_clear_of_every_triangle_in_seville(seville_mat):
    world = seville()
    spots = world.open_spots(5, seed=0, clearance_m=1.0, margin_m=5.0)
    # Independent check: dense points over every triangle's footprint.
    weights = np.array([(a, b, 1 - a - b) for a in np.linspace(0, 1, 9)
                        for b in np.linspace(0, 1, 9) if a + b <= 1])
    samples = np.einsum("sk,tkd->tsd", weights, world.triangles[:, :, :2]).reshape(-1, 2)
    for spot in spots:
        assert np.hypot(*(samples - spot).T).min() >= 1.0 - 1e-6


def test_open_spots_fail_clearly_without_open_ground():
    world = _square_world(half_side=4.9)
    with pytest.raises(ValueError, match="clearance"):
        world.open_spots(3, seed=0, clearance_m=1.0, margin_m=0.0, max_tries=2000)


def test_world_validates_its_arrays():
    with pytest.raises(ValueError, match="triangles"):
        World(np.zeros((4, 3)), np.zeros((4, 3)), (0, 0, 1, 1))
    with pytest.raises(ValueError, match="colors"):
        World(np.zeros((4, 3, 3)), np.zeros((3, 3)), (0, 0, 1, 1))
    with pytest.raises(ValueError, match="bounds"):
        World(np.zeros((4, 3, 3)), np.zeros((4, 3)), (1, 0, 0, 1))


def test_a_y_up_obj_stands_up_with_world_up_and_is_flagged_without(tmp_path, caplog,
                                                                      seville_mat):
    """Two 2 m posts exported y-up (Blender's default): `[sim] world_up = "y"` stands it on the
    ground; read z-up it lies half below the ground, and the log says which setting to change."""
    from antcar.config import load, with_values
    from antcar.sim_settings import sim_settings
    from antcar_camera.sim_source import load_world

    post = tmp_path / "post.obj"
    post.write_text("v 0 0 0.3\nv 0.2 0 -0.3\nv 0 2 0\nv 5 0 -5\nv 5.2 0 -5\nv 5 2 -5\n"
                    "f 1 2 3\nf 4 5 6\n")
    config = with_values(load(), {"sim.world_file": str(post), "sim.world_up": "y"})
    with caplog.at_level("WARNING"):
        world = load_world(sim_settings(config))
    assert caplog.text == ""
    assert world.triangles[:, :, 2].min() >= 0.0 and world.triangles[:, :, 2].max() == 2.0
    with caplog.at_level("WARNING"):
        lying = load_world(sim_settings(with_values(config, {"sim.world_up": "z"})))
    assert lying.triangles[:, :, 2].min() < 0.0
    assert "below the ground" in caplog.text and "--world-up y" in caplog.text
    with pytest.raises(WorldFileError, match="z-up"):
        world_from_file(seville_mat, up="y")
    with pytest.raises(ValueError, match="world_up"):
        sim_settings(with_values(config, {"sim.world_up": "x"}))


def test_clearance_is_the_distance_to_the_nearest_footprint():
    """Against every triangle measured, for points inside footprints, next to narrow ones and
    far from all, among many small triangles and a few very wide ones (the k-d tree's split)."""
    rng = np.random.default_rng(3)
    corners = rng.uniform(0.0, 40.0, (3000, 1, 2)) + rng.normal(0.0, 0.3, (3000, 3, 2))
    wide = rng.uniform(0.0, 40.0, (3, 3, 2))
    footprints = np.concatenate([corners, wide])
    heights = rng.uniform(0.1, 2.0, (len(footprints), 3, 1))
    world = World(np.concatenate([footprints, heights], axis=-1),
                  np.full((len(footprints), 3), 0.5), (0.0, 0.0, 40.0, 40.0))
    points = np.concatenate([rng.uniform(-5.0, 45.0, (300, 2)), corners[:20].mean(axis=1)])
    a, b, c = (footprints[None, :, i].astype(np.float32).astype(float) for i in range(3))
    p = points[:, None]

    def side(o, q):
        return np.sign((q[..., 0] - o[..., 0]) * (p[..., 1] - o[..., 1])
                       - (q[..., 1] - o[..., 1]) * (p[..., 0] - o[..., 0]))

    signs = np.stack([side(a, b), side(b, c), side(c, a)])
    inside = (signs >= 0).all(axis=0) | (signs <= 0).all(axis=0)

    def to_segment(s, e):
        t = np.clip(((p - s) * (e - s)).sum(-1) / ((e - s) ** 2).sum(-1), 0.0, 1.0)
        return np.hypot(*np.moveaxis(p - s - t[..., None] * (e - s), -1, 0))

    edges = np.minimum(np.minimum(to_segment(a, b), to_segment(b, c)), to_segment(c, a))
    expected = np.where(inside, 0.0, edges).min(axis=1)
    assert (expected[-20:] == 0).all() and (expected > 1.0).any()
    np.testing.assert_allclose(world.clearance(points), expected, atol=1e-9)


@pytest.mark.parametrize("kd, expected", [
    ("1.5 0.2 -0.1", (1.0, 0.2, 0.0)),  # strays: clipped, with a warning
    ("nan 0 0", "not finite"), ("1e999 0 0", "not finite"), ("red 0 0", "not three numbers")])
def test_a_material_colour_is_checked_where_it_is_written(tmp_path, caplog, kd, expected):
    (tmp_path / "m.mtl").write_text(f"newmtl a\nKd {kd}\n")
    (tmp_path / "w.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 1\nusemtl a\nf 1 2 3\n")
    if isinstance(expected, tuple):
        with caplog.at_level("WARNING"):
            world = load_obj(tmp_path / "w.obj")
        np.testing.assert_allclose(world.colors, [expected])
        assert "m.mtl:2: Kd 1.5 0.2 -0.1 lies outside 0-1" in caplog.text
    else:
        with pytest.raises(WorldFileError, match=rf"m\.mtl:2: Kd .* {expected}"):
            load_obj(tmp_path / "w.obj")


@pytest.mark.parametrize("change, message", [
    ({"X": np.array(["a", "b"])}, "X is not an array of numbers"),
    ({"Y": np.array([[1j, 0, 0], [0, 0, 1j]])}, "Y holds complex numbers"),
    ({"colp": np.array(["grey", "grey"])}, "colp is not an array of numbers"),
    ({"X": np.array([[5e6, 5e6 + 1, 5e6], [5e6 + 2, 5e6 + 3, 5e6 + 2]])}, "UTM"),
    ({"X": np.ones((2, 3))}, "span no area on the ground"),
])
def test_a_bad_mat_world_is_refused_naming_the_file_and_the_variable(tmp_path, change, message):
    data = {"X": np.array([[0, 1, 0], [2, 3, 2.0]]), "Y": np.array([[0, 0, 1], [0, 0, 1.0]]),
            "Z": np.array([[0, 0, 2], [0, 0, 2.0]]), "colp": np.full((2, 3), 0.5)} | change
    path = tmp_path / "bad.mat"
    scipy.io.savemat(path, data)
    with pytest.raises(WorldFileError, match=message) as error:
        world_from_file(path)
    assert str(path) in str(error.value)
