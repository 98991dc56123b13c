"""One load test: the router, the mushroom services and Locust on their hosts, then the JSON.

    doc = run_loadtest(Plan(robots=3, rate_hz=10, duration_s=5), LocalHosts(out))

The parts start in order on the hosts of `hosts` (see hosts.py): the router, one mushroom
service per robot (`python -m antcar_mushroom` with its own robot name and memory file; the
baseline, one process per robot), then one Locust worker per load-generator host and the Locust
master on the first one. The robots wait for their services themselves (robot.py's warm-up),
so nothing here opens a zenoh session. While the master runs, the mushroom processes' CPU time
and memory are sampled (psutil or the Docker stats); when it exits, every part is stopped and
the robots' records are merged into the document `antcar loadtest --json` prints.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from dataclasses import dataclass, field

from antcar_lab.loadtest.hosts import Host, HostError, Hosts, Part
from antcar_lab.loadtest.ledger import latency_summary
from antcar_lab.loadtest.names import robot_name, shard_robots

SAMPLE_PERIOD_S = 0.5
# Start-up allowance on top of the measured time: interpreters, the mushroom services' first
# view (the memory is created), the Locust workers joining.
STARTUP_S = 150.0
MUSHROOM_KINDS = ("per-robot", "fleet")


@dataclass(frozen=True)
class Plan:
    robots: int
    rate_hz: float
    duration_s: float
    timeout_s: float = 1.0  # a view unanswered this long is dropped
    flood: int = 0  # how many robots send at 10x the rate
    overrides: tuple[str, ...] = ()  # `--set` values for the mushroom services
    prefix: str = "lt"  # robot names (names.py)
    mushroom: str = "per-robot"  # one service process per robot, or the fleet service
    shards: int = 1  # fleet service processes, the robots split between them by name

    def __post_init__(self) -> None:
        if self.robots < 1:
            raise ValueError(f"--robots must be at least 1; got {self.robots}")
        if not all(0 < v < math.inf for v in (self.rate_hz, self.duration_s, self.timeout_s)):
            raise ValueError(f"rate ({self.rate_hz}), duration ({self.duration_s}) and timeout "
                             f"({self.timeout_s}) must be positive")
        if self.mushroom not in MUSHROOM_KINDS:
            raise ValueError(f"--mushroom {self.mushroom!r}: choose {', '.join(MUSHROOM_KINDS)}")
        if self.shards < 1 or (self.shards > 1 and self.mushroom != "fleet"):
            raise ValueError(f"--shards {self.shards}: at least 1, and more only with the fleet "
                             "service (--mushroom fleet)")
        if not 0 <= self.flood <= self.robots:
            raise ValueError(f"--flood {self.flood} must be between 0 and --robots")

    def robot_names(self) -> list[str]:
        return [robot_name(self.prefix, i, self.shards) for i in range(self.robots)]


@dataclass
class UsageTrace:
    """(wall time, CPU seconds, RSS bytes) of the mushroom parts together."""

    samples: list[tuple[float, float, int]] = field(default_factory=list)

    def sample(self, parts: list[Part]) -> None:
        usages = [u for u in (p.usage() for p in parts) if u is not None]
        if len(usages) == len(parts):
            self.samples.append((time.time(), sum(u.cpu_s for u in usages),
                                 sum(u.rss_bytes for u in usages)))

    def summary(self, start: float, end: float) -> dict:
        """Mean CPU (percent of one core) and peak RSS between two wall times."""
        inside = [s for s in self.samples if start <= s[0] <= end]
        if len(inside) < 2:
            return {"cpu_percent": None, "rss_mb": None}
        (t0, cpu0, _), (t1, cpu1, _) = inside[0], inside[-1]
        return {"cpu_percent": round(100.0 * (cpu1 - cpu0) / (t1 - t0), 1),
                "rss_mb": round(max(s[2] for s in inside) / 2**20, 1)}


def locust_options(plan: Plan) -> list[str]:
    """The robots' own options (robot.py), for the master and every worker."""
    return ["--antcar-views", "views.npz", "--antcar-results", "results",
            "--antcar-prefix", plan.prefix, "--antcar-shards", str(plan.shards),
            "--antcar-rate", repr(plan.rate_hz),
            "--antcar-duration", repr(plan.duration_s), "--antcar-timeout", repr(plan.timeout_s),
            "--antcar-flood", str(plan.flood)]


def start_parts(plan: Plan, hosts: Hosts) -> tuple[Part, list[Part], list[Part]]:
    """Start everything; returns (Locust master, mushroom parts, router and workers)."""
    py = hosts.python
    router = hosts.start(hosts.host("router"), "router",
                         [py, "-m", "antcar_lab.router", "--listen", hosts.router_listen], {})
    env = {"ANTCAR_ROUTER": hosts.router_endpoint}
    mushroom_host = hosts.host("mushroom")
    memory = f"{hosts.part_dir}/memory"
    overrides = [arg for item in plan.overrides for arg in ("--set", item)]
    if plan.mushroom == "fleet":
        mushrooms = [
            hosts.start(mushroom_host, f"mushroom-fleet{j}",
                        [py, "-m", "antcar_mushroom.fleet", "--robot",
                         shard_robots(plan.prefix, j),
                         "--set", f'mushroom.fleet.memory_dir="{memory}"', *overrides], env)
            for j in range(plan.shards)]
    else:
        mushrooms = [
            hosts.start(mushroom_host, f"mushroom-{robot}",
                        [py, "-m", "antcar_mushroom",
                         "--set", f'mushroom.memory_path="{memory}/{robot}.acmb"', *overrides],
                        {**env, "ANTCAR_ROBOT": robot})
            for robot in plan.robot_names()]
    locust = [py, "-m", "antcar_lab.loadtest.locust_main"]
    master_host = hosts.loadgens[0]
    workers = [
        hosts.start(host, f"locust-worker{i}",
                    [*locust, "--worker", "--master-host", master_host.address,
                     "--master-port", str(hosts.locust_port), *locust_options(plan)],
                    {**env, "ANTCAR_LOADTEST_HOST": host.address})
        for i, host in enumerate(hosts.loadgens)]
    master = hosts.start(master_host, "locust-master", [
        *locust, "--master", "--headless", "--master-bind-port", str(hosts.locust_port),
        "--expect-workers", str(len(workers)), "--users", str(plan.robots),
        "--spawn-rate", str(plan.robots), "--run-time", f"{plan.duration_s + STARTUP_S:.0f}s",
        "--csv", "locust", "--exit-code-on-error", "0", "--only-summary",
        *locust_options(plan)], {**env, "ANTCAR_LOADTEST_HOST": master_host.address})
    return master, mushrooms, [router, *workers]


def watch(plan: Plan, master: Part, mushrooms: list[Part], others: list[Part]) -> UsageTrace:
    """Sample the mushroom parts until the master exits; a part dying early is an error."""
    trace = UsageTrace()
    deadline = time.monotonic() + plan.duration_s + STARTUP_S + 30.0
    while master.exit_code() is None:
        for part in [*mushrooms, others[0]]:  # the router and the services must stay up
            if part.exit_code() is not None:
                raise HostError(f"{part.name} on {part.host.name} ({part.host.address}) exited "
                                f"with status {part.exit_code()} during the test:\n"
                                + part.log_tail())
        if time.monotonic() > deadline:
            raise HostError("the Locust master did not finish in time:\n" + master.log_tail())
        trace.sample(mushrooms)
        time.sleep(SAMPLE_PERIOD_S)
    if master.exit_code() != 0:
        raise HostError(f"the Locust master exited with status {master.exit_code()}:\n"
                        + master.log_tail(40))
    return trace


def run_loadtest(plan: Plan, hosts: Hosts) -> dict:
    """Run one load test on `hosts` (a Hosts backend, entered here) and return its document.
    `hosts.workdir` must already hold `views.npz`."""
    with hosts:
        master, mushrooms, others = start_parts(plan, hosts)
        trace = watch(plan, master, mushrooms, others)
    return document(plan, hosts, trace)


def document(plan: Plan, hosts: Hosts, trace: UsageTrace) -> dict:
    records = [json.loads(p.read_text()) for p in sorted((hosts.workdir / "results").glob(
        f"{plan.prefix}*.json"))]
    if len(records) != plan.robots:
        raise HostError(f"{len(records)} of {plan.robots} robots wrote a record (see "
                        f"{hosts.workdir / 'logs'})")
    failed = [f"{r['robot']}: {r['error']}" for r in records if r["error"]]
    if failed:
        raise HostError("robots failed: " + "; ".join(failed) + f" (logs in "
                        f"{hosts.workdir / 'logs'})")
    latencies = [v for r in records for v in r.pop("latencies_ms")]
    start = max(r["measured_from"] for r in records)
    end = min(r["measured_to"] for r in records)
    return {
        "robots": plan.robots, "rate_hz": plan.rate_hz, "duration_s": plan.duration_s,
        "sent": sum(r["sent"] for r in records),
        "answered": sum(r["answered"] for r in records),
        "dropped": sum(r["dropped"] for r in records),
        "latency_ms": latency_summary(latencies),
        "mushroom": {**trace.summary(start, end), "kind": plan.mushroom,
                     "processes": plan.robots if plan.mushroom == "per-robot" else plan.shards},
        # The worst robot's p99 lateness of its sends: near zero while the generators keep up.
        "loadgen_late_ms_p99": max(r["late_ms"]["p99"] or 0.0 for r in records),
        "service_hops_ms": median_hops([r["service_hops_ms"] for r in records]),
        "hosts": [host_entry(h) for h in hosts.hosts],
        "backend": hosts.kind, "flood": plan.flood, "timeout_s": plan.timeout_s,
        "per_robot": records,
        "locust_csv": sorted(str(p) for p in hosts.workdir.glob("locust_*.csv")),
    }


def median_hops(per_robot: list[dict | None]) -> dict | None:
    """Each hop's median over the robots whose service reported its time marks."""
    known = [hops for hops in per_robot if hops]
    if not known:
        return None
    return {hop: round(statistics.median(h[hop] for h in known), 4) for hop in known[0]}


def host_entry(host: Host) -> dict:
    return {"role": host.role, "name": host.name, "address": host.address}
