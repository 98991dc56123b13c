"""AntCar mushroom-body service: sparse Kenyon-cell memory and five MBONs.

The model (numpy only, so it runs on a Raspberry Pi; numba, the `[fast]` extra, speeds it up):

- `KCLayer`: fixed random PN -> KC expansion with k-winner-take-all (`kc.py`), computed with
  numpy or by the compiled kernel (`kernel.py`), with the same results.
- `MushroomBody` / `MBConfig`: two hemispheres, five MBONs and learning (`model.py`);
  `OutputStage`: steering and throttle from the MBONs (`outputs.py`); `PerfectMemory` is the
  store-everything baseline on the same `VisualMemory` interface.
- `MushroomCore`: the service's rules without a bus (`core.py`); `service.py` is its adapter.
- `memory_file`: compact, checked memory files and `MemoryStore`.
- `reference`: the dense matrix version of the KC layer, for tests and benchmarks.
"""

from antcar_mushroom.kc import DEFAULT_SPARSITY, KCLayer, Sparsity, top_k_indices
from antcar_mushroom.labels import LABEL_MBONS, MBON_NAMES, Label
from antcar_mushroom.learning import LEARNING_RULES, LearningRule, OneShotDepression
from antcar_mushroom.memory import VisualMemory
from antcar_mushroom.model import MBConfig, MushroomBody
from antcar_mushroom.outputs import (
    LostSearch,
    OutputStage,
    Steering,
    SteeringConfig,
    Throttle,
    ThrottleConfig,
    side_balance,
    steering_signal,
)
from antcar_mushroom.perfect_memory import PerfectMemory
from antcar_mushroom.pn_transforms import PN_TRANSFORMS

__all__ = [
    "DEFAULT_SPARSITY",
    "KCLayer",
    "LABEL_MBONS",
    "LEARNING_RULES",
    "Label",
    "LearningRule",
    "LostSearch",
    "MBConfig",
    "MBON_NAMES",
    "MushroomBody",
    "OneShotDepression",
    "PN_TRANSFORMS",
    "PerfectMemory",
    "Sparsity",
    "OutputStage",
    "Steering",
    "SteeringConfig",
    "Throttle",
    "ThrottleConfig",
    "VisualMemory",
    "side_balance",
    "steering_signal",
    "top_k_indices",
]
