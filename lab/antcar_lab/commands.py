"""The `antcar` commands of the lab, found by `antcar.cli` through the `antcar.commands` entry
point in lab/pyproject.toml. This module imports nothing: each command's module is imported only
when the command runs."""

# name -> (module, one-line help), in the order `antcar --help` lists them.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("antcar_lab.demo", "run the main demo (what `make demo` runs)"),
    "exp1": ("antcar_lab.exp1", "Experiment 1: homing-direction map on a test grid (offline)"),
    "exp1-table": ("antcar_lab.exp1_table", "Experiment 1 table over N and resolution"),
    "diagnose": ("antcar_lab.mb_diagnostics", "why the MB loses information: KC codes, depression, "
                 "familiarity vs distance"),
    "diagnose-nest": ("antcar_lab.nest_diagnostics", "the nest MBON's familiarity against "
                      "distance from the nest, per way of learning the nest spin"),
    "diagnose-steering": ("antcar_lab.steering_diagnostics", "where a run's learned memory "
                          "steers a car, place by place round the nest"),
    "report": ("antcar_lab.report", "Experiments 1-4 across the world suite beside the paper "
               "(report.md)"),
    "exp2": ("antcar_lab.exp2", "Experiment 2: operator-labelled circular walks, then homing"),
    "exp3": ("antcar_lab.exp3", "Experiment 3: random walks labelled by path integration"),
    "exp4": ("antcar_lab.exp4", "Experiment 4: nest views and throttle from the nest MBON"),
    "worlds": ("antcar_lab.worlds", "the world suite: families, roles, seeds; --render draws them"),
    "bench": ("antcar_lab.bench", "benchmark the MB model and the renderer (JSON)"),
    "bench-loop": ("antcar_lab.bench_loop", "benchmark the closed loop over Zenoh (JSON)"),
    "bench-hop": ("antcar_lab.bench_hop", "one message through the router per zenoh transport "
                  "setting, and a cold decode (JSON)"),
    "bench-one-core": ("antcar_lab.bench_one_core", "the lockstep loop pinned to one core for "
                       "each N x r: which hold the paper's 8 Hz (JSON)"),
    "loadtest": ("antcar_lab.loadtest.cli", "simulated robots against the mushroom service, "
                 "through Locust (JSON, sweep)"),
    "up": ("antcar_lab.up", "start a zenoh router and the four services (no Docker)"),
    "secure": ("antcar_lab.secure", "the secure bus profile: CA, certificates, credentials, ACL"),
    "faults": ("antcar_lab.faults", "fault scenarios against a real stack, with figures (JSON)"),
    "soak": ("antcar_lab.soak", "the stack at N times its message rate: RSS and loop latency "
             "over time (JSON)"),
    "record": ("antcar_lab.record", "record every topic of a robot into an MCAP file"),
    "replay": ("antcar_lab.replay", "republish an MCAP recording onto the bus"),
    "relearn": ("antcar_lab.relearn", "re-run learning and homing offline on a recording with "
                "another config, compared with the recorded run"),
    "monitor": ("antcar_lab.monitor", "a live view of a running robot in the browser"),
}
