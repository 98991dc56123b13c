"""argparse types for the counts and amounts that commands take, defined once for every
package (the services cannot import the lab's options).

A bad value is refused by argparse itself, before any work, in one line naming the option:
"argument --radius: inf: give a finite number above 0". The bounds are the quantity's sense, not
a model's: a seed is not negative, a run has at least one step, a radius is above zero.
"""

from __future__ import annotations

import argparse
import math

from antcar.topics import checked_robot


def whole_number(lo: int, hi: int | None = None):
    """An integer from `lo` to `hi` (no upper bound when None)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            bounds = f"at least {lo}" if hi is None else f"from {lo} to {hi}"
            raise argparse.ArgumentTypeError(f"{value}: give a whole number {bounds}")
        return value
    return parse


def number(*, above: float | None = None, at_least: float | None = None,
           at_most: float | None = None):
    """A finite number, greater than `above` or at least `at_least`, and at most `at_most`."""
    bounds = [f"above {above:g}" if above is not None else "",
              f"at least {at_least:g}" if at_least is not None else "",
              f"at most {at_most:g}" if at_most is not None else ""]
    wanted = " and ".join(b for b in bounds if b)

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if (not math.isfinite(value) or (above is not None and value <= above)
                or (at_least is not None and value < at_least)
                or (at_most is not None and value > at_most)):
            raise argparse.ArgumentTypeError(f"{text}: give a finite number {wanted}".rstrip())
        return value
    return parse


def number_pair(names: str, unit: str):
    """Two finite numbers written `A,B`: `names` says which ("X,Y"), `unit` what they are in."""
    def parse(text: str) -> tuple[float, float]:
        try:
            a, b = (float(part) for part in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {names} in {unit}, got {text!r}") from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise argparse.ArgumentTypeError(f"{names} must be finite, got {text!r}")
        return a, b
    return parse


def names_from(choices, what: str):
    """A comma-separated list of at least one of `choices` (`what` they are, plural)."""
    def parse(text: str) -> list[str]:
        names = [name.strip() for name in text.split(",") if name.strip()]
        unknown = sorted(set(names) - set(choices))
        if not names or unknown:
            found = f"unknown {what} {', '.join(unknown)}" if unknown else f"no {what} in {text!r}"
            raise argparse.ArgumentTypeError(f"{found}; choose from {', '.join(choices)}")
        return names
    return parse


def list_of(item):
    """A comma-separated list of at least one value, each checked by the argparse type `item`
    (such as COUNT or POSITIVE), whose message names the bad value."""
    def parse(text: str) -> list:
        values = [item(part.strip()) for part in text.split(",") if part.strip()]
        if not values:
            raise argparse.ArgumentTypeError(f"no value in {text!r}")
        return values
    return parse


def robot_name(text: str) -> str:
    """A robot name (antcar.topics.ROBOT_NAME)."""
    try:
        return checked_robot(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


SEED = whole_number(0)
COUNT = whole_number(1)  # steps, views, robots, windows: at least one
POSITIVE = number(above=0)  # seconds, metres, rates
