"""PN vectors of simulated views at given poses, offline and without the bus, through the camera
service's own renderer and optic lobes, as a run's configuration sets them up (the diagnostics'
common first step)."""

from __future__ import annotations

import sys

import numpy as np

RENDER_BATCH = 64


class SimViews:
    """The world of a configuration's `[sim]` table, and its views as the camera service would
    turn them into PN vectors."""

    def __init__(self, config: dict):
        from antcar.sim_settings import sim_settings
        from antcar_camera.optic_lobes import OpticLobes
        from antcar_camera.service import make_source
        from antcar_camera.settings import camera_settings
        from antcar_camera.sim.render import FisheyeRenderer
        from antcar_camera.sim_source import load_world

        self.world = load_world(sim_settings(config))
        source, lobe_config, _ = make_source("sim", camera_settings(config), config)
        self.lobes = OpticLobes(lobe_config)
        self._renderer = FisheyeRenderer(
            self.world, size=source.settings.size, supersample=source.settings.supersample,
            fov_deg=source.fov_deg, camera_height=source.settings.camera_height)

    def pns(self, poses: np.ndarray, show_progress: bool = False) -> np.ndarray:
        """float32 (B, n_pn) PN vectors of the views at poses (B, 3) of (x, y, yaw)."""
        from tqdm import tqdm

        out = []
        with tqdm(total=len(poses), desc=f"render {self.world.name}", unit="view",
                  file=sys.stderr, disable=not show_progress) as progress:
            for start in range(0, len(poses), RENDER_BATCH):
                batch = poses[start:start + RENDER_BATCH]
                out.append(self.lobes.process_batch(self._renderer.render_batch(batch)))
                progress.update(len(batch))
        return np.concatenate(out)
