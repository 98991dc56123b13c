"""Dense reference implementation of the KC layer, for checking and benchmarking only.

`DenseKCLayer` computes the same model as `KCLayer` as a matrix product, ``pn @ W`` with W the
(n_pn, n_kc) float32 matrix holding a 1 where a PN feeds a KC, followed by the same
k-winner-take-all. It is what a straightforward implementation would do; the model itself
never builds W (a 50,000-KC layer's W is 160 MB and costs 40 million multiply-adds per view).
"""

from __future__ import annotations

import numpy as np

from antcar_mushroom.kc import KCLayer, top_k_indices
from antcar_mushroom.model import MushroomBody
from antcar_mushroom.pn_transforms import check_pn


def dense_wiring_matrix(layer: KCLayer) -> np.ndarray:
    """float32 (n_pn, n_kc): 1 where PN i feeds KC j (each column sums to pn_per_kc)."""
    matrix = np.zeros((layer.n_pn, layer.n_kc), dtype=np.float32)
    kcs = np.repeat(np.arange(layer.n_kc), layer.pn_per_kc)
    matrix[layer.wiring.ravel(), kcs] = 1.0
    return matrix


class DenseKCLayer:
    """The `KCLayer` interface computed with a dense wiring matrix (see the module docstring)."""

    def __init__(self, layer: KCLayer) -> None:
        self.sparse = layer
        self.n_pn, self.n_kc, self.k = layer.n_pn, layer.n_kc, layer.k
        self.pn_per_kc, self.wiring = layer.pn_per_kc, layer.wiring
        self.pn_transform = layer.pn_transform
        self.matrix = dense_wiring_matrix(layer)

    def fingerprint(self) -> int:
        return self.sparse.fingerprint()

    def drive(self, pn: np.ndarray) -> np.ndarray:
        return self.pn_transform(check_pn(pn, self.n_pn, batch=False)) @ self.matrix

    def drive_batch(self, pns: np.ndarray) -> np.ndarray:
        return self.pn_transform(check_pn(pns, self.n_pn, batch=True)) @ self.matrix

    def activate(self, pn: np.ndarray) -> np.ndarray:
        return top_k_indices(self.drive(pn), self.k)

    def activate_batch(self, pns: np.ndarray) -> np.ndarray:
        return np.stack([top_k_indices(drive, self.k) for drive in self.drive_batch(pns)])


def dense_mushroom_body(mb: MushroomBody) -> MushroomBody:
    """A copy of `mb` (config, views, weights) whose KC layers are `DenseKCLayer`s."""
    dense = MushroomBody(mb.config, hemisphere_views=mb.hemisphere_views,
                         kc_layers=[DenseKCLayer(layer) for layer in mb.layers])
    dense.restore(mb.depression, mb.n_views, mb.pn_baseline)
    return dense
