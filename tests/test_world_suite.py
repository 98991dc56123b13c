"""The world suite: loaders for the kit's forest and models (RGB colours, metres, Y-up OBJs, no
ground triangles), every family's views, seeds and paper-scale protocols, and `antcar worlds`."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import scipy.io

from antcar.cli import main as antcar
from antcar.config import load
from antcar_camera.sim import models, suite
from antcar_camera.sim.forest import forest
from antcar_camera.sim.render import FisheyeRenderer
from antcar_camera.sim.world import (
    World,
    WorldFileError,
    get_world,
    load_mat,
    load_obj,
    world_from_file,
)
from antcar_lab.closed_loop.protocol import choose_nest, release_clearance_m, release_points

WALK_RADIUS, REACH = 8.0, 18.0  # the paper-scale protocols


def _kit_path(kit, *parts):
    path = kit.joinpath(*parts)
    if not path.is_file():
        pytest.fail(f"data kit file missing: {path}")
    return path


@pytest.fixture(scope="module")
def forest_mat(kit):
    return _kit_path(kit, "worlds", "mrs_simple_forest", "simple_forest_full.mat")


def test_the_gazebo_forest_loads_in_metres_with_rgb_colours(forest_mat):
    raw = scipy.io.loadmat(forest_mat)
    world = world_from_file(forest_mat)  # a world file's default scale is 1: it is in metres
    assert world.triangles.shape == (96000, 3, 3)
    np.testing.assert_allclose(world.triangles[..., 0], raw["X"], rtol=1e-6)
    np.testing.assert_allclose(world.triangles[..., 2], raw["Z"], rtol=1e-6)
    # colp's columns differ (trunks brown, crowns green): RGB per triangle, not a grey level.
    np.testing.assert_allclose(world.colors, raw["colp"], rtol=1e-6)
    colours = np.unique(np.round(world.colors.astype(float), 2), axis=0)
    np.testing.assert_allclose(colours, [[0.1, 0.9, 0.2], [0.6, 0.4, 0.2]])
    # The data README: trees 4 m trunks + crowns to 6.7 m over about 100 x 100 m.
    x_min, y_min, x_max, y_max = world.bounds
    assert 95 < x_max - x_min < 110 and 95 < y_max - y_min < 110
    assert 6.5 < world.triangles[..., 2].max() < 7.0


def test_mat_colp_grey_columns_grey_vector_and_rgb(tmp_path):
    x = np.array([[0.0, 1.0, 0.0], [2.0, 3.0, 2.0]])
    y = np.array([[0.0, 0.0, 1.0], [2.0, 2.0, 3.0]])
    z = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0]])
    cases = {"rgb": np.array([[0.9, 0.1, 0.2], [0.1, 0.8, 0.3]]),
             "grey3": np.array([[0.3, 0.3, 0.3], [0.7, 0.7, 0.7]]),
             "grey1": np.array([0.3, 0.7])}
    expected = {"rgb": cases["rgb"], "grey3": [[0.3] * 3, [0.7] * 3],
                "grey1": [[0.3] * 3, [0.7] * 3]}
    for name, colp in cases.items():
        path = tmp_path / f"{name}.mat"
        scipy.io.savemat(path, {"X": x, "Y": y, "Z": z, "colp": colp})
        world = load_mat(path)
        np.testing.assert_allclose(world.colors, expected[name], err_msg=name)
        np.testing.assert_allclose(world.triangles[1, 2], [2.0, 3.0, 1.0])  # metres, scale 1
    bad = tmp_path / "bad.mat"
    scipy.io.savemat(bad, {"X": x, "Y": y, "Z": z, "colp": np.zeros((4, 2))})
    with pytest.raises(WorldFileError, match=r"bad\.mat.*colp"):
        load_mat(bad)
    scipy.io.savemat(bad, {"X": x, "Y": y, "Z": z, "colp": np.full((2, 3), 300.0)})
    with pytest.raises(WorldFileError, match=r"bad\.mat.*colp.*\[0, 255\]"):
        load_mat(bad)


def test_mat_in_matlab_patch_layout_and_8_bit_colours(tmp_path):
    """X, Y, Z and colp with one column per triangle (what MATLAB's `patch` takes), and colours
    in 0-255, give the same world as the rows-and-fractions file."""
    x = np.array([[0.0, 1.0, 0.0], [2.0, 3.0, 2.0]])
    y = np.array([[0.0, 0.0, 1.0], [2.0, 2.0, 3.0]])
    z = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0]])
    rgb = np.array([[0.9, 0.1, 0.2], [0.1, 0.8, 0.3]])
    rows, columns = tmp_path / "rows.mat", tmp_path / "columns.mat"
    scipy.io.savemat(rows, {"X": x, "Y": y, "Z": z, "colp": rgb})
    scipy.io.savemat(columns, {"X": x.T, "Y": y.T, "Z": z.T, "colp": (rgb * 255).T})
    expected, world = load_mat(rows), load_mat(columns)
    np.testing.assert_array_equal(world.triangles, expected.triangles)
    np.testing.assert_allclose(world.colors, expected.colors, rtol=1e-6)


def test_a_world_without_ground_triangles_stands_on_the_ground_plane(tmp_path):
    """One red triangle 2 m ahead: below the horizon elsewhere the view is the ground plane."""
    path = tmp_path / "post.mat"
    scipy.io.savemat(path, {"X": np.array([[2.0, 2.0, 2.0]]), "Y": np.array([[-0.5, 0.5, 0.0]]),
                            "Z": np.array([[0.0, 0.0, 1.5]]), "colp": np.array([[0.9, 0.1, 0.1]])})
    world = load_mat(path, bounds=(-5.0, -5.0, 5.0, 5.0))
    image = FisheyeRenderer(world, size=64, supersample=1).render(0.0, 0.0, 0.0).astype(int)
    ground = np.array(world.ground_rgb) * 255
    # Just inside the rim, behind the robot (image bottom): 105 degrees from the zenith, ground.
    assert np.abs(image[62, 30:34] - ground).max() < 0.5 * 255 * world.ground.contrast + 2
    red = (image[..., 0] > 150) & (image[..., 1] < 80)
    assert red[:32].sum() > 5 and red[32:].sum() == 0  # ahead is up in the image


def test_y_up_obj_with_ngons_and_material_colours(tmp_path):
    (tmp_path / "m.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 1 2 0\nv 0 2 0\nv 0.5 3 -1\n"
        "usemtl Bark\nf 1 2 3 4 5\n")
    world = load_obj(tmp_path / "m.obj", up="y", materials={"Bark": (0.4, 0.3, 0.2)})
    assert world.triangles.shape == (3, 3, 3)  # a pentagon, fan-triangulated
    # (x, y, z) Y-up becomes (x, -z, y): the vertex 3 units up is 3 m above the ground.
    np.testing.assert_allclose(world.triangles[2, 2], [0.5, 1.0, 3.0])
    np.testing.assert_allclose(world.colors, [[0.4, 0.3, 0.2]] * 3)
    with pytest.raises(ValueError, match="up axis"):
        load_obj(tmp_path / "m.obj", up="x")


def test_quaternius_models_stand_upright_with_their_listed_heights(kit):
    summary = _kit_path(kit, "models", "quaternius_nature", "models_summary.csv")
    listed = {row["file"].removesuffix(".obj"): row for row in csv.DictReader(summary.open())}
    for name in ("trees/Pine_1", "nature/Rock_1", "nature/Bush_2"):
        triangles, colors = models.model(name)
        extent = triangles.reshape(-1, 3).max(axis=0) - triangles.reshape(-1, 3).min(axis=0)
        # Y up in the file (extent_y_up) is z here; x keeps its extent.
        assert extent[2] == pytest.approx(float(listed[name]["extent_y_up"]), abs=0.01), name
        assert extent[0] == pytest.approx(float(listed[name]["extent_x"]), abs=0.01), name
        assert triangles[..., 2].min() == pytest.approx(0.0, abs=1e-9)
        assert len(triangles) <= int(listed[name]["triangles"])  # only slivers dropped
        # Not Blender's placeholder grey: leaves are green, rock blue-grey (its Kd).
        assert not np.allclose(colors, 0.64, atol=0.02), name
    _, pine = models.model("trees/Pine_1")
    assert (pine[:, 1] > pine[:, 0] + 0.05).mean() > 0.5  # mostly green needles


@pytest.fixture(scope="module")
def family_views(kit):
    """Each family's first test world, its nest and the 64 px view there."""
    views = {}
    for family in suite.families():
        seed = family.test_seeds[0]
        world = get_world(family.name, seed)
        nest = choose_nest(world, WALK_RADIUS, REACH, seed)
        views[family.name] = (world, nest, FisheyeRenderer(world, 64, 2).render(*nest, 0.3))
    return views


def test_the_suite_lists_its_roles_and_seeds():
    assert set(suite.NAMES) == {"seville", "city", "field", "woodland", "forest"}
    assert [f.name for f in suite.families(suite.HELD_OUT)] == ["forest"]
    assert {f.name for f in suite.families(suite.DEVELOPMENT)} == {"seville", "city", "field",
                                                                  "woodland"}
    for family in suite.families():
        assert family.dev_seeds == (10, 11, 12, 13, 14, 15) and family.test_seeds == (0, 1, 2)
        assert not set(family.dev_seeds) & set(family.test_seeds)
    with pytest.raises(ValueError, match="nowhere"):
        suite.family("nowhere")


@pytest.mark.parametrize("name", suite.NAMES)
def test_every_family_renders_a_view_with_objects_in_it(family_views, name):
    world, nest, image = family_views[name]
    # The same view with no triangles: only ground and sky. Objects must change a good part.
    bare = World(np.zeros((1, 3, 3)), np.zeros((1, 3)), world.bounds, ground=world.ground,
                 sky=world.sky)
    empty = FisheyeRenderer(bare, 64, 2).render(*nest, 0.3).astype(int)
    changed = np.abs(image.astype(int) - empty).max(axis=-1) > 20
    assert changed.mean() > 0.02, f"{name}: objects cover {changed.mean():.1%} of the view"
    inside = image[np.hypot(*np.mgrid[-31.5:32.5, -31.5:32.5]) < 30]
    assert len(np.unique(inside // 16, axis=0)) > 10, f"{name}: nearly one colour"
    sky = inside[:, 2] > inside[:, 0] + 40
    assert 0.05 < sky.mean() < 0.95, f"{name}: sky covers {sky.mean():.0%}"


@pytest.mark.parametrize("name", suite.NAMES)
def test_seeds_reproduce_a_world_and_seeded_families_vary(name):
    family = suite.family(name)
    first, again = get_world(name, 0), get_world(name, 0)
    np.testing.assert_array_equal(first.triangles, again.triangles)
    np.testing.assert_array_equal(first.colors, again.colors)
    other = get_world(name, 11)
    same = first.triangles.shape == other.triangles.shape and np.array_equal(first.triangles,
                                                                             other.triangles)
    assert same != family.seeded


@pytest.mark.parametrize("name", ["city", "field", "woodland"])
def test_procedural_families_stay_within_the_triangle_budget(name):
    for seed in (*suite.DEV_SEEDS, *suite.TEST_SEEDS):
        assert len(get_world(name, seed).triangles) <= 30000, (name, seed)


def test_woodland_trees_are_tall_and_forest_triangles_are_the_layouts_own(forest_mat):
    woodland = get_world("woodland", 1)
    centroids = woodland.triangles.mean(axis=1)
    near = np.hypot(centroids[:, 0], centroids[:, 1]) < 50
    assert 8.0 <= woodland.triangles[near][..., 2].max() <= 15.0 + 1e-6
    raw = scipy.io.loadmat(forest_mat)
    layout = {tuple(t) for t in np.round(np.stack([raw["X"], raw["Y"], raw["Z"]], -1)
                                         .reshape(-1, 9), 4)}
    world = forest(1)
    kept = {tuple(t) for t in np.round(world.triangles.reshape(-1, 9), 4)}
    assert kept <= layout and 20000 < len(kept) < 96000


@pytest.mark.parametrize("name", suite.NAMES)
def test_paper_scale_protocols_fit_every_family_and_seed(name):
    family = suite.family(name)
    for seed in (*family.dev_seeds, *family.test_seeds):
        world = get_world(name, seed)
        nest = np.array(choose_nest(world, WALK_RADIUS, REACH, seed))
        # Independent of World.clearance: no vertex within the walk radius of the nest.
        vertices = world.triangles[..., :2].reshape(-1, 2)
        assert np.hypot(*(vertices - nest).T).min() >= WALK_RADIUS, (name, seed)
        releases = np.array(release_points(world, tuple(nest), 12, 1.0, REACH, seed,
                                           release_clearance_m(load(None))))
        x_min, y_min, x_max, y_max = world.bounds
        assert ((releases[:, 0] >= x_min) & (releases[:, 0] <= x_max)
                & (releases[:, 1] >= y_min) & (releases[:, 1] <= y_max)).all(), (name, seed)
        assert math.isclose(np.hypot(*(releases[-1, :2] - nest)), REACH)


def test_antcar_worlds_json_lists_the_suite(capsys):
    assert antcar(["worlds", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [row["name"] for row in rows] == list(suite.NAMES)
    for row in rows:
        family = suite.family(row["name"])
        assert row["role"] == family.role and row["test_seeds"] == [0, 1, 2]
        assert row["triangles"] == len(get_world(row["name"], 0).triangles)


def test_antcar_worlds_renders_pngs(tmp_path, capsys):
    assert antcar(["worlds", "--render", str(tmp_path), "--family", "city"]) == 0
    assert "[1/1] city" in capsys.readouterr().err
    for part in ("view", "top"):
        png = tmp_path / f"city_{part}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and 5000 < png.stat().st_size < 150000


def test_antcar_worlds_names_a_missing_kit_file(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ANTCAR_DATA", str(tmp_path))
    assert antcar(["worlds", "--family", "seville"]) == 2
    missing = tmp_path / "worlds" / "seville2009" / "world5000_gray.mat"
    assert str(missing) in capsys.readouterr().err


def test_antcar_worlds_checks_a_world_file_before_any_run(tmp_path, capsys, kit):
    """A user's world: the kit's Seville written as a PLY at its robot scale is roomy; the
    .mat at scale 1 (grass for an ant's eye, 10 m across) is not, and the text names the
    options that fix it."""
    import trimesh

    seville = kit / "worlds" / "seville2009" / "world5000_gray.mat"
    world = get_world("seville", 0)
    flat = world.triangles.reshape(-1, 3).astype(float)
    trimesh.Trimesh(flat, np.arange(len(flat)).reshape(-1, 3), process=False).export(
        tmp_path / "seville.ply")
    assert antcar(["worlds", "--world-file", str(tmp_path / "seville.ply"), "--json",
                   "--seed", "3", "--render", str(tmp_path / "pictures")]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["triangles"] == len(world.triangles) and row["seed"] == 3
    assert row["size_m"] == pytest.approx([world.bounds[2] - world.bounds[0],
                                           world.bounds[3] - world.bounds[1]], abs=0.01)
    nest = np.array([row["nest"]])
    assert row["nest_clearance_m"] == pytest.approx(world.clearance(nest)[0], abs=0.01)
    assert row["walks_clear"] and row["nest_clearance_m"] >= 8.0 and row["releases_fit"]
    assert row["warnings"] == []
    for part in ("view", "top"):
        assert (tmp_path / "pictures" / f"seville_{part}.png").read_bytes()[:4] == b"\x89PNG"

    assert antcar(["worlds", "--world-file", str(seville)]) == 0
    text = capsys.readouterr().out
    assert "10.4 x 10.3 m" in text and "0.48 m (9 in 10)" in text
    assert "--nest X,Y chooses another spot" in text and "--reach M brings them in" in text
    assert "warning: " in text and "built for an ant's eye" in text  # the loader's, in the report
    assert antcar(["worlds", "--world-file", str(seville), "--nest", "50,50"]) == 2
    assert "the nest (50, 50) lies outside" in capsys.readouterr().err
    assert antcar(["worlds", "--world-file", str(tmp_path / "none.ply")]) == 2
    assert "none.ply" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # a file or families, not both
        antcar(["worlds", "--world-file", str(seville), "--family", "city"])
    assert "not allowed with argument" in capsys.readouterr().err
