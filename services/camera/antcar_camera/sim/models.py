"""Single models of the data kit for scattering in procedural worlds (`procedural.woodland`).

Sources (`../shared/data/`, see its README for the licences):

- ``models/quaternius_nature/``: Quaternius low-poly nature packs (CC0): Wavefront OBJs, Y up,
  quads and n-gons, colours from the MTL ``Kd``. Blender writes ``Kd`` in linear light, so it is
  converted to sRGB as the renderer's colours are; materials left at Blender's default grey
  (0.64) get a colour from their name (bark, leaves, ...).
- ``worlds/gazebo_oak_tree/oak_tree.mat``: the Gazebo oak tree (CC-BY 3.0, "Open Source
  Robotics Foundation, gazebo_models"), Seville layout, z up, metres.

Each model is read once per process and normalised: its footprint centred on (0, 0) and its
lowest point on the ground, so `placed` only turns, scales and moves it. Degenerate faces
(a repeated vertex) are dropped.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from antcar.paths import kit_file

from .world import load_mat, load_obj, parse_mtl

QUATERNIUS = ("models", "quaternius_nature")
OAK = "oak_tree"

# Models by role, chosen for their low triangle counts (models_summary.csv) so that a woodland
# of a few dozen of them stays near 30k triangles.
KINDS: dict[str, tuple[str, ...]] = {
    "tree": ("trees/Pine_1", "trees/Pine_2", "trees/Pine_3", "trees/Pine_5", "trees/Tree_1",
             "trees/Birch_2", "trees/DeadBirch_2", "trees/DeadBirch_7", "trees/DeadTree_1", OAK),
    "bush": ("nature/Bush_1", "nature/Bush_2", "nature/Plant_1"),
    "grass": ("nature/Grass", "nature/Grass_2", "nature/Grass_Short"),
    "rock": ("nature/Rock_1", "nature/Rock_2", "nature/Rock_3", "nature/Rock_5",
             "nature/Rock_Moss_1", "nature/Rock_Moss_3"),
}

BLENDER_DEFAULT_KD = (0.64, 0.64, 0.64)
# Colours (sRGB) for materials whose Kd is the default, by a word of their name; first match.
NAMED_COLOURS = (
    ("birch_bark", (0.78, 0.76, 0.70)),
    ("bark", (0.36, 0.26, 0.17)),
    ("pine_leaves", (0.15, 0.33, 0.16)),
    ("birch_leaves", (0.42, 0.58, 0.22)),
    ("leaves", (0.24, 0.45, 0.15)),
)


def _srgb(linear: tuple[float, float, float]) -> tuple[float, float, float]:
    return tuple(12.92 * c if c <= 0.0031308 else 1.055 * c ** (1 / 2.4) - 0.055
                 for c in linear)


def material_colours(mtl_path) -> dict[str, tuple[float, float, float]]:
    """sRGB colour of each material of a Quaternius MTL file (see the module docstring)."""
    colours = {}
    for name, kd in parse_mtl(mtl_path).items():
        if np.allclose(kd, BLENDER_DEFAULT_KD, atol=1e-4):
            colours[name] = next((rgb for word, rgb in NAMED_COLOURS if word in name.lower()),
                                 (0.5, 0.5, 0.5))
        else:
            colours[name] = _srgb(kd)
    return colours


@cache
def model(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (T, 3, 3) and colours (T, 3) of a kit model ("trees/Pine_1", ..., or "oak_tree"),
    footprint centred on the origin, base on z = 0. Raises FileNotFoundError naming the path."""
    if name == OAK:
        mesh = load_mat(kit_file("worlds", "gazebo_oak_tree", "oak_tree.mat"))
    else:
        obj = kit_file(*QUATERNIUS, f"{name}.obj")
        mesh = load_obj(obj, up="y", materials=material_colours(obj.with_suffix(".mtl")))
    triangles, colors = mesh.triangles.astype(float), mesh.colors
    # Some models repeat a vertex in a face; such slivers cover no pixel, and the renderer's
    # depth bound divides by their (zero) normal.
    area2 = np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0],
                                    triangles[:, 2] - triangles[:, 0]), axis=1)
    triangles, colors = triangles[area2 > 1e-12], colors[area2 > 1e-12]
    low, high = triangles.reshape(-1, 3).min(axis=0), triangles.reshape(-1, 3).max(axis=0)
    triangles -= [(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, low[2]]
    triangles.flags.writeable = False  # shared by every world of the process
    return triangles, colors


def placed(name: str, x: float, y: float, yaw: float, height: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """Model ``name`` scaled uniformly to ``height`` m, turned by ``yaw`` and stood at (x, y)."""
    triangles, colors = model(name)
    scale = height / triangles[..., 2].max()
    c, s = math.cos(yaw), math.sin(yaw)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) * scale
    return triangles @ turn.T + [x, y, 0.0], colors
