"""Which command moves the car: teleop priority, the watchdog, the latched e-stop, a speed cap.

Commands are timed on this process's monotonic clock, by the `now` given with each: the
core gives the arrival less the command's lateness (antcar_drive.lateness), never the header
stamp itself, since the publishers' clocks may differ from the drive's.

Realtime (`decide(now)`):
- teleop wins while its newest command is younger than `teleop_timeout_s`;
- else autonomous, while its newest command is younger than `watchdog_s`;
- else neutral (the watchdog);
- the e-stop overrides everything until released. Release forgets every stored command,
  so only a command sent after the release can move the car again.

Lockstep (`decide_step(n, ...)`): a command counts only if its step is `n`; teleop wins if
both sources answered the step. The speed cap clips |throttle| in both modes.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from antcar.lockstep import ByStep
from antcar.messages import DriveCommand

SOURCES = ("teleop", "autonomous")
STEPS_KEPT = 64  # lockstep answers kept per source, newest first in, oldest out


@dataclass(frozen=True)
class Decision:
    steering: float
    throttle: float
    source: str  # the command's source; "" when neutral
    reason: str  # teleop | autonomous | watchdog | estop | contact

    @property
    def is_neutral(self) -> bool:
        return self.source == ""


WATCHDOG = Decision(0.0, 0.0, "", "watchdog")
ESTOP = Decision(0.0, 0.0, "", "estop")
CONTACT = Decision(0.0, 0.0, "", "contact")  # the simulated car ran into its world


@dataclass(frozen=True)
class _Received:
    command: DriveCommand
    at: float


class CommandArbiter:
    def __init__(self, watchdog_s: float, teleop_timeout_s: float, speed_cap: float):
        self.watchdog_s = watchdog_s
        self.teleop_timeout_s = teleop_timeout_s
        self.speed_cap = speed_cap
        self._latest: dict[str, _Received] = {}
        # By step, so that an answer to another step (late, or garbage from the future) never
        # hides the current step's.
        self._steps = {source: ByStep[DriveCommand](STEPS_KEPT) for source in SOURCES}
        self._estop = False
        self._lock = threading.Lock()

    # --- inputs (called from the bus's callback threads) ----------------------
    def offer(self, command: DriveCommand, now: float) -> None:
        """Store a validated command; `command.source` must be one of SOURCES."""
        with self._lock:
            self._latest[command.source] = _Received(command, now)
            self._steps[command.source].add(command.step, command)

    def engage_estop(self) -> None:
        with self._lock:
            self._estop = True

    def release_estop(self) -> None:
        with self._lock:
            self._estop = False
            self._latest.clear()
            for answers in self._steps.values():
                answers.clear()

    @property
    def estopped(self) -> bool:
        return self._estop

    def answered(self, source: str, step: int) -> bool:
        """Whether `source` sent a command for lockstep `step`."""
        with self._lock:
            return step in self._steps[source]

    # --- realtime ---------------------------------------------------------------
    def decide(self, now: float) -> Decision:
        with self._lock:
            if self._estop:
                return ESTOP
            for source in SOURCES:
                received = self._latest.get(source)
                if received is not None and now - received.at < self._timeout(source):
                    return self._capped(received.command)
            return WATCHDOG

    def next_expiry(self, now: float) -> float | None:
        """When the earliest fresh command goes stale: the decision may change then."""
        with self._lock:
            times = [r.at + self._timeout(source) for source, r in self._latest.items()
                     if r.at + self._timeout(source) > now]
            return min(times) if times else None

    # --- lockstep ---------------------------------------------------------------
    def decide_step(self, step: int, accept_autonomous: bool = True) -> Decision | None:
        """The decision for lockstep `step`, or None while no usable command for it arrived."""
        with self._lock:
            chosen = self._steps["teleop"].get(step)
            if chosen is None and accept_autonomous:
                chosen = self._steps["autonomous"].get(step)
            if chosen is None:
                return None
            return ESTOP if self._estop else self._capped(chosen)

    # ----------------------------------------------------------------------------
    def _timeout(self, source: str) -> float:
        return self.teleop_timeout_s if source == "teleop" else self.watchdog_s

    def _capped(self, command: DriveCommand) -> Decision:
        throttle = max(-self.speed_cap, min(self.speed_cap, command.throttle))
        return Decision(command.steering, throttle, command.source, command.source)
