"""Fixtures for the secure bus profile: a profile made at test time, a router that enforces it.

- `secure_profile` (per module): `antcar secure init` into a temporary directory; keys and
  passwords exist only there, for the tests' lifetime;
- `secure_router`: an in-process zenoh router on a free loopback TLS port with the profile's
  `router.json5` (TLS only, mutual TLS, usrpwd, the ACL); yields a `SecureRouter`;
- `SecureRouter.bus_config(identity)`: a client BusConfig that connects as `identity`;
- `try_open(config)`: open a zenoh client session that gives up after 2 s (None if refused).

tests/conftest.py registers this module as a pytest plugin, like helpers_bus.
"""

from __future__ import annotations

import json
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from antcar.bus import BusConfig, router_config
from antcar_lab.secure import init
from antcar_lab.stack import free_port

__all__ = ["SecureRouter", "secure_profile", "secure_router", "try_open"]


@dataclass(frozen=True)
class SecureRouter:
    profile: Path
    endpoint: str
    robot: str

    def bus_config(self, identity: str, profile: Path | None = None) -> BusConfig:
        config = (profile or self.profile) / f"{identity}.json5"
        return BusConfig(robot=self.robot, router=[self.endpoint], config_file=str(config))


@pytest.fixture(scope="module")
def secure_profile(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("secure") / "profile"
    init(directory)
    return directory


@pytest.fixture()
def secure_router(secure_profile):
    endpoint = f"tls/127.0.0.1:{free_port()}"
    session = zenoh.open(router_config([endpoint], str(secure_profile / "router.json5")))
    try:
        yield SecureRouter(secure_profile, endpoint, f"t{uuid.uuid4().hex[:8]}")
    finally:
        session.close()


def try_open(config: zenoh.Config, timeout_ms: int = 2000) -> zenoh.Session | None:
    """A client session, or None when the router refuses it within `timeout_ms`."""
    config.insert_json5("connect/timeout_ms", json.dumps(timeout_ms))
    try:
        return zenoh.open(config)
    except zenoh.ZError:
        return None
