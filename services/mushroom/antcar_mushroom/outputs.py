"""From MBON unfamiliarity to motor commands: steering (the SIP stage) and throttle.

Sign convention (REP-103): positive steering turns LEFT (counter-clockwise). A view learned
while the nest was on the robot's left is LEFT-labelled, so when the left MBONs find the current
view more familiar than the right ones (lower unfamiliarity), the nest is probably on the left
and the robot should turn left.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from antcar_mushroom.labels import LABEL_MBONS, MBON_NAMES, Label

NEST_MBON = MBON_NAMES.index("nest")
SIDE_MBONS = tuple(sorted(LABEL_MBONS[Label.LEFT] + LABEL_MBONS[Label.RIGHT]))


def steering_signal(unfamiliarity: np.ndarray) -> np.ndarray:
    """Raw steering in [-2, 2] for unfamiliarity arrays (..., 5) in `MBON_NAMES` order:
    (U_right_1 + U_right_2) - (U_left_1 + U_left_2). Positive = turn left."""
    u = np.asarray(unfamiliarity, dtype=np.float32)
    if u.shape[-1:] != (5,):
        raise ValueError(f"unfamiliarity must have shape (..., 5); got {u.shape}")
    return (u[..., 1] + u[..., 3]) - (u[..., 0] + u[..., 2])


def side_balance(mean_weight: np.ndarray) -> np.ndarray:
    """Per-MBON factors (5,) that undo a lopsided walk, from each MBON's mean synapse weight
    (`MushroomBody.weights.mean(axis=1)`).

    A side that learned more views has more depressed synapses, so it reads lower for any
    view, familiar or not, and the car turns towards it everywhere: a walk with 2.5 times as
    many left views as right ones circles left. An unrelated view's unfamiliarity is about the
    mean weight of the MBON's synapses, so each side MBON is scaled by its hemisphere pair's
    mean weight over its own: equal sides (and the nest MBON) get 1, and the raw signal keeps
    its scale. A pair with no intact synapse left keeps 1."""
    weight = np.asarray(mean_weight, dtype=np.float64)
    if weight.shape != (5,) or not np.all(np.isfinite(weight)) or np.any(weight < 0):
        raise ValueError(f"mean weights must be 5 finite values >= 0; got {mean_weight!r}")
    factors = np.ones(5)
    for pair in ((0, 1), (2, 3)):
        w = weight[list(pair)]
        if np.all(w > 0):
            factors[list(pair)] = w.mean() / w
    return factors.astype(np.float32)


@dataclass(frozen=True)
class SteeringConfig:
    """gain: output per unit of raw signal. smoothing: EMA weight of the newest raw signal
    (1 = no smoothing). derivative_gain: weight of the per-step change of the smoothed signal
    (damps oscillation; per control step, the loop runs at a fixed rate). balance_sides: scale
    the side MBONs by `side_balance` of the memory homing starts with (the paper does not say;
    config/antcar.toml gives the evidence). search_turn, search_margin, search_smoothing,
    search_spiral_views, search_fall_share: `LostSearch`'s first turn (0: off), when it starts,
    and its spiral."""

    gain: float = 4.0  # config/antcar.toml [mushroom.steering] says why
    smoothing: float = 1.0
    derivative_gain: float = 0.0
    balance_sides: bool = False
    search_turn: float = 0.0
    search_margin: float = 0.03
    search_smoothing: float = 0.05
    search_spiral_views: float = 30.0
    search_fall_share: float = 0.0

    def __post_init__(self) -> None:
        for name in ("smoothing", "search_smoothing"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"steering.{name} must be in (0, 1]; got "
                                 f"{getattr(self, name)!r}")
        for name in ("gain", "derivative_gain"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"steering.{name} must be finite; got {getattr(self, name)!r}")
        if not -1.0 <= self.search_turn <= 1.0:
            raise ValueError(f"steering.search_turn must be in [-1, 1]; got "
                             f"{self.search_turn!r}")
        if not (math.isfinite(self.search_spiral_views) and self.search_spiral_views > 0):
            raise ValueError(f"steering.search_spiral_views must be positive; got "
                             f"{self.search_spiral_views!r}")
        if not 0.0 <= self.search_margin < 1.0:
            raise ValueError(f"steering.search_margin must be in [0, 1); got "
                             f"{self.search_margin!r}")
        if not 0.0 <= self.search_fall_share <= 1.0:
            raise ValueError(f"steering.search_fall_share must be in [0, 1]; got "
                             f"{self.search_fall_share!r}")


class LostSearch:
    """A search loop for a car that has driven out of what it knows (the paper has none; our
    choice, after the development runs' cars that drove straight out of the walks' area).

    The side MBONs read higher where the walks never went: views 12 m from the nest are less
    familiar to them than views within 4 m for 90-97 % of pairs in the development worlds
    (`antcar diagnose-steering`), while out there the left and right MBONs read alike and the
    steering signal says little. So while the side MBONs' smoothed mean unfamiliarity is more
    than `margin` above the lowest it has been since homing started (the most familiar place
    this run has seen: no position and no calibration needed), the steering is replaced by a
    turn that starts at `turn` and falls as turn / sqrt(1 + n / spiral_views), n the views since
    the car got lost: at a steady speed an outward spiral with about evenly spaced loops
    (radius about proportional to 1 / turn, so its square grows linearly with the path), which
    sweeps back over the familiar ground round where the car got lost. There the memory steers
    again.

    `fall_share` lets a car that has found familiar ground stray a little before it counts as
    lost: the reading may rise above the lowest by the margin plus that share of how far it
    fell from the first view's (0: the lowest alone is the reference; 1: lost only when worse
    than where homing started). A car that reached the nest reads lowest there, and with the
    margin alone it counted as lost 3-5 m out, where the memory still steers it back: on the
    development seeds the spiral took 22 % of Experiment 2's and 47 % of Experiment 3's search
    phases, at 5.3 and 4.9 m from the nest against 2.2 and 2.9 m for the rest of them. A car
    released already lost has fallen by nothing, so for it nothing changes. Tried there at 0.5:
    the spiral's share halved, but the cars strayed farther without it (Experiment 3 reached 37
    of 56 against 46, search 4.21 against 3.85 m), so the default is 0 (docs/closed_loop.md)."""

    def __init__(self, turn: float, margin: float, smoothing: float, spiral_views: float,
                 fall_share: float = 0.0):
        self.turn, self.margin, self.smoothing = turn, margin, smoothing
        self.spiral_views, self.fall_share = spiral_views, fall_share
        self.reset()

    def reset(self) -> None:
        self._level: float | None = None
        self._first = math.nan
        self._lowest = math.inf
        self.views_lost = 0

    def lost(self, unfamiliarity: np.ndarray) -> bool:
        """Whether the car is lost, after one more view's unfamiliarities (5, `MBON_NAMES`)."""
        side = float(np.mean(unfamiliarity[:NEST_MBON]))  # SIDE_MBONS, as a view: they come first
        w = self.smoothing
        if self._level is None:
            self._level = self._first = side
        else:
            self._level = w * side + (1.0 - w) * self._level
        self._lowest = min(self._lowest, self._level)
        fallen = self._first - self._lowest
        return self._level > self._lowest + self.margin + self.fall_share * fallen

    def __call__(self, unfamiliarity: np.ndarray) -> float | None:
        """The search's steering for this view, or None when the car is not lost."""
        if not self.lost(unfamiliarity):
            self.views_lost = 0
            return None
        self.views_lost += 1
        return self.turn / math.sqrt(1.0 + (self.views_lost - 1) / self.spiral_views)


class Steering:
    """Steering command in [-1, 1] from successive unfamiliarity vectors (see SteeringConfig)."""

    def __init__(self, gain: float = SteeringConfig.gain,
                 smoothing: float = SteeringConfig.smoothing,
                 derivative_gain: float = SteeringConfig.derivative_gain,
                 balance_sides: bool = SteeringConfig.balance_sides,
                 search_turn: float = SteeringConfig.search_turn,
                 search_margin: float = SteeringConfig.search_margin,
                 search_smoothing: float = SteeringConfig.search_smoothing,
                 search_spiral_views: float = SteeringConfig.search_spiral_views,
                 search_fall_share: float = SteeringConfig.search_fall_share):
        self.config = SteeringConfig(gain, smoothing, derivative_gain, balance_sides,
                                     search_turn, search_margin, search_smoothing,
                                     search_spiral_views, search_fall_share)
        self._smoothed: float | None = None
        self.factors = np.ones(5, np.float32)  # side_balance's, set by `balance`
        self._balanced = np.empty(5, np.float32)  # the scaled values, without a new array a step
        self.search = (LostSearch(search_turn, search_margin, search_smoothing,
                                  search_spiral_views, search_fall_share) if search_turn else None)

    @classmethod
    def from_config(cls, config: SteeringConfig) -> Steering:
        return cls(**asdict(config))

    def reset(self) -> None:
        """Forget the filter state (e.g. when homing restarts)."""
        self._smoothed = None
        if self.search is not None:
            self.search.reset()

    def balance(self, mean_weight: np.ndarray) -> None:
        """Scale the side MBONs for a memory with these mean synapse weights, when the config
        asks for it (`side_balance`)."""
        if self.config.balance_sides:
            self.factors = side_balance(mean_weight)

    def update(self, unfamiliarity: np.ndarray) -> float:
        if self.config.balance_sides:
            unfamiliarity = np.multiply(unfamiliarity, self.factors, out=self._balanced)
        raw = float(steering_signal(unfamiliarity))
        c = self.config
        previous = raw if self._smoothed is None else self._smoothed
        self._smoothed = c.smoothing * raw + (1.0 - c.smoothing) * previous
        command = c.gain * self._smoothed + c.derivative_gain * (self._smoothed - previous)
        searching = None if self.search is None else self.search(unfamiliarity)
        if searching is not None:
            command = searching
        return float(np.clip(command, -1.0, 1.0))


@dataclass(frozen=True)
class ThrottleConfig:
    """Throttle = min + (max - min) * s(u) with u the nest MBON's unfamiliarity and s a logistic
    of centre `midpoint` and width `width`, rescaled so that s(0) = 0 and s(1) = 1.

    Far from the nest the nest MBON finds views unfamiliar (u near 1) and the robot drives at
    about max_throttle; as nest views become familiar it slows smoothly down to min_throttle at
    u = 0. The curve is steepest at `midpoint`; a small `width` makes it close to a step. There
    is no stop rule: stopping near the nest is only the continuous slowing. Throttles are
    fractions of the forward range (drive maps them to the ESC).

    smoothing: EMA weight of the newest nest unfamiliarity (1 = none). With k = 50 active KCs
    the nest MBON reads in steps of 0.02 and one view metres out can dip as low as the views at
    the nest; a car that slows on such a dip sees the same view again and stays, so a single
    view should not decide. Averaging over the last second or so of driving (0.8 m at full
    speed) lets only a lasting drop stop the car. The average starts from u = 1 (nothing seen
    yet: drive), so a release view that happens to look like the nest does not pin the car
    where it was released either. The paper does not say how its speed was filtered; this is
    our choice. (The weight is per view, so its time constant depends on the loop's rate.)
    """

    max_throttle: float = 0.5
    min_throttle: float = 0.0
    midpoint: float = 0.3
    width: float = 0.1
    smoothing: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_throttle <= self.max_throttle <= 1.0:
            raise ValueError(
                "throttle needs 0 <= min_throttle <= max_throttle <= 1; got "
                f"min_throttle={self.min_throttle!r}, max_throttle={self.max_throttle!r}"
            )
        if not self.width > 0.0:
            raise ValueError(f"throttle.width must be positive; got {self.width!r}")
        if not math.isfinite(self.midpoint):
            raise ValueError(f"throttle.midpoint must be finite; got {self.midpoint!r}")
        if not 0.0 < self.smoothing <= 1.0:
            raise ValueError(f"throttle.smoothing must be in (0, 1]; got {self.smoothing!r}")


class Throttle:
    """Forward throttle from the nest MBON's unfamiliarity (see ThrottleConfig for the shape).
    Calling it maps one unfamiliarity through the curve; `update` first smooths the stream."""

    def __init__(
        self,
        max_throttle: float = ThrottleConfig.max_throttle,
        min_throttle: float = ThrottleConfig.min_throttle,
        midpoint: float = ThrottleConfig.midpoint,
        width: float = ThrottleConfig.width,
        smoothing: float = ThrottleConfig.smoothing,
    ):
        self.config = ThrottleConfig(max_throttle, min_throttle, midpoint, width, smoothing)
        self._at_0 = self._logistic(0.0)
        self._at_1 = self._logistic(1.0)
        self._smoothed = 1.0

    @classmethod
    def from_config(cls, config: ThrottleConfig) -> Throttle:
        return cls(**asdict(config))

    def _logistic(self, u):
        return 1.0 / (1.0 + np.exp(-(u - self.config.midpoint) / self.config.width))

    def __call__(self, nest_unfamiliarity):
        """Throttle for a nest unfamiliarity (float or array), clipped to [0, 1] first."""
        c = self.config
        u = np.clip(np.asarray(nest_unfamiliarity, dtype=np.float64), 0.0, 1.0)
        s = (self._logistic(u) - self._at_0) / (self._at_1 - self._at_0)
        throttle = c.min_throttle + (c.max_throttle - c.min_throttle) * s
        return float(throttle) if throttle.ndim == 0 else throttle

    def reset(self) -> None:
        """Forget the views seen (when homing starts): the average restarts from unfamiliar."""
        self._smoothed = 1.0

    def update(self, nest_unfamiliarity: float) -> float:
        """Throttle for the newest view: the curve at the smoothed nest unfamiliarity."""
        weight = self.config.smoothing
        self._smoothed = weight * float(nest_unfamiliarity) + (1.0 - weight) * self._smoothed
        return self(self._smoothed)


class OutputStage:
    """The motor side of the mushroom body: steering and throttle from each view's unfamiliarity
    (five values, `MBON_NAMES` order), with the state of their filters. The memory itself holds
    no output state, so one memory can be read by several output stages (or none)."""

    def __init__(self, steering: SteeringConfig, throttle: ThrottleConfig):
        self.steering = Steering.from_config(steering)
        self.throttle = Throttle.from_config(throttle)

    def __call__(self, unfamiliarity: np.ndarray) -> tuple[float, float]:
        """(steering in [-1, 1], throttle) for the newest view."""
        return (self.steering.update(unfamiliarity),
                self.throttle.update(unfamiliarity[NEST_MBON]))

    def reset(self) -> None:
        """Forget the steering and throttle filters' state (homing restarts)."""
        self.steering.reset()
        self.throttle.reset()
