"""The closed-loop experiment harness: learning walks, releases and homing through the services.

Experiments 2-4 (`antcar exp2|exp3|exp4`) and `antcar demo` are each a `Protocol` run by this
one harness; each experiment has the paper's scale by default and `--quick`, about a third of
it (docs/closed_loop.md has the table). Everything goes over Zenoh between the separate
service processes (sim drive, sim camera, sim pi, mushroom), as an operator would drive the
robot:

1. **Stack.** `Stack` starts a router and the four services with the experiment's config
   (`--world`, `--seed`, a fresh memory file under `--out`), or `--attach` joins a stack that
   is already running (the Docker compose `mission` container) and takes its `[sim]` world and
   nest from the shared config file.
2. **Learning.** Each `LearningWalk` is a scripted teleop walk from `antcar_drive.teleop`: the
   mushroom is told `set_mode learn` and the walk's label source (`left` / `right`: the
   operator's label for the whole walk, Experiment 2; `pi`: path integration from the pi
   service's home vector, Experiments 3-4; the 360° spin learns nest views). The views it
   learned are read back from `MBState.learned`, placed at the `Pose` of the same stamp.
3. **Homing.** For each release point the car is placed (`set_pose`, simulated drive only)
   with the mushroom idle, then `set_mode home`: from then on only the mushroom steers and sets
   the throttle. The harness only watches the `Pose` stream and ends the run by its `HomingRules`.

The package's modules, one job each:

- `protocol`: what an experiment configures (`Protocol`, `LearningWalk`), the nest, the release
  points and the teleop script of each learning walk;
- `recorder`: the Pose and MBState streams recorded from the bus;
- `harness`: `ClosedLoop` and `run_protocol`, which run a protocol over the bus;
- `cli`: the options every closed-loop command takes and the command itself.

The metrics of a homing run and `HomingRules` are in `antcar_lab.homing_metrics`.
"""
