"""Worlds from the mesh formats that scans, Gazebo models and 3-D tools write, read by trimesh:
PLY (photogrammetry and lidar scans, often with vertex colours), STL, OFF, glTF/GLB (Blender,
Sketchfab) and COLLADA `.dae` (Gazebo's models; needs pycollada).

Every triangle of every part is kept, placed by the file's own transforms. A face's colour is
its face colour, else the mean of its corners' vertex colours, else the texture under its
corners or its material's base colour (trimesh's `to_color`), else grey. Units are the file's,
times ``scale``.

Up axis: glTF is y-up by its specification, so a .gltf/.glb is always read y-up; the other
formats have no rule (scans are mostly z-up, Blender's exports y-up), so ``up`` says.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .world import DEFAULT_GREY, World, WorldFileError, check_up, checked_world, z_up

MESH_SUFFIXES = (".ply", ".stl", ".off", ".glb", ".gltf", ".dae")
Y_UP_SUFFIXES = (".glb", ".gltf")


def load_mesh(path: str | Path, scale: float = 1.0, up: str = "z", **world_args) -> World:
    """A world from a mesh file of `MESH_SUFFIXES` (see the module docstring)."""
    import trimesh  # the [sim] extra; only this loader needs it

    check_up(up)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"world file not found: {path}")
    suffix = path.suffix.lower()
    if suffix in Y_UP_SUFFIXES:
        up = "y"
    try:
        scene = trimesh.load(path, force="scene", process=False)
    except ImportError as error:  # COLLADA's reader is a separate package
        raise WorldFileError(f"{path}: reading {suffix} needs {error.name or 'a package'} "
                             "(pip install pycollada)") from None
    except Exception as error:  # trimesh raises many types for a file it cannot parse
        raise WorldFileError(f"{path}: not a readable {suffix} mesh ({error})") from None
    parts = [_coloured_triangles(scene, node) for node in scene.graph.nodes_geometry]
    parts = [part for part in parts if part is not None]
    if not parts:
        raise WorldFileError(f"{path}: no triangles (a point cloud or lines only?); a world "
                             "needs a surface mesh")
    triangles = np.concatenate([t for t, _ in parts]) * scale
    colours = np.concatenate([c for _, c in parts])
    world_args.setdefault("name", path.stem)
    return checked_world(path, z_up(triangles, up), colours, world_args)


def _coloured_triangles(scene, node: str) -> tuple[np.ndarray, np.ndarray] | None:
    """One placed part of the scene: its triangles (T, 3, 3) in the scene's frame and their
    colours (T, 3) in [0, 1]; None for a part with no faces."""
    import trimesh

    transform, name = scene.graph[node]
    mesh = scene.geometry[name]
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        return None
    vertices = trimesh.transformations.transform_points(mesh.vertices, transform)
    return vertices[mesh.faces], _face_colours(mesh)


def _face_colours(mesh) -> np.ndarray:
    """RGB (T, 3) in [0, 1] of a part's faces (see the module docstring)."""
    import trimesh

    visual, count = mesh.visual, len(mesh.faces)
    if isinstance(visual, trimesh.visual.ColorVisuals):
        if not visual.defined:
            return np.full((count, 3), DEFAULT_GREY)
        return np.asarray(visual.face_colors[:, :3], float) / 255.0
    if visual.uv is not None:  # the texture (or the base colour) at each corner, averaged
        corners = np.asarray(visual.to_color().vertex_colors, float)[:, :3][mesh.faces]
        return corners.mean(axis=1) / 255.0
    base = np.asarray(visual.material.main_color[:3], float) / 255.0
    return np.tile(base, (count, 1))
