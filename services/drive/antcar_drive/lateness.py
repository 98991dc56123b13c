"""How late a command arrives, judged without a clock shared with its sender.

A command's header stamp is read on the sender's clock, its arrival on the drive's monotonic
clock. Their difference, arrival - stamp, is the offset between the two clocks plus the time
in transit. The offset is unknown (the sender may be another machine, unsynchronised, hours
off) but nearly constant, so the smallest difference seen recently from a source estimates
offset + the link's fastest delivery. A command's *lateness* is how far its difference exceeds
that minimum: how long it was held up beyond the link's best, e.g. queued behind a stalled
link that zenoh kept open and then delivered all at once.

The minimum is taken over the last `window_s` seconds of arrivals, so it follows a change of
the offset (the sender's clock stepped back, or the sender moved to another machine): commands
then look late, and are refused, for at most `window_s`. A silence does not age the window:
a sample leaves it only once the sample after it arrived more than `window_s` ago. So after a
stall of any length the burst it releases is judged against the minimum from before the stall,
not against itself (within a burst each command is less late than the one before, and would
pass as a new minimum). The first command from a source has nothing to be judged against and
counts as on time.

Each source keeps its own window: teleop and the mushroom may run on different machines.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass


@dataclass
class _Sample:
    difference: float  # arrival - stamp, s
    followed_at: float | None = None  # arrival of the next sample from the source


class _SourceMinimum:
    """The running minimum of arrival - stamp over one source's window.

    Only samples that can still become the minimum are kept (a later sample with a smaller or
    equal difference makes an earlier one useless), so the front is always the minimum and each
    sample is pushed and popped once.
    """

    def __init__(self, window_s: float):
        self.window_s = window_s
        self._samples: deque[_Sample] = deque()

    def lateness(self, difference: float, now: float) -> float:
        samples = self._samples
        late = 0.0
        if samples:
            samples[-1].followed_at = now  # the newest sample is always kept, at the back
            # Every sample but the newest has been followed, and the newest, followed just
            # now, stays: the window is never empty once a source has been heard.
            while samples[0].followed_at < now - self.window_s:
                samples.popleft()
            late = max(0.0, difference - samples[0].difference)
        while samples and samples[-1].difference >= difference:
            samples.pop()
        samples.append(_Sample(difference))
        return late


class Lateness:
    """Per source, how late each command arrives (s); see the module's docstring."""

    def __init__(self, window_s: float):
        self.window_s = window_s
        self._sources: dict[str, _SourceMinimum] = {}
        self._lock = threading.Lock()  # called from the bus's callback threads

    def of(self, source: str, stamp_ns: int, now: float) -> float:
        """The lateness of a command from `source` stamped `stamp_ns` (the sender's clock) that
        arrived at `now` (the drive's monotonic clock); the command joins the source's window."""
        with self._lock:
            minimum = self._sources.setdefault(source, _SourceMinimum(self.window_s))
            return minimum.lateness(now - stamp_ns * 1e-9, now)
