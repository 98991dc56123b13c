"""Where a thumbnail's time goes inside the mushroom service, for `antcar bench-loop`.

For each of the newest thumbnails, the time.time_ns() marks of its way through the service:
its header stamp (set by the publisher), when it arrived, when the service loop took it from
the ring, when it was decoded, when the step was done (memory read, learning, the answer's
messages built), and when the DriveCommand (or MBState outside home mode) was put. One clock
(the system's real-time clock) serves every process on a machine, so a benchmark can join
these with its own publish and receive times by the header stamp.
"""

from __future__ import annotations

import threading
from collections import deque

MARKS = ("stamp", "arrived", "taken", "decoded", "stepped", "published")
KEPT = 512  # a benchmark's run of thumbnails; a status reply stays under 100 kB


class HopMarks:
    """The marks of the newest `kept` thumbnails (thread-safe: the loop adds, queries read)."""

    def __init__(self, kept: int = KEPT) -> None:
        self._rows: deque[tuple[int, ...]] = deque(maxlen=kept)
        self._lock = threading.Lock()

    def add(self, *marks: int) -> None:
        if len(marks) != len(MARKS):
            raise ValueError(f"expected the marks {', '.join(MARKS)}; got {len(marks)} values")
        with self._lock:
            self._rows.append(marks)

    def recent(self) -> dict:
        """JSON-ready: {"marks": MARKS, "rows": [[stamp, arrived, ...], ...]}, oldest first."""
        with self._lock:
            return {"marks": list(MARKS), "rows": [list(row) for row in self._rows]}
