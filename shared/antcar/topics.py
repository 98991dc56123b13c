"""The bus's key expressions: antcar/<robot>/<service>/<topic> (docs/topics.md holds the table).
`antcar.bus` re-exports these names."""

from __future__ import annotations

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


def key(robot: str, service: str, topic: str) -> str:
    return f"antcar/{robot}/{service}/{topic}"


def topic_key(robot: str, name: str) -> str:
    """The key expression of a named topic of TOPICS."""
    service, topic = TOPICS[name]
    return key(robot, service, topic)
