"""The locustfile of `antcar loadtest`: `ZenohRobot`, one simulated robot per Locust user.

Run it through `python -m antcar_lab.loadtest.locust_main` (Locust's own command line with this
file as the locustfile). Each user:

1. gets its index from the master (`antcar_claim` / `antcar_robot` messages), so its name
   (names.py: `lt0-000`, `lt0-001`, ...) is unique across every worker on every machine;
2. puts its mushroom service in home mode and sends views until the first DriveCommand comes
   back (the warm-up: the service creates the robot's memory on its first view);
3. for `--antcar-duration` seconds publishes a HomeVector and a Thumbnail (the rendered views of
   `--antcar-views`, in turn) at `--antcar-rate` Hz, and times each Thumbnail -> DriveCommand
   answer on its own clock (the mushroom copies the Thumbnail's stamp into its command). Each
   answer is reported to Locust as a success, each view unanswered after `--antcar-timeout`
   seconds as a failure, so Locust's statistics and CSV have one row per robot;
4. writes its record to `<--antcar-results>/<robot>.json` (every latency, for exact
   percentiles across workers) and tells the master it is done; the master stops the test when
   every robot is.

The first `--antcar-flood` robots send at ten times the rate (the flood case).

Zenoh under gevent: Locust monkey-patches `threading`, and zenoh's default ("indirect")
callbacks run in a Python thread that would then be a greenlet blocking the whole hub. The
subscriber therefore uses `Callback(..., indirect=False)`: it runs on zenoh's network thread
and only records an arrival time (RobotLedger.answered).
"""

from __future__ import annotations

import json
import math
import os
import time
import uuid
from pathlib import Path

import gevent
import zenoh
from locust import User, events, task
from locust.exception import StopUser
from locust.runners import MasterRunner

from antcar.bus import BusConfig, topic_key
from antcar.messages import DECODERS, Control, DriveCommand, Header, HomeVector, MessageError
from antcar_lab.loadtest.ledger import RobotLedger, hop_medians, latency_summary
from antcar_lab.loadtest.names import robot_name
from antcar_lab.loadtest.views import ViewSet

FLOOD_FACTOR = 10
WARMUP_TIMEOUT_S = 120.0  # many services starting at once on a small machine
CLAIM_TIMEOUT_S = 30.0
REQUEST_TYPE = "thumbnail->drive_cmd"


class DroppedView(Exception):
    """A view the mushroom service never answered in time."""


@events.init_command_line_parser.add_listener
def _options(parser) -> None:
    group = parser.add_argument_group("antcar", "the simulated robots")
    group.add_argument("--antcar-views", default="views.npz", help="rendered views (.npz)")
    group.add_argument("--antcar-results", default="results", help="folder for robot records")
    group.add_argument("--antcar-prefix", default="lt", help="robot names: PREFIX0-000, ...")
    group.add_argument("--antcar-shards", type=int, default=1,
                       help="mushroom shards the names are spread over (names.py)")
    group.add_argument("--antcar-rate", type=float, default=10.0, help="views per second")
    group.add_argument("--antcar-duration", type=float, default=10.0, help="measured seconds")
    group.add_argument("--antcar-timeout", type=float, default=1.0,
                       help="seconds after which an unanswered view is dropped")
    group.add_argument("--antcar-flood", type=int, default=0,
                       help=f"how many robots send at {FLOOD_FACTOR}x the rate")


class Fleet:
    """A worker's shared state: its zenoh session, the views, and robot-name claims."""

    def __init__(self, environment):
        options = environment.parsed_options
        self.options = options
        self.views = ViewSet.load(Path(options.antcar_views))
        self.results = Path(options.antcar_results)
        self.results.mkdir(parents=True, exist_ok=True)
        self.host = os.environ.get("ANTCAR_LOADTEST_HOST", "")
        self.session = zenoh.open(BusConfig.from_env().zenoh_config())
        self.runner = environment.runner
        self._names: dict[str, int] = {}
        self.runner.register_message("antcar_robot", self._on_name)

    def _on_name(self, msg, **_kwargs) -> None:
        self._names[msg.data["claim"]] = msg.data["index"]

    def claim(self) -> int:
        """This robot's index, handed out by the master."""
        claim = uuid.uuid4().hex
        self.runner.send_message("antcar_claim", claim)
        deadline = time.monotonic() + CLAIM_TIMEOUT_S
        while claim not in self._names:
            if time.monotonic() > deadline:
                raise RuntimeError("the Locust master handed out no robot name")
            gevent.sleep(0.01)
        return self._names.pop(claim)

    def close(self) -> None:
        self.session.close()


class Names:
    """The master's side: robot indices in claim order, and who is done."""

    def __init__(self, environment):
        self.runner = environment.runner
        self.next_index = 0
        self.done = 0
        self.runner.register_message("antcar_claim", self._on_claim)
        self.runner.register_message("antcar_done", self._on_done)

    def _on_claim(self, msg, **_kwargs) -> None:
        self.runner.send_message("antcar_robot", {"claim": msg.data, "index": self.next_index},
                                 client_id=msg.node_id)
        self.next_index += 1

    def _on_done(self, msg, **_kwargs) -> None:
        self.done += 1
        if self.done >= self.runner.target_user_count:
            gevent.spawn_later(0.2, self.runner.quit)  # after this handler has returned


FLEET: Fleet | None = None


@events.init.add_listener
def _on_init(environment, **_kwargs) -> None:
    global FLEET
    if isinstance(environment.runner, MasterRunner):
        Names(environment)
    elif environment.runner is not None:
        FLEET = Fleet(environment)


@events.quitting.add_listener
def _on_quitting(environment, **_kwargs) -> None:
    if FLEET is not None:
        FLEET.close()


class ZenohRobot(User):
    """One simulated robot (see the module docstring)."""

    def on_start(self) -> None:
        options = FLEET.options
        self.index = FLEET.claim()
        self.robot = robot_name(options.antcar_prefix, self.index, options.antcar_shards)
        self.flooding = self.index < options.antcar_flood
        self.period_s = 1.0 / (options.antcar_rate * (FLOOD_FACTOR if self.flooding else 1))
        self.ledger = RobotLedger(options.antcar_timeout)
        self.seq = 0
        self.error = None
        self.finished = False
        session = FLEET.session
        self.declared = [
            session.declare_subscriber(topic_key(self.robot, "autonomous_cmd"),
                                       zenoh.handlers.Callback(self._on_command, indirect=False)),
            session.declare_publisher(topic_key(self.robot, "thumbnail")),
            session.declare_publisher(topic_key(self.robot, "home_vector")),
            session.declare_publisher(topic_key(self.robot, "mushroom_control"),
                                      priority=zenoh.Priority.INTERACTIVE_HIGH, express=True,
                                      congestion_control=zenoh.CongestionControl.BLOCK),
        ]
        _, self.thumbnails, self.vectors, self.controls = self.declared
        self.started = time.monotonic()
        self.measured_from = self.measured_to = time.time()
        if not self._warm_up():
            # Recorded and reported done, so the run ends now with an error naming the robot.
            self.error = f"no DriveCommand in {WARMUP_TIMEOUT_S:.0f} s of warm-up"
            raise StopUser()
        self.ledger = RobotLedger(options.antcar_timeout)  # the warm-up does not count
        self.started = time.monotonic()
        self.next_send = self.started
        self.late_ms: list[float] = []  # how late each view went out: is the generator keeping up?
        self.measured_from = self.measured_to = time.time()

    def _on_command(self, sample: zenoh.Sample) -> None:
        now = time.perf_counter_ns()  # zenoh's network thread: record the arrival, nothing else
        try:
            command = DECODERS[DriveCommand](sample.payload.to_bytes())
        except MessageError:
            return
        self.ledger.answered(command.header.stamp_ns, now)

    def _warm_up(self) -> bool:
        """Home mode and views until the first answer; False if none came in time."""
        deadline = time.monotonic() + WARMUP_TIMEOUT_S
        while time.monotonic() < deadline:
            self.controls.put(Control(header=self._header("control"), action="set_mode",
                                      value="home").encode())
            self._send_view()
            gevent.sleep(0.5)
            if self.ledger.settle(time.perf_counter_ns()).latencies_ms:
                return True
        return False

    def _header(self, frame_id: str) -> Header:
        self.seq += 1
        return Header(time.time_ns(), self.seq, self.robot, frame_id)

    def _send_view(self) -> None:
        vector = HomeVector(header=self._header("pi"), valid=True, x=1.0, y=0.0, heading=0.0,
                            speed=0.2, heading_sigma=0.05, nest_bearing=math.pi / 2,
                            distance=1.0, label="left")
        self.vectors.put(vector.encode())
        header = self._header("camera")
        payload = FLEET.views.thumbnail(self.seq, header).encode()
        self.ledger.sending(header.stamp_ns, time.perf_counter_ns())
        self.thumbnails.put(payload)

    def wait_time(self) -> float:
        """Constant pacing: the next view is due one period after the previous one was."""
        self.next_send += self.period_s
        return max(0.0, self.next_send - time.monotonic())

    @task
    def send_view(self) -> None:
        self._report(self.ledger.settle(time.perf_counter_ns()))
        if time.monotonic() - self.started >= FLEET.options.antcar_duration:
            gevent.sleep(FLEET.options.antcar_timeout)  # let the last views be answered
            raise StopUser()
        self.late_ms.append(max(0.0, time.monotonic() - self.next_send) * 1e3)
        self._send_view()
        self.measured_to = time.time()

    def _report(self, settled) -> None:
        fire = self.environment.events.request.fire
        for latency in settled.latencies_ms:
            fire(request_type=REQUEST_TYPE, name=self.robot, response_time=latency,
                 response_length=0, exception=None, context={})
        for _ in range(settled.dropped):
            fire(request_type=REQUEST_TYPE, name=self.robot, response_time=0.0,
                 response_length=0, context={},
                 exception=DroppedView(f"no DriveCommand in {FLEET.options.antcar_timeout} s"))

    def _service_status(self) -> dict:
        """The mushroom service's status for this robot ({} when it does not answer)."""
        replies = FLEET.session.get(f"antcar/{self.robot}/mushroom/status", timeout=2.0)
        deadline = time.monotonic() + 2.5
        while time.monotonic() < deadline:  # polled: a blocking receive would stall gevent
            reply = replies.try_recv()
            if reply is not None:
                return json.loads(reply.ok.payload.to_bytes()) if reply.ok is not None else {}
            gevent.sleep(0.01)
        return {}

    def on_stop(self) -> None:
        if getattr(self, "finished", True):  # never started, or already written
            return
        self.finished = True
        self._report(self.ledger.settle(time.perf_counter_ns()))
        hops = hop_medians(self._service_status().get("hops"))
        for entity in self.declared:
            entity.undeclare()
        record = {**self.ledger.to_dict(self.robot), "service_hops_ms": hops,
                  "flooding": self.flooding, "rate_hz": 1.0 / self.period_s, "host": FLEET.host,
                  "measured_from": self.measured_from, "measured_to": self.measured_to,
                  "error": self.error, "late_ms": latency_summary(getattr(self, "late_ms", []))}
        (FLEET.results / f"{self.robot}.json").write_text(json.dumps(record))
        self.environment.runner.send_message("antcar_done", self.robot)
