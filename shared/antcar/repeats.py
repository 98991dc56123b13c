"""How often a repeated fault is logged.

A fault that lasts (a publisher that sends bad messages, a receiver that sends no checksums)
would otherwise log a line per message for as long as the robot runs, and fill the Pi's
journal. So the first `IN_FULL` occurrences of one fault are logged, then the 10th, 100th,
1000th, ...; every one is still counted in the service's status.
"""

from __future__ import annotations

import math
from collections import Counter

IN_FULL = 3


def repeat_note(count: int) -> str | None:
    """For the `count`-th occurrence (1-based) of one fault: None if it is not to be logged,
    else the note to end its log line with."""
    if count < IN_FULL:
        return ""
    if count == IN_FULL:
        return " (more of these are counted in the status and logged at the 10th, 100th, ...)"
    if 10 ** round(math.log10(count)) == count:
        return f" (the {count:,}th so far)"
    return None


def count_repeat(counter: Counter, key: str) -> str | None:
    """Count one more occurrence of fault `key` in `counter`; its `repeat_note`."""
    counter[key] += 1
    return repeat_note(counter[key])
