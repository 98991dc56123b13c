"""One robot's account of its views: sent, answered (with the latency) or dropped.

A view is identified by its Thumbnail header stamp, which the mushroom service copies into the
DriveCommand it answers with. `answered()` may be called from the zenoh network thread: it only
sets one dict item (atomic under the GIL), so it needs no lock that the load generator's
greenlets would have to share with a foreign thread.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Settled:
    """What `RobotLedger.settle` decided since its last call."""

    latencies_ms: list[float] = field(default_factory=list)
    dropped: int = 0


class RobotLedger:
    """Views in flight and their outcome. A view unanswered `timeout_s` after it was sent is
    dropped (a late answer no longer counts: the robot has moved on)."""

    def __init__(self, timeout_s: float):
        self.timeout_ns = int(timeout_s * 1e9)
        self._pending: dict[int, int] = {}  # stamp -> sent perf_counter_ns
        self._arrived: dict[int, int] = {}  # stamp -> answer perf_counter_ns
        self.sent = 0
        self.answered_count = 0
        self.dropped = 0
        self.latencies_ms: list[float] = []

    def sending(self, stamp_ns: int, now_ns: int) -> None:
        self._pending[stamp_ns] = now_ns
        self.sent += 1

    def answered(self, stamp_ns: int, now_ns: int) -> None:
        """An answer arrived (any thread); only the first one for a stamp counts."""
        self._arrived.setdefault(stamp_ns, now_ns)

    def settle(self, now_ns: int) -> Settled:
        """Move answered views to the latencies and overdue ones to the drops."""
        settled = Settled()
        for stamp, sent_ns in list(self._pending.items()):
            arrived = self._arrived.pop(stamp, None)
            if arrived is not None and arrived - sent_ns <= self.timeout_ns:
                settled.latencies_ms.append((arrived - sent_ns) / 1e6)
            elif now_ns - sent_ns > self.timeout_ns:
                settled.dropped += 1
            else:
                continue
            del self._pending[stamp]
        # Answers to views no longer pending (late, or repeated) are forgotten, so a robot that
        # is answered twice or late does not grow this dict.
        # list() copies the keys in one step, as the network thread may add one meanwhile.
        for stamp in list(self._arrived):
            if stamp not in self._pending:
                self._arrived.pop(stamp, None)
        self.answered_count += len(settled.latencies_ms)
        self.latencies_ms += settled.latencies_ms
        self.dropped += settled.dropped
        return settled

    @property
    def in_flight(self) -> int:
        return len(self._pending)

    def to_dict(self, robot: str) -> dict:
        """The robot's record: counts judged so far (views still in flight are neither)."""
        return {"robot": robot, "sent": self.sent - self.in_flight,
                "answered": self.answered_count, "dropped": self.dropped,
                "latency_ms": latency_summary(self.latencies_ms),
                "latencies_ms": [round(v, 4) for v in self.latencies_ms]}


def latency_summary(latencies_ms: list[float]) -> dict:
    """p50, p99 and max in ms (None without samples)."""
    if not latencies_ms:
        return {"p50": None, "p99": None, "max": None}
    values = np.asarray(latencies_ms, dtype=float)
    return {"p50": round(float(np.percentile(values, 50)), 3),
            "p99": round(float(np.percentile(values, 99)), 3),
            "max": round(float(values.max()), 3)}


# The mushroom service's time marks of a thumbnail (antcar_mushroom.hops), as hop names.
HOPS = {"to_service": ("stamp", "arrived"), "queued": ("arrived", "taken"),
        "decode": ("taken", "decoded"), "step": ("decoded", "stepped"),
        "publish": ("stepped", "published")}


def hop_medians(hops: dict | None) -> dict | None:
    """Median ms of each hop inside the service, from its status's `hops` (None without)."""
    if not hops or not hops.get("rows"):
        return None
    rows = np.asarray(hops["rows"], dtype=np.int64)
    rows = rows[(rows > 0).all(axis=1)]  # rejected thumbnails have no publish marks
    if not len(rows):
        return None
    column = {name: i for i, name in enumerate(hops["marks"])}
    return {hop: round(float(np.median(rows[:, column[b]] - rows[:, column[a]])) / 1e6, 4)
            for hop, (a, b) in HOPS.items()}
