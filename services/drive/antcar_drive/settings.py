"""The `[drive]` and `[teleop]` config tables, read into typed settings.

    [drive]           backend, watchdog, teleop priority, speed cap, hardware loop rate
    [drive.sim]       the kinematic bicycle model and the starting pose
    [drive.hw]        the PCA9685 (bus, address, oscillator, channels) and the ESC/servo
                      calibration in microseconds (written by `antcar drive calibrate`)
    [teleop]          scripted learning walks
    [teleop.gamepad]  the evdev gamepad mapping (see docs/robot.md)

Each setting is a dataclass field made with `antcar.config.setting()`, which carries its
allowed range; `antcar.config.read_settings()` builds the dataclass from a TOML table, and an
unknown key (a typo), a wrong type or a value out of range raises `ConfigError` naming
`table.key`, the value and the file. The shared `[sim]` table (clock, nest) is
`antcar.sim_settings`.
`config/antcar.toml` documents every key; a missing key takes the default here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from antcar.config import ConfigError, read_settings, setting
from antcar_drive.bicycle import BicycleParams

BACKENDS = ("sim", "hw")


@dataclass(frozen=True)
class DriveSettings:
    """Safety and arbitration, the same for both backends.

    watchdog_s: neutral when no fresh command arrived for this long. The default 0.45 s keeps
        the issue's "neutral within 0.5 s of the last command" with 50 ms left for transport,
        loop wake-up and the I2C write.
    teleop_timeout_s: teleop commands take priority over autonomous ones while the newest
        teleop command is younger than this.
    speed_cap: the largest |throttle| ever applied (normalised, 0..1).
    hw_rate_hz: control loop rate of the hardware backend (the sim runs at 1 / [sim] dt).
    lockstep_republish_s: in lockstep, how often the current Pose is re-published while the
        drive waits for the step's command.
    max_command_age_s: a realtime command that arrives later than this (beyond the link's
        best recent delivery, antcar_drive.lateness) is refused and counted `stale`; a link
        that stalls inside zenoh's lease delivers what it held at once, and none of it may
        move the car. It must be under both timeouts: a command that arrived on time is
        timed from when it was sent, so it is never applied once older than its timeout.
    clock_window_s: how long the smallest arrival - stamp of a source is kept as its clock
        reference; after the sender's clock steps back (or the sender moves to another
        machine) its commands are refused as late for at most this long.
    """

    backend: str = setting("sim", choices=BACKENDS)
    watchdog_s: float = setting(0.45, lo=0.05, hi=5.0)
    teleop_timeout_s: float = setting(0.45, lo=0.05, hi=5.0)
    speed_cap: float = setting(1.0, lo=0.0, hi=1.0)
    hw_rate_hz: float = setting(50.0, lo=1.0, hi=200.0)
    lockstep_republish_s: float = setting(0.5, lo=0.05, hi=10.0)
    max_command_age_s: float = setting(0.25, lo=0.01, hi=5.0)
    clock_window_s: float = setting(5.0, lo=0.5, hi=600.0)

    def __post_init__(self) -> None:
        timeout = min(self.watchdog_s, self.teleop_timeout_s)
        if self.max_command_age_s >= timeout:
            raise ConfigError(f"drive.max_command_age_s={self.max_command_age_s} must be under "
                              f"drive.watchdog_s and drive.teleop_timeout_s ({timeout})")


@dataclass(frozen=True)
class SimSettings:
    """The kinematic bicycle model of the simulated car and where it starts.

    speed_time_constant_s: first-order lag of the speed behind the throttle (0: the speed
        follows the throttle at once).
    start_x, start_y: unset means the nest ([sim] nest_x, nest_y).
    """

    wheelbase_m: float = setting(0.25, lo=0.05, hi=5.0)
    max_steer_deg: float = setting(25.0, lo=1.0, hi=60.0)
    top_speed_mps: float = setting(0.8, lo=0.01, hi=20.0)
    speed_time_constant_s: float = setting(0.0, lo=0.0, hi=10.0)
    start_x: float | None = setting(None)
    start_y: float | None = setting(None)
    start_yaw: float = setting(0.0, lo=-math.pi, hi=math.pi)

    def bicycle_params(self) -> BicycleParams:
        return BicycleParams(self.wheelbase_m, math.radians(self.max_steer_deg),
                             self.top_speed_mps, self.speed_time_constant_s)


@dataclass(frozen=True)
class HwSettings:
    """The PCA9685 board and the calibrated pulses (microseconds) of the servo and the ESC.

    Steering pulses: `steering_left_us` at full left (+1), `steering_center_us` straight
    ahead, `steering_right_us` at full right (-1); `steering_trim_us` is added to every
    steering pulse. Throttle pulses: `throttle_forward_us` at full forward (+1),
    `throttle_neutral_us` stopped, `throttle_reverse_us` at full reverse (-1). Left may be
    below right (a servo mounted the other way): only the centre must lie between them.
    `throttle_rate_per_s` is the largest rise of |throttle| per second (slowing is immediate).
    """

    i2c_bus: int = setting(1, lo=0, hi=255)
    address: int = setting(0x40, lo=0x03, hi=0x77)
    oscillator_hz: float = setting(25_000_000.0, lo=20e6, hi=30e6)
    frequency_hz: float = setting(50.0, lo=40.0, hi=200.0)
    throttle_channel: int = setting(0, lo=0, hi=15)
    steering_channel: int = setting(1, lo=0, hi=15)
    steering_left_us: float = setting(2000.0, lo=500.0, hi=2500.0)
    steering_center_us: float = setting(1500.0, lo=500.0, hi=2500.0)
    steering_right_us: float = setting(1000.0, lo=500.0, hi=2500.0)
    steering_trim_us: float = setting(0.0, lo=-200.0, hi=200.0)
    throttle_forward_us: float = setting(2000.0, lo=500.0, hi=2500.0)
    throttle_neutral_us: float = setting(1500.0, lo=500.0, hi=2500.0)
    throttle_reverse_us: float = setting(1000.0, lo=500.0, hi=2500.0)
    throttle_rate_per_s: float = setting(2.0, lo=0.1, hi=100.0)


@dataclass(frozen=True)
class TeleopSettings:
    """Scripted learning walks (sizes in metres, throttles normalised).

    orbit_radial_gain: how sharply an orbit turns towards its circle per metre of radial
        error (vector-field guidance, see teleop/walks.py); heading_gain: curvature (1/m)
        per radian of heading error.
    spiral_inner_radius_m, spiral_outer_radius_m: the paper-scale orbit of Experiment 2
        (`Spiral`) winds out from the inner to the outer radius and back; its length is the
        protocol's.
    random_turn_sigma: spread of the random walk's curvature changes (1/m per sqrt(s));
        random_turn_decay: how fast its curvature relaxes back to straight (1/s).
    spin_start: where the nest spin (a full-lock circle) starts: "nest", at the nest, so the
        circle passes through it and its views lie 0 to 2 turning radii from it; "beside", one
        turning radius beside the nest facing along the circle round it, so the circle is
        centred on the nest. The simulated protocols place the car; on the robot, place it so.
    step_timeout_s: a lockstep walk fails if the step's Pose/MBState does not arrive in time.
    gamepad_rate_hz: how often the gamepad sends drive commands while the deadman is held.
    """

    orbit_radius_m: float = setting(2.0, lo=0.2, hi=100.0)
    orbit_throttle: float = setting(0.5, lo=0.0, hi=1.0)
    orbit_radial_gain: float = setting(1.5, lo=0.0, hi=20.0)
    heading_gain: float = setting(2.0, lo=0.0, hi=50.0)
    spiral_inner_radius_m: float = setting(1.0, lo=0.2, hi=100.0)
    spiral_outer_radius_m: float = setting(6.5, lo=0.2, hi=100.0)
    random_radius_m: float = setting(3.0, lo=0.5, hi=100.0)
    random_throttle: float = setting(0.5, lo=0.0, hi=1.0)
    random_turn_sigma: float = setting(1.0, lo=0.0, hi=20.0)
    random_turn_decay: float = setting(0.5, lo=0.0, hi=20.0)
    spin_throttle: float = setting(0.3, lo=0.0, hi=1.0)
    spin_direction: str = setting("ccw", choices=("ccw", "cw"))
    spin_turns: float = setting(1.0, lo=0.1, hi=10.0)
    spin_start: str = setting("nest", choices=("nest", "beside"))
    step_timeout_s: float = setting(10.0, lo=0.1, hi=600.0)
    gamepad_rate_hz: float = setting(20.0, lo=1.0, hi=200.0)


@dataclass(frozen=True)
class GamepadSettings:
    """Which gamepad input does what; codes are evdev names (`python -m evdev.evtest` shows
    them). Buttons are `BTN_*` names; an action may also be an axis position `ABS_*:value`
    (the d-pad is an axis: `ABS_HAT0X:-1` is left). Defaults: an Xbox-layout pad (xpad driver;
    8BitDo pads in X-input mode report the same codes)."""

    device: str = setting("")  # /dev/input/eventN; "" = the first device with sticks and BTN_SOUTH
    steering_axis: str = setting("ABS_X")  # left stick, horizontal
    throttle_axis: str = setting("ABS_RY")  # right stick, vertical
    invert_steering: bool = setting(True)  # stick right reports positive, steering right is -1
    invert_throttle: bool = setting(True)  # stick up reports negative
    deadzone: float = setting(0.08, lo=0.0, hi=0.5)
    max_throttle: float = setting(0.6, lo=0.0, hi=1.0)
    deadman: str = setting("BTN_TL")  # LB, held while driving
    learn_toggle: str = setting("BTN_SOUTH")  # A: start / stop learning
    home: str = setting("BTN_NORTH")  # Y: switch to homing
    learn_nest_toggle: str = setting("BTN_WEST")  # X: start / stop learning nest views (spin)
    nest_here: str = setting("BTN_TR")  # RB: the current position becomes the nest
    label_left: str = setting("ABS_HAT0X:-1")  # d-pad left: walk label "left"
    label_right: str = setting("ABS_HAT0X:1")  # d-pad right: walk label "right"
    label_pi: str = setting("ABS_HAT0Y:1")  # d-pad down: labels from path integration
    estop: str = setting("BTN_EAST")  # B: e-stop (latched)
    estop_release: str = setting("BTN_START")  # Start (menu): release the e-stop


def drive_settings(config: dict) -> tuple[DriveSettings, SimSettings, HwSettings]:
    """The `[drive]`, `[drive.sim]` and `[drive.hw]` tables of a loaded config."""
    return (
        read_settings(DriveSettings, config, "drive", skip=("sim", "hw")),
        read_settings(SimSettings, config, "drive.sim"),
        read_settings(HwSettings, config, "drive.hw"),
    )


def teleop_settings(config: dict) -> tuple[TeleopSettings, GamepadSettings]:
    """The `[teleop]` and `[teleop.gamepad]` tables of a loaded config."""
    return (
        read_settings(TeleopSettings, config, "teleop", skip=("gamepad",)),
        read_settings(GamepadSettings, config, "teleop.gamepad"),
    )
