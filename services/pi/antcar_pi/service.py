"""The pi service: receiver epochs in, `HomeVector` and `GnssFix` out, over the bus.

Backends:
- `sim`: the simulated receiver fed by the true `Pose` stream of the simulated
  drive. With `[sim] lockstep` it answers every `Pose(step=n)` with
  `HomeVector(step=n)`, the newest estimate as of that step (docs/topics.md);
  otherwise it publishes at the fix rate. A pose older than the last one starts a
  new simulation run: the receiver and the filter start afresh.
- `serial`: a receiver on a serial port.
- `replay`: a receiver log, at recorded timing or as fast as possible.

For `serial` and `replay`, a vector is published with every epoch, and every
`publish_period_s` while no epoch arrives, so a lost receiver is seen as an
explicit "no vector" (`valid` False, label "none"), never as silence or a stale vector.

Commands on `pi_control`: `set_nest_here` makes the current filtered position the
nest, saved to `<state_dir>/nest.json` (not for `sim`, whose nest is the world's).
The throttle actually applied (`applied_cmd`) tells the filter when the robot reverses.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import Counter

import numpy as np

from antcar.bus import Bus
from antcar.lockstep import FREE_RUNNING
from antcar.messages import Control, DriveCommand, GnssFix, HomeVector, Pose
from antcar.repeats import count_repeat
from antcar_pi.integrator import (
    FIX_LOST,
    NEST_TOO_FAR,
    TIME_REJECTS,
    HomeEstimate,
    PathIntegrator,
)
from antcar_pi.nest import NestStore
from antcar_pi.projection import GeoPoint
from antcar_pi.receiver import Epoch
from antcar_pi.settings import PiSettings
from antcar_pi.sim_receiver import SimReceiver

log = logging.getLogger("antcar_pi.service")
BACKENDS = ("sim", "hw", "replay")  # hw: the real receiver on a serial port


def home_vector_message(estimate: HomeEstimate, header, step: int = FREE_RUNNING) -> HomeVector:
    """The bus message of an estimate; values beyond the message's ranges mean no vector."""
    in_range = abs(estimate.x) < 1e6 and abs(estimate.y) < 1e6 and abs(estimate.speed) < 50
    valid = estimate.valid and in_range
    return HomeVector(
        header=header, valid=valid,
        x=float(np.clip(estimate.x, -1e6, 1e6)), y=float(np.clip(estimate.y, -1e6, 1e6)),
        heading=estimate.heading, speed=float(np.clip(estimate.speed, -50.0, 50.0)),
        heading_sigma=float(min(estimate.heading_sigma, math.pi)),
        nest_bearing=estimate.nest_bearing if valid else 0.0,
        distance=float(min(estimate.distance, 1e6)),
        label=estimate.label if valid else "none",
        fix_quality=estimate.fix_quality, step=step,
    )


def gnss_fix_message(epoch: Epoch, settings: PiSettings, header) -> GnssFix:
    """The receiver's fix as a NavSatFix-like message (absolute accuracy, ENU m²)."""
    status = {0: GnssFix.STATUS_NO_FIX, 1: GnssFix.STATUS_FIX, 2: GnssFix.STATUS_SBAS}.get(
        epoch.quality, GnssFix.STATUS_GBAS)
    sigma_e = settings.receiver_sigma(epoch.quality, epoch.sigma_east, epoch.hdop)
    sigma_n = settings.receiver_sigma(epoch.quality, epoch.sigma_north, epoch.hdop)
    sigma_up = 2.0 * max(sigma_e, sigma_n)  # vertical error is typically twice the horizontal
    covariance = np.diag([sigma_e**2, sigma_n**2, sigma_up**2]).ravel()
    return GnssFix(
        header=header, latitude=epoch.latitude, longitude=epoch.longitude,
        altitude=float(np.clip(epoch.altitude or 0.0, -1000.0, 100000.0)), status=status,
        quality=epoch.quality, satellites=min(epoch.satellites, 255),
        position_covariance=covariance,
        covariance_type=2 if epoch.accuracy_source else 1,
        receiver_time_s=epoch.utc_unix_s or epoch.receiver_time_s,
    )


class PiService:
    """A Part (start/run/shutdown/status) around one `PathIntegrator`."""

    def __init__(self, settings: PiSettings, backend: str, open_receiver=None,
                 sim: SimReceiver | None = None, sim_nest: GeoPoint | None = None,
                 lockstep: bool = False):
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}: use {', '.join(BACKENDS)}")
        self.settings, self.backend = settings, backend
        self.open_receiver = open_receiver  # (stop event) -> receiver with epochs()/status()
        self.sim, self.lockstep = sim, lockstep
        self.store = None if backend == "sim" else NestStore(settings.state_path() / "nest.json")
        nest, self.nest_source = self._initial_nest(sim_nest)
        self.integrator = PathIntegrator(settings, nest)
        self.lock = threading.Lock()
        self.reversing = False
        self.receiver = None
        self.bus: Bus | None = None
        self.last_pose_t: float | None = None  # sim time of the newest Pose
        self.last_xy: tuple[float, float] | None = None
        self.published = 0
        self.control_rejected = 0
        self._vector_state = ""  # HomeEstimate.state of the newest vector published
        self.vector_changes: Counter[str] = Counter()  # times each state began
        self._epoch_clock: tuple[float, float] | None = None  # (receiver t, monotonic)
        self._stop = threading.Event()

    def _initial_nest(self, sim_nest: GeoPoint | None) -> tuple[GeoPoint | None, str]:
        if self.backend == "sim":
            return sim_nest, "sim world [sim] nest_x/nest_y"
        saved = self.store.load()
        if saved is not None:
            return saved, f"saved ({self.store.path})"
        configured = self.settings.nest_from_config()
        if configured is not None:
            return GeoPoint(*configured), "config [pi] nest_lat/nest_lon"
        return None, "none yet (send set_nest_here)"

    # --- Part ---------------------------------------------------------------------
    def start(self, bus: Bus) -> None:
        self.bus = bus
        self.pub_vector = bus.publisher("home_vector", lossless=self.lockstep)
        self.pub_fix = bus.publisher("fix")
        bus.subscribe("pi_control", Control, self.on_control)
        bus.subscribe("applied_cmd", DriveCommand, self.on_applied)
        if self.backend == "sim":
            bus.subscribe("pose", Pose, self.on_pose)
        log.info("pi: backend %s, nest %s", self.backend, self.nest_source)

    def run(self, stop: threading.Event) -> None:
        self._stop = stop
        if self.backend == "sim":
            stop.wait()
            return
        epochs: queue.Queue[Epoch] = queue.Queue(maxsize=64)
        reader = threading.Thread(target=self._read, args=(stop, epochs), daemon=True)
        reader.start()
        last_publish = 0.0
        while not stop.is_set():
            try:
                epoch = epochs.get(timeout=self.settings.publish_period_s)
            except queue.Empty:
                epoch = None
            with self.lock:
                if epoch is not None and self._take(epoch) not in TIME_REJECTS:
                    self._epoch_clock = (epoch.receiver_time_s, time.monotonic())
                due = time.monotonic() - last_publish >= self.settings.publish_period_s
                if epoch is not None or due:
                    self._publish_vector(self._receiver_now())
                    last_publish = time.monotonic()
        reader.join(timeout=2.0)

    def shutdown(self) -> None:
        self._stop.set()

    def status(self) -> dict:
        with self.lock:
            estimate = self.integrator.home_vector(self._receiver_now())
            nest = self.integrator.nest
            return {
                "backend": self.backend,
                "receiver": self.receiver.status() if self.receiver else (
                    {"source": "sim", "epochs": self.sim.epochs_out} if self.sim else None),
                "filter": dict(self.integrator.counters),
                "fix_quality": self.integrator.fix_quality,
                "heading_sigma_deg": round(math.degrees(estimate.heading_sigma), 2),
                "vector": {"valid": estimate.valid, "reason": estimate.reason,
                           "label": estimate.label},
                "vector_changes": dict(self.vector_changes),
                "nest": None if nest is None else {"latitude": nest.latitude,
                                                   "longitude": nest.longitude,
                                                   "source": self.nest_source},
                "reversing": self.reversing,
                "published": self.published,
                "control_rejected": self.control_rejected,
            }

    # --- bus callbacks ----------------------------------------------------------------
    def on_control(self, msg: Control) -> None:
        if msg.action != "set_nest_here":
            log.debug("pi: ignoring control %s", msg.action)
            return
        with self.lock:
            try:
                nest = self.integrator.set_nest_here()
            except ValueError as exc:
                self.control_rejected += 1
                log.warning("pi: set_nest_here refused: %s", exc)
                return
            self.nest_source = "set_nest_here"
            if self.store is not None:
                self.store.save(nest, "set_nest_here")
        log.info("pi: nest set here: %.8f, %.8f", nest.latitude, nest.longitude)

    def on_applied(self, msg: DriveCommand) -> None:
        self.reversing = msg.throttle < self.settings.reverse_throttle

    def on_pose(self, pose: Pose) -> None:
        t = pose.header.stamp_ns * 1e-9
        with self.lock:
            if self.last_pose_t is not None and t < self.last_pose_t:
                self._restart_filter(f"sim time went back ({self.last_pose_t:.3f} -> {t:.3f} s)")
            elif self.last_xy is not None and math.dist(self.last_xy, (pose.x, pose.y)) > (
                    self.settings.sim_teleport_m):
                # A placement (set_pose) is a teleport no receiver could follow: the filter
                # would read it as a multi-metre jump and label views with a wrong heading.
                self._restart_filter(f"robot placed at ({pose.x:.2f}, {pose.y:.2f})")
            self.last_pose_t = t
            self.last_xy = (pose.x, pose.y)
            epochs = self.sim.fixes(t, pose.x, pose.y)
            for epoch in epochs:
                self._take(epoch, stamp_ns=pose.header.stamp_ns)
            if self.lockstep:
                self._publish_vector(t, step=pose.step, stamp_ns=pose.header.stamp_ns)
            elif epochs:
                self._publish_vector(t, stamp_ns=pose.header.stamp_ns)

    # --- internals ----------------------------------------------------------------------
    def _restart_filter(self, reason: str) -> None:
        """Forget the track (sim only); the vector is invalid until new fixes give a heading."""
        log.info("pi: %s: filter restarted", reason)
        self.sim.reset()
        self.integrator = PathIntegrator(self.settings, self.integrator.nest)

    def _take(self, epoch: Epoch, stamp_ns: int | None = None) -> str:
        """One epoch into the filter, its fix published; what the filter did with it."""
        outcome = self.integrator.update(epoch, self.reversing)
        if outcome not in TIME_REJECTS and epoch.has_position:
            self.pub_fix.put(gnss_fix_message(epoch, self.settings,
                                              self.bus.header("fix", stamp_ns=stamp_ns)))
        return outcome

    def _publish_vector(self, now: float | None, step: int = FREE_RUNNING,
                        stamp_ns: int | None = None) -> None:
        estimate = self.integrator.home_vector(now)
        header = self.bus.header("home_vector", frame_id="nest_enu", stamp_ns=stamp_ns)
        self.pub_vector.put(home_vector_message(estimate, header, step))
        self.published += 1
        self._log_vector_change(estimate)

    def _log_vector_change(self, estimate: HomeEstimate) -> None:
        """A line when the vector turns valid or stops being so, naming why: without it a
        robot with a mistyped nest or a lost fix learns no labels and its log says nothing.
        A state that keeps coming back (fixes that come and go) is logged as repeats are."""
        state = estimate.state
        if state == self._vector_state:
            return
        self._vector_state = state
        note = count_repeat(self.vector_changes, state)
        if note is None:
            return
        if estimate.valid:
            log.info("pi: home vector valid (%.1f m from the nest)%s", estimate.distance, note)
        elif estimate.reason.startswith((FIX_LOST, NEST_TOO_FAR)):
            log.warning("pi: no home vector: %s%s", estimate.reason, note)
        else:
            log.info("pi: no home vector: %s%s", estimate.reason, note)

    def _receiver_now(self) -> float | None:
        """Receiver time now: the last epoch's time advanced by the local clock."""
        if self.backend == "sim":
            return self.last_pose_t
        if self._epoch_clock is None:
            return None
        receiver_t, wall = self._epoch_clock
        return receiver_t + (time.monotonic() - wall)

    def _read(self, stop: threading.Event, epochs: queue.Queue) -> None:
        """The reader thread: epochs into the queue; a lost serial port is reopened."""
        while not stop.is_set():
            try:
                self.receiver = self.open_receiver(stop)
                for epoch in self.receiver.epochs():
                    while not stop.is_set():
                        try:
                            epochs.put(epoch, timeout=0.5)
                            break
                        except queue.Full:
                            continue
            except Exception as exc:  # a receiver failure must not end the service
                log.error("pi: receiver failed: %s", exc)
            if self.backend == "replay":
                log.info("pi: end of the replayed log")
                return
            stop.wait(1.0)
