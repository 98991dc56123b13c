"""The robots' names in a load test, and the key-expression chunk of each mushroom shard.

Robot i of a test with K shards is `<prefix><i mod K>-<i>` (`lt0-000`, `lt1-001`, `lt0-002`
with K = 2), so shard j serves the robots `<prefix><j>-$*` (`$*`: any rest of a key chunk):
sharding is one key expression per mushroom process, `antcar/<prefix><j>-$*/camera/thumbnail`,
with no list of robots anywhere.
"""

from __future__ import annotations


def robot_name(prefix: str, index: int, shards: int = 1) -> str:
    return f"{prefix}{index % shards}-{index:03d}"


def shard_robots(prefix: str, shard: int) -> str:
    """The robot chunk of a key expression that matches the robots of `shard`."""
    return f"{prefix}{shard}-$*"
