"""The one Zenoh helper every AntCar service uses.

It encodes what was measured with eclipse-zenoh 1.10 on the project's machines:
- services run in **client** mode through a router (since 1.9 a router no longer
  relays between peers);
- shared memory is disabled (killed processes otherwise leak /dev/shm segments);
- `connect/timeout_ms: -1` so a service waits for its router, and a short
  `connect/retry` period so it reconnects in well under a second after a router
  restart;
- sensor streams are read through `RingChannel(1)` (keep latest): a FIFO falls
  seconds behind on a slow consumer and a full FIFO stalls the whole session;
- commands go out with high priority and `express=True`;
- every service declares a liveliness token and a status queryable.

Services, the lab and the tests reach zenoh only through `Bus` (its publishers, subscribers,
`queryable`, `get` and `put_bytes`); nothing else touches the session.

Sessions must never be opened before a fork (start child processes with the
`spawn` method) and must always be closed: use `Bus` as a context manager.

Endpoints come from the environment or a config file, so the same service runs
on one machine or across several:
- `ANTCAR_ROUTER` (default `tcp/127.0.0.1:7447`): the router endpoint(s), comma separated;
- `ANTCAR_ROBOT` (default `antcar`): the robot name in every key expression;
- `ANTCAR_ZENOH_CONFIG`: a zenoh JSON5 client config file, applied first;
- `ANTCAR_MAX_PAYLOAD_BYTES`, `ANTCAR_MAX_FUTURE_S`: what a receiver accepts beyond a valid
  message (`antcar.intake`: a size limit, and how far ahead of its clock a stamp may be).

Every message a service refuses is counted in its status: `rejected` per topic, and
`rejected_fields` per message field (`DriveCommand.throttle`, `DriveCommand.payload`...).
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from antcar import intake
from antcar.errors import CommandError
from antcar.messages import Message, MessageError
from antcar.repeats import count_repeat
from antcar.topics import TOPICS, checked_robot, key, topic_key  # noqa: F401 (the bus's names)

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
DEFAULT_ROBOT = "antcar"

log = logging.getLogger("antcar.bus")

ROUTER_WAIT_NOTE_S = 3.0  # a session not open after this long says what it waits for


class BusUnreachable(CommandError):
    """No router answered within the time a command gave it."""


class BusCancelled(CommandError):
    """The caller's stop event (its SIGTERM handler's) was set while the bus waited for its
    router: the process was asked to stop before it had a bus."""


class BusRefused(CommandError):
    """zenoh refused the bus's configuration (a malformed --router endpoint, say)."""


@dataclass
class BusConfig:
    robot: str = DEFAULT_ROBOT
    router: list[str] = field(default_factory=lambda: [DEFAULT_ROUTER])
    config_file: str | None = None
    retry_period_ms: int = 200
    max_payload_bytes: int = intake.DEFAULT_MAX_PAYLOAD_BYTES
    max_future_s: float = intake.DEFAULT_MAX_FUTURE_S

    @classmethod
    def from_env(cls, robot: str | None = None, router: str | None = None) -> BusConfig:
        """Explicit arguments win over the environment, which wins over the defaults."""
        routers = router or os.environ.get("ANTCAR_ROUTER") or DEFAULT_ROUTER
        where = "--robot" if robot else "$ANTCAR_ROBOT"
        robot = robot or os.environ.get("ANTCAR_ROBOT") or DEFAULT_ROBOT
        try:
            checked_robot(robot)
        except ValueError as error:
            raise BusRefused(f"{where}: {error}") from None
        return cls(
            robot=robot,
            router=[r.strip() for r in routers.split(",") if r.strip()],
            config_file=os.environ.get("ANTCAR_ZENOH_CONFIG") or None,
            max_payload_bytes=int(os.environ.get("ANTCAR_MAX_PAYLOAD_BYTES")
                                  or intake.DEFAULT_MAX_PAYLOAD_BYTES),
            max_future_s=float(os.environ.get("ANTCAR_MAX_FUTURE_S")
                               or intake.DEFAULT_MAX_FUTURE_S),
        )

    def zenoh_config(self) -> zenoh.Config:
        conf = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps(self.router))
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5(
            "connect/retry",
            json.dumps(
                {
                    "period_init_ms": self.retry_period_ms,
                    "period_max_ms": self.retry_period_ms * 2,
                    "period_increase_factor": 1.5,
                }
            ),
        )
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/shared_memory/enabled", "false")
        return conf


def router_config(listen: list[str], config_file: str | None = None) -> zenoh.Config:
    """A zenoh config for a router listening on `listen`; `config_file` (a zenoh JSON5 file,
    e.g. the secure profile's `router.json5`: TLS, authentication, ACL) is applied first."""
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


def _put_options(command: bool, lossless: bool = False) -> dict:
    """Commands are high-priority and express, and block rather than drop under congestion:
    with DROP, zenoh discards a message it cannot queue within about a millisecond, and on a
    starved CPU that lost one-shot controls (a set_pose, and so possibly an e-stop).
    `lossless` streams keep their priority but block too: a lockstep step's Pose, HomeVector
    and MBState are published once and are the run's record, and a dropped MBState left a
    lockstep run's answer to its release view unrecorded (docs/topics.md, QoS)."""
    if command:
        return {"priority": zenoh.Priority.INTERACTIVE_HIGH, "express": True,
                "congestion_control": zenoh.CongestionControl.BLOCK}
    if lossless:
        return {"congestion_control": zenoh.CongestionControl.BLOCK}
    return {}


class Bus:
    """A service's session: typed publishers and subscribers, liveliness and status.

    `status` is a callable returning a JSON-serialisable dict; it is served on
    `antcar/<robot>/<service>/status` together with the rejected-message counters.
    """

    def __init__(self, service: str, config: BusConfig | None = None,
                 status: Callable[[], dict] | None = None):
        self.service = service
        self.config = config or BusConfig.from_env()
        self.robot = self.config.robot
        self.rejected: Counter[str] = Counter()
        self.rejected_fields: Counter[str] = Counter()
        self._status = status or dict
        self._session: zenoh.Session | None = None
        self._declared: list = []
        self._seq: Counter[str] = Counter()
        self._lock = threading.Lock()

    # --- lifecycle ---------------------------------------------------------
    def open(self, announce: bool = True, timeout_s: float | None = None,
             cancel: threading.Event | None = None) -> Bus:
        """Open the session, waiting for the router (`timeout_s` at most, else as long as it
        takes, saying so after `ROUTER_WAIT_NOTE_S`, or until `cancel` is set: BusCancelled);
        with `announce`, declare liveliness and status at once. zenoh.open waits in a thread
        of its own, so that Ctrl-C and the caller's signal handlers still run meanwhile: a
        process whose SIGTERM handler sets `cancel` stops even with no router to reach. A
        session that thread opens after the wait has ended is closed there, not left
        connected."""
        opened: dict = {}
        handover = threading.Lock()  # the session goes to the caller, or is closed if it gave up

        def open_session() -> None:
            try:
                session = zenoh.open(self.config.zenoh_config())
            except zenoh.ZError as exc:
                opened["error"] = BusRefused(f"zenoh refused the bus configuration (router "
                                             f"{', '.join(self.config.router)}): {exc}")
                return
            with handover:
                if opened.get("abandoned"):
                    session.close()  # a router came after the caller stopped waiting
                else:
                    opened["session"] = session

        def give_up(error: Exception) -> Exception:
            with handover:
                opened["abandoned"] = True
                session = opened.pop("session", None)
            if session is not None:  # opened just as the wait ended: nobody will use it
                session.close()
            return error

        opener = threading.Thread(target=open_session, name=f"{self.service}-open", daemon=True)
        opener.start()
        started, noted = time.monotonic(), False
        while True:
            opener.join(0.2)
            if not opener.is_alive():
                break
            waited = time.monotonic() - started
            if cancel is not None and cancel.is_set():
                raise give_up(BusCancelled(f"stopped while waiting for the zenoh router at "
                                           f"{', '.join(self.config.router)}"))
            if timeout_s is not None and waited >= timeout_s:
                raise give_up(BusUnreachable(
                    f"no zenoh router answered at {', '.join(self.config.router)} within "
                    f"{timeout_s:g} s"))
            if not noted and waited >= ROUTER_WAIT_NOTE_S:
                log.warning("%s: waiting for the zenoh router at %s (is it running? --router "
                            "or $ANTCAR_ROUTER names it)", self.service,
                            ", ".join(self.config.router))
                noted = True
        if "error" in opened:
            raise opened["error"]
        self._session = opened["session"]
        if announce:
            self.announce()
        return self

    def announce(self) -> None:
        """Declare the liveliness token and the status queryable: the service is up.

        A service calls this only once it is ready to work (its world loaded, its hardware
        open), so `antcar status` and health checks never see it early.
        """
        base = key(self.robot, self.service, "")
        session = self._open_session
        self._declared.append(session.liveliness().declare_token(base + "alive"))
        self._declared.append(session.declare_queryable(base + "status", self._on_status))

    def close(self) -> None:
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except zenoh.ZError:  # already gone with a broken session
                pass
        self._declared.clear()
        if self._session is not None:
            self._session.close()
            self._session = None

    def __enter__(self) -> Bus:
        """Opens the bus, unless `open` did already (`with Bus(...).open(cancel=stop) as bus`)."""
        return self if self._session is not None else self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def _open_session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError(f"bus of {self.service} is not open")
        return self._session

    # --- publishing ----------------------------------------------------------
    def header(self, topic: str, frame_id: str = "", stamp_ns: int | None = None):
        """A fresh header for `topic` with this service's next sequence number."""
        from antcar.messages import Header

        with self._lock:
            seq = self._seq[topic]
            self._seq[topic] += 1
        return Header.now(self.robot, seq, frame_id, stamp_ns)

    def publisher(self, name: str, command: bool = False, lossless: bool = False) -> Publisher:
        """A publisher on topic `name` of TOPICS; `command` and `lossless` as in
        `_put_options`."""
        pub = self._open_session.declare_publisher(topic_key(self.robot, name),
                                                   **_put_options(command, lossless))
        self._declared.append(pub)
        return Publisher(pub)

    # --- subscribing ---------------------------------------------------------
    def subscribe(self, name: str, cls: type[Message], callback: Callable[[Message], None]):
        """Call `callback(msg)` for each valid message; invalid ones are logged and counted."""
        topic = topic_key(self.robot, name)

        def on_sample(sample: zenoh.Sample) -> None:
            msg = self._decode_or_reject(cls, topic, sample)
            if msg is not None:
                try:
                    callback(msg)
                except Exception:  # a handler bug must not kill zenoh's callback thread
                    log.exception("%s: handler for %s failed", self.service, topic)

        sub = self._open_session.declare_subscriber(topic, on_sample)
        self._declared.append(sub)
        return sub

    def latest(self, name: str, cls: type[Message]) -> Latest:
        """A keep-latest (RingChannel(1)) reader of a sensor stream.

        A second, callback subscriber on the same key only notes the arrival, so that a
        waiting reader wakes as soon as a sample lands instead of polling the ring.
        """
        topic = topic_key(self.robot, name)
        sub = self._open_session.declare_subscriber(topic, zenoh.handlers.RingChannel(1))
        reader = Latest(self, sub, cls, topic)
        self._declared += [sub, self._open_session.declare_subscriber(topic, reader.on_arrival)]
        return reader

    def subscribe_payloads(self, key_expr: str, callback: Callable[[str, bytes], None]):
        """Call `callback(key, payload)` for every sample on `key_expr` (wildcards allowed),
        undecoded: for tools that take any message type, such as the recorder."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(str(sample.key_expr), sample.payload.to_bytes())
            except Exception:  # a handler bug must not kill zenoh's callback thread
                log.exception("%s: handler for %s failed", self.service, key_expr)

        sub = self._open_session.declare_subscriber(key_expr, on_sample)
        self._declared.append(sub)
        return sub

    def queued_samples(self, key_expr: str, capacity: int):
        """A subscriber on `key_expr` whose samples wait in a FIFO of `capacity` until read;
        iterating it yields them, and ends once it is undeclared and drained. Zenoh's own
        thread fills the FIFO without Python's lock, so a consumer that is busy for a while
        (the recorder compressing a chunk) does not stall the link and make the router drop
        sensor samples meant for it."""
        sub = self._open_session.declare_subscriber(key_expr,
                                                    zenoh.handlers.FifoChannel(capacity))
        self._declared.append(sub)
        return sub

    def live_services(self, timeout: float = 1.0, robots: str = "*") -> list[str]:
        """The `<robot>/<service>` names whose liveliness tokens are present, of the robots
        `robots` names (a robot name or pattern). Every token is asked for and the rest left
        out here, so that the query is the one the secure profile's ACL allows."""
        wanted = zenoh.KeyExpr(key(robots, "*", "alive"))
        replies = self._open_session.liveliness().get("antcar/**/alive", timeout=timeout)
        names = {"/".join(str(reply.ok.key_expr).split("/")[1:3])
                 for reply in replies
                 if reply.ok is not None and wanted.intersects(reply.ok.key_expr)}
        return sorted(names)

    def _decode_or_reject(self, cls: type[Message], topic: str, sample) -> Message | None:
        try:
            return intake.accepted(cls, sample.payload.to_bytes(), self.config.max_payload_bytes,
                                   self.config.max_future_s)
        except MessageError as exc:
            self.rejected_fields[f"{exc.message_type}.{exc.field}"] += 1
            note = count_repeat(self.rejected, topic)
            if note is not None:
                log.warning("%s: dropped a message on %s: %s%s", self.service, topic, exc, note)
            return None

    # --- queries --------------------------------------------------------------
    def queryable(self, name: str, answer: Callable[[bytes | None], bytes | str]) -> None:
        """Serve gets on topic `name` of TOPICS: `answer(payload)` (None for a get without one)
        returns the reply; a `QueryRefused` it raises is answered as an error reply."""
        self.keyed_queryable(name, lambda _key, payload: answer(payload))

    def keyed_queryable(self, name: str,
                        answer: Callable[[str, bytes | None], bytes | str]) -> None:
        """As `queryable`, with the get's key expression given too: `answer(key, payload)`, for
        a service whose robot is a chunk serving many robots (`*`), which must know whose."""
        def on_query(query: zenoh.Query) -> None:
            payload = None if query.payload is None else query.payload.to_bytes()
            try:
                query.reply(query.key_expr, answer(str(query.key_expr), payload))
            except QueryRefused as exc:
                query.reply_err(str(exc).encode())
            except Exception:  # a handler bug must not kill zenoh's callback thread
                log.exception("%s: query on %s failed", self.service, query.key_expr)
                query.reply_err(b"internal error; see the service's log")
            finally:
                # The get ends when the query is dropped; a logged traceback that keeps this
                # frame alive would otherwise leave the caller waiting for its timeout.
                query.drop()

        self._declared.append(self._open_session.declare_queryable(topic_key(self.robot, name),
                                                             on_query))

    def get(self, key_expr: str, payload: bytes | None = None,
            timeout: float = 2.0) -> list[Reply]:
        """Every reply to one get on `key_expr` (waiting up to `timeout` seconds for them)."""
        kwargs = {"timeout": timeout} if payload is None else {"timeout": timeout,
                                                               "payload": payload}
        replies = []
        for reply in self._open_session.get(key_expr, **kwargs):
            sample = reply.ok if reply.ok is not None else reply.err
            replies.append(Reply(reply.ok is not None, sample.payload.to_bytes()))
        return replies

    def status_of(self, service: str, timeout: float = 2.0) -> dict | None:
        """A service's JSON status (its status queryable), or None when it does not answer."""
        for reply in self.get(key(self.robot, service, "status"), timeout=timeout):
            if reply.ok:
                return json.loads(reply.payload)
        return None

    def put_to(self, robot: str, name: str, msg: Message, command: bool = False) -> None:
        """Put `msg` on topic `name` of another robot (a service serving many robots);
        `command` as in `_put_options`."""
        self._open_session.put(topic_key(robot, name), msg.encode(), **_put_options(command))

    def put_bytes(self, name: str, payload: bytes, command: bool = False) -> None:
        """Put raw bytes on topic `name`, bypassing message encoding (tools and tests);
        `command` as in `_put_options`."""
        self._open_session.put(topic_key(self.robot, name), payload, **_put_options(command))

    # --- status -------------------------------------------------------------
    def _on_status(self, query: zenoh.Query) -> None:
        try:
            body = {"service": self.service, "robot": self.robot, "time": time.time(),
                    "rejected": dict(self.rejected),
                    "rejected_fields": dict(self.rejected_fields), **self._status()}
            query.reply(query.key_expr, json.dumps(body, default=str))
        except Exception:
            log.exception("%s: status query failed", self.service)


class QueryRefused(Exception):
    """Raised by a queryable's answer function: the get is answered with this error."""


@dataclass(frozen=True)
class Reply:
    """One reply to a get: `ok` False for an error reply; the payload either way."""

    ok: bool
    payload: bytes


class Publisher:
    def __init__(self, pub: zenoh.Publisher):
        self._pub = pub

    def put(self, msg: Message) -> None:
        self._pub.put(msg.encode())


class Latest:
    """Reads the newest valid message of a RingChannel(1) subscriber.

    `marks` are the time.time_ns() of the message `recv` returned last: when a sample last
    arrived, when `recv` took it from the ring, and when it was decoded (`antcar bench-loop`
    reports the hops between them).
    """

    def __init__(self, bus: Bus, sub, cls: type[Message], topic: str):
        self._bus, self._sub = bus, sub
        self._cls, self._topic = cls, topic
        self._arrived = threading.Event()
        self._arrived_ns = 0
        self.marks = (0, 0, 0)

    def on_arrival(self, _sample) -> None:
        self._arrived_ns = time.time_ns()
        self._arrived.set()

    def recv(self, timeout: float | None = None) -> Message | None:
        """The next message, waiting up to `timeout` seconds (None: forever)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            # Clear before looking, so a sample landing after the look still wakes the wait.
            self._arrived.clear()
            sample = self._sub.handler.try_recv()
            if sample is not None:
                taken_ns = time.time_ns()
                msg = self._bus._decode_or_reject(self._cls, self._topic, sample)
                if msg is not None:
                    self.marks = (self._arrived_ns, taken_ns, time.time_ns())
                    return msg
                continue
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return None
            self._arrived.wait(remaining)


def live_services(config: BusConfig | None = None, timeout: float = 1.0,
                  robots: str = "*") -> list[str]:
    """The `<robot>/<service>` names whose liveliness tokens are present, of `robots`;
    BusUnreachable when no router answers within `timeout` either."""
    bus = Bus("status", config).open(announce=False, timeout_s=timeout)
    try:
        return bus.live_services(timeout, robots)
    finally:
        bus.close()
