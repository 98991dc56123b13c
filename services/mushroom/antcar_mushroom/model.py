"""The mushroom body: two hemispheres of Kenyon cells and five MBONs.

Structure
---------
PN vector -> hemisphere 1 KCs -> MBONs left_1, right_1
          -> hemisphere 2 KCs -> MBONs left_2, right_2
          -> hemisphere `nest_hemisphere` KCs -> MBON nest

Each hemisphere is a `KCLayer` of n_kc KCs with its own random wiring; the wiring seeds are
derived from the model seed as ``(seed, 1)`` and ``(seed, 2)``, so one seed fixes the whole
model. Why two hemispheres see the same view through different wiring: each random projection
maps some pairs of different views onto overlapping KC codes and so confuses them; independent
projections confuse different pairs, and summing both hemispheres' left/right MBONs in the
steering signal averages these errors like an ensemble. Insects' two mushroom bodies also see
the world from two sides; an experiment can model that with `hemisphere_views`, a pair of
functions each mapping PN vectors (n_pn,) or (B, n_pn) to what that hemisphere sees (e.g. the
view rotated towards its side). By default both hemispheres get the same view.

The nest MBON reads ONE hemisphere's KCs (`nest_hemisphere`, default 1): it only modulates
throttle, needs no left/right opponent pair, and one row keeps the weights a (5, n_kc) array.

With `side_mask_outer` inside the PN code's mask, the left/right MBONs and the nest MBON read
different parts of the view: the hemispheres' KCs sum only the PNs within that radius (the
skyline, without the ground nearest the robot), and the nest MBON reads a third KC layer over
every PN, wired as hemisphere `nest_hemisphere` would be over the whole view. Why: the two
outputs need the world at two scales. Steering needs views that stay alike over metres, so
that the memory's catchment reaches far; the ground 1-2 m away changes with a quarter of a
metre of travel and drowns the skyline in the KC code (masking it out of every MBON cut
Experiment 1's error and homed more Experiment 3 releases on the development seeds). Stopping
needs the opposite: that same near ground is what tells the nest from a metre beside it, and
with it masked out the nest MBON could no longer tell them apart (docs/exp1.md). The weights
stay a (5, n_kc) array; only the KC codes the nest row reads change. With 0.85 it gained in
Experiment 1 but not in the closed loop on the development seeds, so the default is 1.0, one
layer for all five as the paper (docs/exp1.md, "The ground for the nest MBON only").

Each MBON's synapses are a row of levels over its hemisphere's KCs (`depression`, uint8), all 0
(intact, weight 1) before learning. Learning a view under a label applies the learning rule to
the rows of `LABEL_MBONS[label]`: the paper's one-shot depression drops the active KCs'
synapses to weight 0; partial depression lowers them a step at a time (`learning`). An MBON's
unfamiliarity is ``sum(w[kc_active]) / k``: 1 for a novel view, 0 for a view learned under
that MBON's label with one-shot depression.

PN adaptation (`pn_adaptation = "mean"`): before the expansion, every view has the mean of the
views learned so far subtracted, PN by PN (the mean includes the view being learned; outside
learning it is frozen). What is the same in every view, whatever the place and heading, is a
property of the camera and the optic lobes, not of the place: in the simulated worlds it is the
Sobel response of the smooth sky near the zenith and of the image rim, which ring
normalisation turns into a fixed unit-variance pattern; on a robot the chassis or lens
vignetting would add to it. Left in, it picks many of the same KCs in every view; the mean of
one 360° turn is 0.99-1.00 correlated with that of a whole walk (`antcar diagnose`), so a short
stretch of learning already finds it (docs/exp1.md). The baseline is kept as float16, so a
memory reloaded from its file codes views exactly as before. Once an empty memory has learned
`pn_adaptation_warmup` views they are coded anew with the mean of them all: a running mean from
the first view codes it as nothing and the next ones against a few neighbours, so a nest spin
learned first (Experiment 4) held nest codes no later view of the nest gave. A memory saved and
reloaded inside its warm-up keeps its codes (the views themselves are not in the file).
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from antcar.config import not_a_setting
from antcar.pn_code import PNCode
from antcar_mushroom import kernel as compiled
from antcar_mushroom.kc import DEFAULT_SPARSITY, KCLayer, Sparsity
from antcar_mushroom.kernel import resolve_kernel
from antcar_mushroom.labels import LABEL_MBONS, N_MBONS, Label, parse_labels
from antcar_mushroom.learning import (
    LEARNING_RULES,
    LearningRule,
    bits_per_synapse,
    make_learning_rule,
)
from antcar_mushroom.memory import VisualMemory
from antcar_mushroom.outputs import SteeringConfig, ThrottleConfig
from antcar_mushroom.pn_transforms import PN_TRANSFORMS, PNTransform, check_pn, identity

if TYPE_CHECKING:
    from antcar_mushroom.throttle_calibration import CalibrationResult

HemisphereViews = tuple[PNTransform, PNTransform]
PN_ADAPTATIONS = ("none", "mean")


@dataclass(frozen=True)
class MBConfig:
    """Every parameter of the mushroom body: the `[mushroom]` table's model keys, read by
    `antcar.config.read_settings`. The ones in `memory_parameters()` define what a learned memory
    means and are checked when a memory file is loaded; steering and throttle only shape the
    outputs and can change between runs. `n_pn` and `pn_code` are not settings: the service
    takes them from the first thumbnail (`for_views`), experiments from their optic lobes;
    `pn_code` None means unknown (a memory file of format 3)."""

    n_pn: int = not_a_setting(800)
    pn_code: PNCode | None = not_a_setting(None)
    n_kc: int = 5000
    pn_per_kc: int = 4
    sparsity: Sparsity = DEFAULT_SPARSITY
    seed: int = 0
    pn_transform: str = "none"
    nest_hemisphere: int = 1
    learning_rule: str = "one_shot_depression"
    depression_rate: float = 0.25
    depression_levels: int = 4
    pn_adaptation: str = "none"
    pn_adaptation_warmup: int = 0  # views coded with the mean of them all (module docstring)
    nest_learning_rule: str | None = None  # None: the same rule as the other MBONs
    side_mask_outer: float = 1.0  # left/right MBONs' PNs, fractions of R/2 (module docstring)
    kernel: str = "auto"  # KC layer code: auto | numpy | numba (antcar_mushroom.kernel)
    steering: SteeringConfig = field(default_factory=SteeringConfig)
    throttle: ThrottleConfig = field(default_factory=ThrottleConfig)

    def __post_init__(self) -> None:
        for name, kind in (("sparsity", Sparsity), ("steering", SteeringConfig),
                           ("throttle", ThrottleConfig)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"mushroom.{name} must be a {kind.__name__}; got "
                                 f"{getattr(self, name)!r}")
        for name in ("n_pn", "n_kc", "pn_per_kc"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"mushroom.{name} must be a positive integer; got {value!r}")
        if self.pn_per_kc > self.n_pn:
            raise ValueError(f"mushroom.pn_per_kc={self.pn_per_kc} exceeds n_pn={self.n_pn}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"mushroom.seed must be a non-negative integer; got {self.seed!r}")
        if self.pn_transform not in PN_TRANSFORMS:
            raise ValueError(f"mushroom.pn_transform {self.pn_transform!r} is not one of "
                             f"{', '.join(PN_TRANSFORMS)}")
        if self.learning_rule not in LEARNING_RULES:
            raise ValueError(f"mushroom.learning_rule {self.learning_rule!r} is not one of "
                             f"{', '.join(LEARNING_RULES)}")
        self.make_learning_rule()  # raises on a bad rate or number of levels
        if self.nest_learning_rule not in (None, *LEARNING_RULES):
            raise ValueError(f"mushroom.nest_learning_rule {self.nest_learning_rule!r} is not "
                             f"one of {', '.join(LEARNING_RULES)}")
        if self.pn_adaptation not in PN_ADAPTATIONS:
            raise ValueError(f"mushroom.pn_adaptation {self.pn_adaptation!r} is not one of "
                             f"{', '.join(PN_ADAPTATIONS)}")
        if isinstance(self.pn_adaptation_warmup, bool) or \
                not isinstance(self.pn_adaptation_warmup, int) or self.pn_adaptation_warmup < 0:
            raise ValueError(f"mushroom.pn_adaptation_warmup must be a non-negative integer; "
                             f"got {self.pn_adaptation_warmup!r}")
        if self.nest_hemisphere not in (1, 2):
            raise ValueError(f"mushroom.nest_hemisphere must be 1 or 2; got "
                             f"{self.nest_hemisphere!r}")
        if isinstance(self.side_mask_outer, bool) or \
                not isinstance(self.side_mask_outer, (int, float)) or \
                not 0.0 < self.side_mask_outer <= 1.0:
            raise ValueError(f"mushroom.side_mask_outer must be a number in (0, 1] (a fraction of "
                             f"the thumbnail's R/2); got {self.side_mask_outer!r}")
        side = self.side_pns()
        if side is not None and side.size < self.pn_per_kc:
            raise ValueError(f"mushroom.side_mask_outer={self.side_mask_outer} keeps {side.size} "
                             f"PNs, fewer than pn_per_kc={self.pn_per_kc}")
        self.sparsity.active_kcs(self.n_kc)  # raises when k does not fit the layer
        resolve_kernel(self.kernel)  # raises on an unknown kernel, or numba asked and missing

    @property
    def k(self) -> int:
        return self.sparsity.active_kcs(self.n_kc)

    def for_views(self, n_pn: int, pn_code: PNCode | None) -> MBConfig:
        """This config for views of `n_pn` PNs coded as `pn_code`."""
        return dataclasses.replace(self, n_pn=n_pn, pn_code=pn_code)

    def side_pns(self) -> np.ndarray | None:
        """The indices of the PNs the left/right MBONs' KCs read, or None when they read every
        PN as the nest MBON does: `side_mask_outer` at or beyond the PN code's mask, or the code
        unknown (a memory of format 3 keeps one layer, as it was learned)."""
        code = self.pn_code
        if code is None or self.side_mask_outer >= code.mask_outer:
            return None
        if code.n_pn != self.n_pn:
            raise ValueError(f"the PN code {code} has {code.n_pn} PNs, but the model has "
                             f"n_pn={self.n_pn}")
        return code.pns_within(self.side_mask_outer)

    def make_learning_rule(self, nest: bool = False) -> LearningRule:
        """The rule of the left/right MBONs, or with `nest` of the nest MBON."""
        name = (self.nest_learning_rule or self.learning_rule) if nest else self.learning_rule
        return make_learning_rule(name, self.depression_rate, self.depression_levels)

    @property
    def partial(self) -> bool:
        return "partial_depression" in (self.learning_rule, self.nest_learning_rule)

    def memory_parameters(self) -> dict:
        """The parameters a learned memory depends on, as plain JSON-ready values."""
        return {
            "n_pn": self.n_pn,
            "n_kc": self.n_kc,
            "pn_per_kc": self.pn_per_kc,
            "sparsity": [self.sparsity.mode, self.sparsity.value],
            "seed": self.seed,
            "pn_transform": self.pn_transform,
            "nest_hemisphere": self.nest_hemisphere,
            "learning_rule": self.learning_rule,
            # Only partial depression has these; None keeps a one-shot file's header short.
            "depression_rate": float(self.depression_rate) if self.partial else None,
            "depression_levels": self.depression_levels if self.partial else None,
            "pn_adaptation": self.pn_adaptation,
            "nest_learning_rule": self.nest_learning_rule,
            "pn_code": None if self.pn_code is None else self.pn_code.to_list(),
            "side_mask_outer": float(self.side_mask_outer),
        }


class MushroomBody(VisualMemory):
    """The MB model (module docstring). Its outputs' state (the steering and throttle filters)
    is not part of the memory: `outputs.OutputStage` turns its unfamiliarity into commands.

    config: all parameters. hemisphere_views: optional per-hemisphere view functions.
    kc_layers: optional pre-built layers with the `KCLayer` interface (the dense reference uses
    this): the two hemispheres, and the nest MBON's own layer when the config gives the sides
    part of the view (`MBConfig.side_pns`); by default they are built from the config.
    The single-view methods reuse internal buffers, so one instance serves one thread.
    """

    def __init__(
        self,
        config: MBConfig | None = None,
        *,
        hemisphere_views: HemisphereViews | None = None,
        kc_layers: Sequence[KCLayer] | None = None,
    ) -> None:
        self.config = config = config or MBConfig()
        self.side_pns = config.side_pns()
        n_side_pn = config.n_pn if self.side_pns is None else self.side_pns.size
        if kc_layers is None:
            kc_layers = [self._layer(config, n_side_pn, hemisphere) for hemisphere in (1, 2)]
            if self.side_pns is not None:
                kc_layers.append(self._layer(config, config.n_pn, config.nest_hemisphere))
        self.layers = tuple(kc_layers)
        self.hemispheres = self.layers[:2]
        expected = [n_side_pn, n_side_pn] + ([] if self.side_pns is None else [config.n_pn])
        if len(self.layers) != len(expected):
            raise ValueError(f"this mushroom body has {len(expected)} KC layers; got "
                             f"{len(self.layers)}")
        for layer, n_pn in zip(self.layers, expected, strict=True):
            if (layer.n_pn, layer.n_kc, layer.k) != (n_pn, config.n_kc, config.k):
                raise ValueError(
                    f"KC layer (n_pn={layer.n_pn}, n_kc={layer.n_kc}, k={layer.k}) does not match "
                    f"the config (n_pn={n_pn}, n_kc={config.n_kc}, k={config.k})"
                )
        self.hemisphere_views: tuple[Callable, Callable] = hemisphere_views or (identity, identity)
        self.n_pn = config.n_pn
        self.k = config.k
        # One rule per MBON row (the nest MBON may have its own): gains (5, levels) padded
        # with each rule's last gain, so a level index reads the same weight in every row.
        self.rules = [config.make_learning_rule(nest=row == N_MBONS - 1)
                      for row in range(N_MBONS)]
        self.levels = max(rule.levels for rule in self.rules)
        self._gains = np.stack([np.pad(rule.gains, (0, self.levels - rule.levels), mode="edge")
                                for rule in self.rules])
        # The KC layer (a row of `kc_active`) each MBON reads.
        nest_layer = config.nest_hemisphere - 1 if self.side_pns is None else 2
        self.mbon_layer = np.array([0, 0, 1, 1, nest_layer])
        # Both hemispheres in one compiled call when they see the same view.
        self._compiled_pair = (hemisphere_views is None and isinstance(self.hemispheres[0], KCLayer)
                               and self.hemispheres[0].compiled_with(self.hemispheres[1]))
        self.depression = np.zeros((N_MBONS, config.n_kc), dtype=np.uint8)
        self.adapts = config.pn_adaptation == "mean"
        self.pn_baseline = np.zeros(config.n_pn, dtype=np.float16)
        self._n_views = dict.fromkeys(Label, 0)
        self._warmup: list[tuple[np.ndarray, np.ndarray]] = []  # (PNs, labels) learned in it
        # The throttle curve fitted from the walk this memory learned (throttle_calibration),
        # kept in its file so that a restarted service homes with it; None until a fit.
        self.throttle_fit: CalibrationResult | None = None

    @staticmethod
    def _layer(config: MBConfig, n_pn: int, hemisphere: int) -> KCLayer:
        return KCLayer(n_pn, config.n_kc, config.pn_per_kc, (config.seed, hemisphere),
                       config.sparsity, config.pn_transform, config.kernel)

    # --- coding ---------------------------------------------------------------------------
    def kc_active(self, pn: np.ndarray) -> np.ndarray:
        """int32 (L, k): the active KCs of each KC layer (hemisphere 1 and 2, then the nest
        MBON's own layer when it has one) for one PN vector."""
        pn = self._adapted(np.asarray(pn, dtype=np.float32), self.pn_baseline)
        side = pn if self.side_pns is None else pn[self.side_pns]
        if self._compiled_pair:
            codes = self.hemispheres[0].activate_pair(self.hemispheres[1], side)
        else:
            codes = np.stack([layer.activate(view(side)) for layer, view
                              in zip(self.hemispheres, self.hemisphere_views, strict=True)])
        if self.side_pns is None:
            return codes
        return np.concatenate([codes, self.layers[2].activate(pn)[None]])

    def kc_active_batch(self, pns: np.ndarray) -> np.ndarray:
        """int32 (L, B, k): `kc_active` for each of B PN vectors."""
        return self._kc_active_batch(np.asarray(pns, dtype=np.float32), self.pn_baseline)

    def _kc_active_batch(self, pns: np.ndarray, baseline: np.ndarray) -> np.ndarray:
        pns = self._adapted(pns, baseline)
        side = pns if self.side_pns is None else pns[:, self.side_pns]
        codes = [layer.activate_batch(view(side)) for layer, view
                 in zip(self.hemispheres, self.hemisphere_views, strict=True)]
        if self.side_pns is not None:
            codes.append(self.layers[2].activate_batch(pns))
        return np.stack(codes)

    def _adapted(self, pns: np.ndarray, baseline: np.ndarray) -> np.ndarray:
        """PN vectors less the adaptation baseline (one per row, or one for all)."""
        if not self.adapts:
            return pns
        return check_pn(pns, self.n_pn, batch=pns.ndim != 1) - baseline.astype(np.float32)

    def _advance_baseline(self, pns: np.ndarray) -> np.ndarray:
        """float16 (B, n_pn): the baseline each of B views to be learned is coded with; the
        running mean moves through them in order, rounded to float16 at every view as a
        one-at-a-time learner would."""
        baselines = np.empty(pns.shape, dtype=np.float16)
        n = sum(self._n_views.values())
        baseline = self.pn_baseline
        for row, pn in enumerate(pns):
            n += 1
            mean = baseline.astype(np.float32)
            baseline = (mean + (pn - mean) / np.float32(n)).astype(np.float16)
            baselines[row] = baseline
        self.pn_baseline = baseline
        return baselines

    def _readout(self, kc_active: np.ndarray) -> np.ndarray:
        """Unfamiliarity (..., 5) from kc_active (L, ..., k)."""
        if self._compiled_pair and kc_active.ndim == 2:
            weights = np.empty((N_MBONS, self.k), dtype=np.float32)
            compiled.synapse_weights(kc_active, self.mbon_layer, self.depression,
                                     self._gains, weights)
            # numpy's sum, as below: the same float32 rounding order
            return weights.sum(axis=-1, dtype=np.float32) / np.float32(self.k)
        per_mbon = kc_active[self.mbon_layer]  # (5, ..., k)
        # Index the flattened levels (row offset + KC): one gather instead of 2-D indexing.
        offsets = (np.arange(N_MBONS) * self.depression.shape[1]).reshape(
            (N_MBONS,) + (1,) * (per_mbon.ndim - 1))
        levels = np.take(self.depression.reshape(-1), per_mbon + offsets)
        gain_rows = (np.arange(N_MBONS) * self.levels).reshape(offsets.shape)
        intact = np.take(self._gains.reshape(-1), levels + gain_rows).sum(axis=-1,
                                                                          dtype=np.float32)
        return np.moveaxis(intact / np.float32(self.k), 0, -1)

    def unfamiliarity(self, pn: np.ndarray) -> np.ndarray:
        return self._readout(self.kc_active(pn))

    def unfamiliarity_batch(self, pns: np.ndarray) -> np.ndarray:
        return self._readout(self.kc_active_batch(pns))

    # --- learning --------------------------------------------------------------------------
    def learn(self, pn: np.ndarray, label: Label | str | int, streaming: bool = False) -> None:
        self.learn_batch(np.asarray(pn, dtype=np.float32)[None], [label], streaming)

    def learn_batch(self, pns: np.ndarray, labels: Sequence[Label | str | int],
                    streaming: bool = False) -> None:
        """Learn B views. An empty memory's first `pn_adaptation_warmup` views are coded anew
        with their mean (module docstring) at the end of the batch, or with `streaming` (views
        one call at a time) when the warm-up is complete or `end_warmup` is called."""
        pns = np.asarray(pns)
        if pns.ndim != 2:
            raise ValueError(f"learn_batch needs PN vectors (B, {self.n_pn}); got {pns.shape}")
        labels = parse_labels(labels, pns.shape[0])
        pns = np.asarray(pns, dtype=np.float32)
        learned = sum(self._n_views.values())
        if self._warmup_left() and learned == sum(len(held) for held, _ in self._warmup):
            self._warmup.append((pns, labels))  # every view so far: they can be coded anew
        self._learn_coded(pns, labels, self._advance_baseline(pns) if self.adapts
                          else self.pn_baseline)
        if not streaming or not self._warmup_left():
            self.end_warmup()

    def _warmup_left(self) -> int:
        learned = sum(self._n_views.values())
        return max(0, self.config.pn_adaptation_warmup - learned) if self.adapts else 0

    def end_warmup(self) -> bool:
        """Code the warm-up's views anew, as many as it takes with their mean and any beyond
        with the running mean, as if learned so from the start; whether there were any."""
        if not self._warmup:
            return False
        pns = np.concatenate([held for held, _ in self._warmup])
        labels = np.concatenate([held for _, held in self._warmup])
        self._warmup = []
        self.restore(np.zeros_like(self.depression), {}, np.zeros(self.n_pn, np.float16))
        first = min(len(pns), self.config.pn_adaptation_warmup)
        self._learn_coded(pns[:first], labels[:first], self._advance_baseline(pns[:first])[-1])
        if first < len(pns):
            self._learn_coded(pns[first:], labels[first:], self._advance_baseline(pns[first:]))
        return True

    def _learn_coded(self, pns: np.ndarray, labels: np.ndarray, baselines: np.ndarray) -> None:
        """Learn views coded against `baselines` (one per view, or one for all)."""
        kc_active = self._kc_active_batch(pns, baselines)
        for label in Label:
            chosen = labels == label
            for row in LABEL_MBONS[label]:
                views = kc_active[self.mbon_layer[row], chosen]
                self.rules[row].update(self.depression[row], views)
            self._n_views[label] += int(np.count_nonzero(chosen))

    # --- state -----------------------------------------------------------------------------
    @property
    def n_views(self) -> dict[Label, int]:
        return dict(self._n_views)

    @property
    def weights(self) -> np.ndarray:
        """float32 (5, n_kc): each synapse's weight (1 = intact)."""
        return np.take_along_axis(self._gains, self.depression.astype(np.intp), axis=1)

    @property
    def bits_per_synapse(self) -> int:
        return bits_per_synapse(self.levels)

    def depressed_fraction(self) -> np.ndarray:
        """float32 (5,): fraction of each MBON's synapses that learning has changed."""
        return np.count_nonzero(self.depression, axis=1).astype(np.float32) / self.config.n_kc

    def memory_bytes(self) -> int:
        """Bytes of the packed synapse levels plus the float16 PN baseline when the MB adapts
        (the learned state; the wiring comes from the seed)."""
        return (math.ceil(self.depression.size * self.bits_per_synapse / 8)
                + (2 * self.n_pn if self.adapts else 0))

    def wiring_fingerprint(self) -> int:
        """CRC32 over every KC layer's wiring (see `KCLayer.fingerprint`)."""
        fingerprints = np.array([layer.fingerprint() for layer in self.layers], dtype="<u4")
        return zlib.crc32(fingerprints.tobytes())

    def restore(self, depression: np.ndarray, n_views: dict[Label, int],
                pn_baseline: np.ndarray | None = None) -> None:
        """Replace the learned state (used when loading a memory file)."""
        depression = np.asarray(depression)
        if depression.shape != self.depression.shape:
            raise ValueError(f"synapse levels must have shape {self.depression.shape}; got "
                             f"{depression.shape}")
        for row, rule in zip(depression, self.rules, strict=True):
            if row.size and int(row.max()) >= rule.levels:
                raise ValueError(f"synapse level {int(row.max())} does not exist: {rule.name} "
                                 f"has {rule.levels} levels")
        self.depression = depression.astype(np.uint8)
        if pn_baseline is not None:
            pn_baseline = np.asarray(pn_baseline, dtype=np.float16)
            if pn_baseline.shape != (self.n_pn,) or not np.isfinite(pn_baseline).all():
                raise ValueError(f"the PN baseline must be {self.n_pn} finite values")
            self.pn_baseline = pn_baseline.copy()
        self._n_views = {label: int(n_views.get(label, 0)) for label in Label}
        self._warmup = []

