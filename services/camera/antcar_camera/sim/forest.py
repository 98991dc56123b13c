"""The "forest" world: the real Gazebo forest layout of ctu-mrs (`mrs_simple_forest` in the data
kit, BSD-3-Clause): 500 primitive trees (trunk 4 m, sphere crown r 1.5 m at 5.2 m) over about
100 x 100 m, in metres, on a flat ground plane.

The layout has no open ground: trees stand about 4.5 m apart and no spot is 8 m from every crown,
as the closed-loop protocols' learning walks need. A seed therefore picks where the arena lies in
the forest, and the trees of a clearing there are left out (a nest site in a clearing, as
desert ants' often are); the rest of the layout is untouched. Trees farther than `VIEW_R` from
the clearing are left out too: at that range they are a few pixels of a 64 px image, mostly
hidden behind nearer trunks, and they would cost the renderer most of its time.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from antcar.paths import kit_file

from .shading import GroundModel, SkyModel
from .shapes import MeshBuilder
from .world import World, load_mat

FOREST_FILE = ("worlds", "mrs_simple_forest", "simple_forest_full.mat")
ARENA_HALF = 21.0  # 18 m of releases + 1 m margin round a nest within 2 m of the centre
# The clearing keeps every crown 8 m (the learning-walk radius) from any nest in the centre
# +-2 m square: 2 sqrt 2 + 1.5 + 8 m.
CLEARING_R = 12.5
VIEW_R = 40.0  # trees kept round the clearing
CENTRE_MAX = 12.0  # clearing centres lie within +-12 m, so views reach little past the layout


@lru_cache(maxsize=1)
def _layout() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Triangles, colours, tree positions (N, 2) and each triangle's tree index."""
    from scipy.io import loadmat
    from scipy.spatial import cKDTree

    path = kit_file(*FOREST_FILE)
    mesh = load_mat(path)
    trees = np.asarray(loadmat(path, variable_names=["tree_xy_yaw"])["tree_xy_yaw"], float)[:, :2]
    # Each triangle belongs to the tree whose axis is nearest its centroid (trees are 4 m apart,
    # their parts within 1.5 m of the axis).
    _, owner = cKDTree(trees).query(mesh.triangles.mean(axis=1)[:, :2].astype(float))
    return mesh.triangles, mesh.colors, trees, owner


def forest(seed: int = 0, scale: float = 1.0) -> World:
    """The Gazebo forest round a seeded clearing; ``scale`` multiplies every length."""
    triangles, colors, trees, owner = _layout()
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-CENTRE_MAX, CENTRE_MAX, 2)
    distance = np.hypot(*(trees - centre).T)
    keep = ((distance >= CLEARING_R) & (distance <= VIEW_R))[owner]
    # Lit by the same sun as the procedural worlds, so crowns are shaded spheres, not discs.
    mesh = MeshBuilder(rng, jitter=0.04)
    mesh.add(triangles[keep], colors[keep])
    lit_triangles, lit_colors = mesh.build()
    x, y = centre
    bounds = (x - ARENA_HALF, y - ARENA_HALF, x + ARENA_HALF, y + ARENA_HALF)
    return World(lit_triangles * scale, lit_colors, tuple(b * scale for b in bounds),
                 name=f"forest-{seed}",
                 # Gazebo's grass plane, textured like the other worlds' ground.
                 ground=GroundModel(rgb=(0.33, 0.40, 0.20), contrast=0.3, cell_m=0.25,
                                    fade_m=12.0),
                 sky=SkyModel())
