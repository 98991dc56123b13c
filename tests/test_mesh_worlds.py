"""Worlds from mesh files (PLY, STL, OFF, glTF/GLB, COLLADA), read through trimesh: the same
triangles where the file put them, its colours, the up axis, and bad files refused by name."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh

from antcar_camera.sim.mesh_file import MESH_SUFFIXES
from antcar_camera.sim.world import DEFAULT_GREY, WorldFileError, world_from_file

RED = (200, 30, 30, 255)


def _post() -> trimesh.Trimesh:
    """A red post, 1 x 2 m and 3 m tall, standing at (5, 5) on the ground (z-up)."""
    post = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    post.apply_translation((5.0, 5.0, 1.5))
    post.visual.face_colors = np.tile(RED, (len(post.faces), 1))
    return post


def _y_up(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The z-up mesh as a y-up file stores it: (x, y, z) -> (x, z, -y)."""
    lying = mesh.copy()
    lying.vertices = np.column_stack([mesh.vertices[:, 0], mesh.vertices[:, 2],
                                      -mesh.vertices[:, 1]])
    return lying


def _sorted_triangles(triangles: np.ndarray) -> np.ndarray:
    """Triangles in an order that does not depend on the file's vertex and face order."""
    corners = np.sort(np.round(np.asarray(triangles, float), 5).view(
        [("x", float), ("y", float), ("z", float)]).reshape(len(triangles), 3), axis=1)
    return np.sort(corners, axis=0)


@pytest.mark.parametrize("suffix, coloured", [(".ply", True), (".stl", False), (".off", False),
                                              (".dae", True)])
def test_a_z_up_mesh_file_gives_its_triangles_and_colours(tmp_path, suffix, coloured):
    post = _post()
    path = tmp_path / f"post{suffix}"
    post.export(path)
    world = world_from_file(path)
    assert world.name == "post"
    np.testing.assert_array_equal(_sorted_triangles(world.triangles),
                                  _sorted_triangles(post.triangles))
    assert world.bounds == pytest.approx((4.5, 4.0, 5.5, 6.0))
    expected = np.array(RED[:3]) / 255.0 if coloured else np.full(3, DEFAULT_GREY)
    np.testing.assert_allclose(world.colors, np.tile(expected, (12, 1)), atol=1e-6)


def test_a_gltf_is_read_y_up_whatever_the_up_option_says(tmp_path, caplog):
    """glTF's specification makes +y up: the post, written y-up, stands on the ground."""
    post = _post()
    path = tmp_path / "post.glb"
    _y_up(post).export(path)
    with caplog.at_level(logging.WARNING):
        world = world_from_file(path, up="z")
    np.testing.assert_allclose(_sorted_triangles(world.triangles).view(float),
                               _sorted_triangles(post.triangles).view(float), atol=1e-5)
    np.testing.assert_allclose(world.colors, np.tile(np.array(RED[:3]) / 255.0, (12, 1)),
                               atol=1e-6)
    assert "below the ground" not in caplog.text


def test_a_scene_places_each_part_by_its_transform_and_keeps_its_colour(tmp_path):
    """Two parts of one file, each placed by its node's transform: a red post, and a blue one
    moved 10 m east that the file stores at the origin."""
    red, blue = _post(), trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    blue.visual.face_colors = np.tile((0, 0, 255, 255), (12, 1))
    scene = trimesh.Scene()
    scene.add_geometry(red, node_name="red")
    scene.add_geometry(blue, node_name="blue",
                       transform=trimesh.transformations.translation_matrix((15.0, 5.0, 0.5)))
    path = tmp_path / "posts.glb"
    scene.export(path)
    world = world_from_file(path)  # y-up: the scene's (x, y, z) comes in as (x, -z, y)
    blue_faces = np.isclose(world.colors[:, 2], 1.0)
    assert blue_faces.sum() == 12 and np.isclose(world.colors[~blue_faces, 0], 200 / 255).all()
    centre = world.triangles[blue_faces].reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(centre, (15.0, -0.5, 5.0), atol=1e-5)


def test_vertex_colours_of_a_scan_are_averaged_over_each_face(tmp_path):
    """A scan's PLY colours its vertices: a face's colour is its corners' mean."""
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]], float)
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    colours = np.array([[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255],
                        [255, 255, 255, 255]], np.uint8)
    scan = trimesh.Trimesh(vertices, faces, vertex_colors=colours, process=False)
    path = tmp_path / "scan.ply"
    scan.export(path)
    world = world_from_file(path)
    np.testing.assert_allclose(world.colors, colours[faces, :3].mean(axis=1) / 255.0, atol=0.01)


def test_a_textured_face_takes_the_texture_under_its_corners(tmp_path):
    from PIL import Image

    quad = trimesh.Trimesh([[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2]], [[0, 1, 2], [0, 2, 3]],
                           process=False)  # a wall in the x-z plane, y-up: lying in glTF
    green = Image.new("RGB", (4, 4), (20, 180, 40))
    quad.visual = trimesh.visual.TextureVisuals(
        uv=[[0, 0], [1, 0], [1, 1], [0, 1]], image=green)
    path = tmp_path / "wall.glb"
    quad.export(path)
    world = world_from_file(path)
    np.testing.assert_allclose(world.colors, np.tile(np.array([20, 180, 40]) / 255.0, (2, 1)),
                               atol=0.02)


def test_a_y_up_ply_stands_up_with_up_y(tmp_path, caplog):
    post = _post()
    path = tmp_path / "post.ply"
    _y_up(post).export(path)
    with caplog.at_level(logging.WARNING):
        world_from_file(path)
    assert "pass --world-up y" in caplog.text
    world = world_from_file(path, up="y")
    np.testing.assert_allclose(_sorted_triangles(world.triangles).view(float),
                               _sorted_triangles(post.triangles).view(float), atol=1e-9)


def test_bad_mesh_files_are_refused_naming_the_file(tmp_path):
    cloud = tmp_path / "cloud.ply"
    trimesh.PointCloud(np.random.default_rng(0).uniform(0, 5, (50, 3))).export(cloud)
    with pytest.raises(WorldFileError, match=r"cloud\.ply: no triangles .*point cloud"):
        world_from_file(cloud)
    garbage = tmp_path / "garbage.glb"
    garbage.write_bytes(b"glTF\x02\x00\x00\x00" + bytes(range(256)) * 4)
    with pytest.raises(WorldFileError, match=r"garbage\.glb: not a readable \.glb mesh"):
        world_from_file(garbage)
    with pytest.raises(FileNotFoundError, match="missing.stl"):
        world_from_file(tmp_path / "missing.stl")
    far = _post()
    far.apply_translation((3.0e6, 0.0, 0.0))  # map coordinates
    far.export(tmp_path / "utm.stl")
    with pytest.raises(WorldFileError, match=r"utm\.stl: coordinates reach .* centre"):
        world_from_file(tmp_path / "utm.stl")
    with pytest.raises(WorldFileError, match=r"use \.mat, \.obj or one of " +
                       ", ".join(MESH_SUFFIXES).replace(".", r"\.")):
        world_from_file(tmp_path / "world.fbx")


def test_a_suite_world_written_as_ply_reads_back_the_same(tmp_path):
    """A whole world of the suite (city seed 3, some 20,000 triangles of the kit's models) as a
    user would bring it, a PLY with face colours: the same triangles, the colours to 8 bits."""
    from antcar_camera.sim.world import procedural

    city = procedural("city", 3)
    flat = city.triangles.reshape(-1, 3).astype(float)
    mesh = trimesh.Trimesh(flat, np.arange(len(flat)).reshape(-1, 3), process=False,
                           face_colors=np.round(city.colors * 255).astype(np.uint8))
    mesh.export(tmp_path / "city.ply")
    world = world_from_file(tmp_path / "city.ply")
    np.testing.assert_array_equal(world.triangles, city.triangles)
    np.testing.assert_allclose(world.colors, city.colors, atol=0.5 / 255 + 1e-6)


def test_a_world_in_the_wrong_units_is_warned_of(tmp_path, caplog, kit):
    """A file has no units: a garden in millimetres is 20 km wide, and the kit's Seville at
    scale 1 is grass for an ant's eye, lower than the lens. Both load, and say so."""
    garden = trimesh.util.concatenate([_post(), trimesh.creation.box(extents=(20.0, 20.0, 0.5))])
    garden.apply_scale(1000.0)
    garden.export(tmp_path / "garden_mm.stl")
    seville = kit / "worlds" / "seville2009" / "world5000_gray.mat"
    with caplog.at_level(logging.WARNING):
        world_from_file(tmp_path / "garden_mm.stl")
        world_from_file(seville)
    assert "garden_mm.stl is 20000 m across: if its units are millimetres, pass --world-scale " \
           "0.001" in caplog.text
    assert "world5000_gray.mat: 9 in 10 of its triangles top out below 0.48 m" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        world_from_file(tmp_path / "garden_mm.stl", scale=0.001)
        world_from_file(seville, scale=30.0)
    assert caplog.text == ""


def test_a_world_too_big_to_render_quickly_is_warned_of(tmp_path, caplog, monkeypatch):
    import antcar_camera.sim.world as world_module

    _post().export(tmp_path / "post.ply")  # 12 triangles
    monkeypatch.setattr(world_module, "MANY_TRIANGLES", 12)
    with caplog.at_level(logging.WARNING):
        world_from_file(tmp_path / "post.ply")
    assert caplog.text == ""
    monkeypatch.setattr(world_module, "MANY_TRIANGLES", 11)
    with caplog.at_level(logging.WARNING):
        world_from_file(tmp_path / "post.ply")
    assert "post.ply has 12 triangles, and every view draws them all" in caplog.text


def test_a_world_in_survey_heights_is_warned_of(tmp_path, caplog):
    """A scan's terrain 100 m up floats over the ground plane, under the lens; one 50 m down is
    under it, which an up axis would not fix: each says to move it."""
    ground = trimesh.creation.box(extents=(20.0, 20.0, 0.2)).subdivide().subdivide()  # terrain
    for name, shift in (("floating", 100.0), ("sunk", -50.0), ("level", 0.0)):
        scene = trimesh.util.concatenate([_post(), ground])
        scene.apply_translation((0.0, 0.0, shift))
        scene.export(tmp_path / f"{name}.ply")
    with caplog.at_level(logging.WARNING):
        world_from_file(tmp_path / "floating.ply")
    assert "floating.ply: nothing in it comes nearer than 99.90 m to the ground" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        world_from_file(tmp_path / "sunk.ply")
    assert "sunk.ply: 100 % of its vertices lie below the ground plane" in caplog.text
    assert "--world-up" not in caplog.text and "move it up" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        world_from_file(tmp_path / "level.ply")
    assert caplog.text == ""
