"""The bus's key expressions: antcar/<robot>/<service>/<topic> (docs/topics.md holds the table).
`antcar.bus` re-exports these names."""

from __future__ import annotations

import re

# A robot name is one chunk of a key expression: a "/" would shift every topic, and "**" or "?"
# make keys that zenoh refuses or reads otherwise. The subscribers that serve several robots
# take a pattern of one chunk: "*" (every robot: the fleet service, the recorder) or a name with
# "$*" for any rest of it ("lab0-$*": one fleet shard's robots). Zenoh refuses "$*" as a whole
# chunk and "$*$*", hence the two lookaheads.
ROBOT_NAME = re.compile(r"(?!(?:\$\*)+$)(?:[A-Za-z0-9_.-]|\$\*(?!\$))+|\*")

TOPICS = {
    "thumbnail": ("camera", "thumbnail"),
    "frame": ("camera", "frame"),  # raw frames, when [camera.raw] enables them
    "contact": ("camera", "contact"),  # sim: poses where the car's body touches the world
    "fix": ("pi", "fix"),
    "home_vector": ("pi", "home_vector"),
    "pi_control": ("pi", "control"),
    "autonomous_cmd": ("mushroom", "drive_cmd"),
    "mb_state": ("mushroom", "state"),
    "mushroom_control": ("mushroom", "control"),
    "memory": ("mushroom", "memory"),
    "teleop_cmd": ("teleop", "drive_cmd"),
    "pose": ("drive", "pose"),
    "applied_cmd": ("drive", "applied"),
    "estop": ("drive", "estop"),
    "drive_control": ("drive", "control"),
}


def checked_robot(name: str) -> str:
    """`name` if it can be a robot name (`ROBOT_NAME`); else ValueError saying what can."""
    if not ROBOT_NAME.fullmatch(name):
        raise ValueError(f"robot name {name!r}: use letters, digits, '-', '_' and '.' (for "
                         f"several robots: * alone, or $* for any rest of a name)")
    return name


def key(robot: str, service: str, topic: str) -> str:
    return f"antcar/{robot}/{service}/{topic}"


def topic_key(robot: str, name: str) -> str:
    """The key expression of a named topic of TOPICS."""
    service, topic = TOPICS[name]
    return key(robot, service, topic)
