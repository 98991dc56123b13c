"""Errors that a command reports in one line (`antcar.cli`): the user's input or surroundings
(a folder, a router that does not answer), not a fault of the program."""

from __future__ import annotations


class CommandError(Exception):
    """The message says what is wrong and, where there is one, the fix."""
