"""The `[pi]` configuration table, checked once when the service starts.

Every key has a default here, so an empty `[pi]` table runs. Each key carries its allowed
range (`antcar.config.setting`); an unknown key, a wrong type or an out-of-range value raises
`ConfigError` naming `pi.key` and the value (`antcar.config.read_settings`), so the service
refuses to start instead of filtering with a nonsense parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from antcar.config import ConfigError, read_settings, setting
from antcar.paths import repo_root

PROJECTIONS = ("aeqd", "lambert93")
MOTION_MODELS = ("cv", "ct")


@dataclass(frozen=True)
class PiSettings:
    # --- frame -------------------------------------------------------------
    # aeqd: azimuthal equidistant centred on the nest; lambert93
    projection: str = setting("aeqd", choices=PROJECTIONS)
    # nest from config; a nest set by command (state file) wins
    nest_lat: float | None = setting(None, lo=-90, hi=90)
    nest_lon: float | None = setting(None, lo=-180, hi=180)
    nest_radius: float = setting(0.3, above=0)  # m: the label is "nest" closer than this
    # m: a nest farther than this is a mistyped LAT,LON: no vector (antcar_pi.integrator)
    nest_max_distance_m: float = setting(100_000.0, above=0)
    state_dir: str = "state/pi"  # where the nest set by command is persisted (repo-relative)
    # --- receiver accuracy -------------------------------------------------
    # Absolute 1σ per axis (m) per unit HDOP, used when the receiver gives no accuracy
    # (no GST, no NAV-PVT): sigma = HDOP * uere for the fix quality.
    uere_autonomous: float = setting(2.5, above=0)
    uere_dgps: float = setting(1.0, above=0)
    uere_rtk_float: float = setting(0.3, above=0)
    uere_rtk_fixed: float = setting(0.02, above=0)
    # The filter's measurement noise is the part of that error that changes from one
    # fix to the next. Without RTK it is a small part: the error is mostly a bias that
    # drifts over minutes (the static ZED-F9P logs scatter 1-3 cm from fix to fix
    # while GST says 2.4-3.5 m). Taken whole, the filter would lag on every turn.
    white_fraction_autonomous: float = setting(0.1, above=0)
    white_fraction_dgps: float = setting(0.1, above=0)
    white_fraction_rtk_float: float = setting(0.5, above=0)
    white_fraction_rtk_fixed: float = setting(1.0, above=0)
    # m: floor on the measurement noise (a receiver may say 0 mm)
    min_sigma: float = setting(0.005, above=0)
    # a GST may come after its GGA: reuse one this recent
    accuracy_max_age_s: float = setting(2.0, above=0)
    # --- filter ------------------------------------------------------------
    # cv: constant velocity; ct: plus a constant-turn heading filter
    motion_model: str = setting("ct", choices=MOTION_MODELS)
    # m/s²: white-noise acceleration of the constant-velocity model, at standstill
    accel_sigma: float = setting(1.0, above=0)
    # 1/s: and this much more per m/s of the receiver's measured speed (a fast car brakes
    # and turns harder; without it a car at 1 Hz is gated on every turn and restarts)
    accel_sigma_per_speed: float = setting(0.1, lo=0)
    # The receiver's own velocity (NAV-PVT velocity and sAcc, RMC/VTG speed and course) is
    # measured by Doppler, far better than differenced positions: fuse it.
    fuse_receiver_velocity: bool = True
    # m/s per axis: its 1σ when the receiver does not say (NMEA has no sAcc)
    receiver_speed_sigma: float = setting(0.3, above=0)
    # m/s: floor on that σ
    min_speed_sigma: float = setting(0.05, above=0)
    # s: a velocity this much older than its position (RMC/VTG after GGA) is still fused, its
    # σ grown by the process noise over that age; an older one is not
    max_motion_age_s: float = setting(1.5, lo=0)
    # m/s: and only this fast
    stale_motion_min_speed: float = setting(3.0, lo=0)
    # m/s²: white-noise acceleration along the path (turn filter)
    turn_accel_sigma: float = setting(0.3, above=0)
    # rad/s²: white-noise yaw acceleration of the turn filter
    yaw_accel_sigma: float = setting(0.3, above=0)
    # rad/s: turn-rate uncertainty when it starts
    initial_turn_rate_sigma: float = setting(1.0, above=0)
    # m/s: velocity uncertainty at (re)initialisation
    initial_speed_sigma: float = setting(2.0, above=0)
    # Mahalanobis² gate on the 2-D innovation (99.9 % for 2 dof)
    gate_chi2: float = setting(13.8, above=0)
    # that many outliers in a row: the filter restarts at the fix
    max_gated_in_row: int = setting(3, above=0)
    # no accepted fix for this long: explicit "no vector"
    fix_timeout_s: float = setting(1.5, above=0)
    # no accepted fix for this long: the filter starts afresh
    restart_gap_s: float = setting(5.0, above=0)
    # m/s: below it the heading is held (noise at standstill)
    speed_threshold: float = setting(0.3, lo=0)
    # a heading less certain than this is not taken
    max_heading_sigma_deg: float = setting(45.0, above=0)
    # see Tracker: flag and motion disagree this long
    direction_conflict_updates: int = setting(3, above=0)
    reverse_throttle: float = -0.05  # applied throttle below this means reversing
    # --- serial receiver -----------------------------------------------------
    serial_port: str = "/dev/ttyACM0"
    baudrate: int = setting(115200, above=0)
    # --- simulated receiver --------------------------------------------------
    # the world frame's (0, 0) on Earth (Marseille)
    sim_origin_lat: float = setting(43.2333, lo=-90, hi=90)
    sim_origin_lon: float = setting(5.4369, lo=-180, hi=180)
    sim_sigma: float = setting(0.014, above=0)  # m per axis: RTK fixed
    sim_rate_hz: float = setting(2.0, above=0)
    # GGA quality the simulated receiver reports (4 = RTK fixed)
    sim_quality: int = setting(4, lo=0, hi=9)
    sim_satellites: int = 20
    # Sim only: a true-pose step longer than this is a placement, and restarts the filter.
    sim_teleport_m: float = setting(0.5, above=0)
    # serial/replay: how often "no vector" is repeated when lost
    publish_period_s: float = setting(0.5, above=0)

    @property
    def max_heading_sigma(self) -> float:
        return math.radians(self.max_heading_sigma_deg)

    def state_path(self) -> Path:
        path = Path(self.state_dir).expanduser()
        return path if path.is_absolute() else repo_root() / path

    def receiver_sigma(self, quality: int, receiver_sigma: float | None,
                       hdop: float | None) -> float:
        """The absolute per-axis 1σ (m) of a fix: the receiver's own (GST, NAV-PVT hAcc),
        else HDOP × UERE of the fix quality (an HDOP of 10 when the receiver gave none)."""
        if receiver_sigma is not None:
            return receiver_sigma
        return (hdop or 10.0) * getattr(self, f"uere_{_quality_name(quality)}")

    def measurement_sigma(self, quality: int, receiver_sigma: float | None,
                          hdop: float | None) -> float:
        """The filter's per-axis measurement noise (m): the fix-to-fix part of the error."""
        white = getattr(self, f"white_fraction_{_quality_name(quality)}")
        return max(self.min_sigma, self.receiver_sigma(quality, receiver_sigma, hdop) * white)

    def nest_from_config(self) -> tuple[float, float] | None:
        if self.nest_lat is None and self.nest_lon is None:
            return None
        return (self.nest_lat, self.nest_lon)

    def __post_init__(self) -> None:
        if (self.nest_lat is None) != (self.nest_lon is None):
            raise ConfigError("pi.nest_lat and nest_lon: give both or neither")

    @classmethod
    def from_config(cls, config: dict) -> PiSettings:
        return read_settings(cls, config, "pi")


def _quality_name(quality: int) -> str:
    return {2: "dgps", 4: "rtk_fixed", 5: "rtk_float"}.get(quality, "autonomous")

