"""`antcar relearn`: learning and the homing decisions re-run offline on a recording.

    antcar relearn run.mcap --set mushroom.n_kc=50000 --out out/relearn

A fresh mushroom service (its own router, a new memory under `--out`, the config file with the
`--set` values) is fed the recorded views, home vectors and mushroom controls in lockstep
(antcar_lab.replay), so it learns the same learning walk and answers the same homing views as
the recorded run did, under the new configuration. The recorded run's config is not in the
recording: give `--config`/`--set` for everything that differs from config/antcar.toml besides
what is being tried (with none, a deterministic run is reproduced exactly).

Compared, step by step, with the recorded MBStates (`DIR/relearn.json`, printed):
- steering agreement on the recorded homing views: the share of steps whose steering turns the
  same way (left, right, or straight within `STRAIGHT`), and the mean absolute difference;
- the five MBON unfamiliarities: mean absolute difference and correlation per MBON;
- the learned views per label.
Plots: `familiarity.png` (each MBON's trace, recorded and re-run) and `steering.png`.

`--render` (a recording of the simulated robot) replays the recorded poses instead of the
views, to a simulated camera beside the mushroom, so camera and optic-lobe settings
(`--set camera.normalisation='"none"'`) are re-run too; the world is the config's, as it was
for the recorded run. `--raw` (a recording with the camera's raw frames, `[camera.raw]`) runs
the optic lobes of the configuration on the recorded frames instead (antcar_lab.raw_views), so
optic-lobe settings are re-run on a recording of the real robot too.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from pathlib import Path

import numpy as np

from antcar import config as antcar_config
from antcar.bus import Bus
from antcar.files import fresh_run_state, output_folder, write_atomically
from antcar.messages import LABELS, MBON_NAMES, MBState, Pose, Thumbnail
from antcar_lab.raw_views import views_from_frames
from antcar_lab.recording import RecordingError
from antcar_lab.replay import Replayer, add_replay_arguments, load, topic_name
from antcar_lab.stack import Stack, StackError, override_strings

INPUTS = ("thumbnail", "home_vector", "mushroom_control")
# With --render: the simulated camera renders the views again from the recorded poses.
RENDER_INPUTS = ("pose", "home_vector", "mushroom_control")
STRAIGHT = 0.02  # |steering| below this counts as going straight


class States:
    """The newest MBState of each lockstep step (thread-safe)."""

    def __init__(self):
        self.by_step: dict[int, MBState] = {}
        self._lock = threading.Lock()

    def add(self, state: MBState) -> None:
        if state.step >= 0:
            with self._lock:
                self.by_step[state.step] = state

    def snapshot(self) -> dict[int, MBState]:
        with self._lock:
            return dict(self.by_step)


def turn(steering: np.ndarray) -> np.ndarray:
    """-1 right, 0 straight, +1 left."""
    return np.where(np.abs(steering) < STRAIGHT, 0, np.sign(steering))


def compare(recorded: dict[int, MBState], rerun: dict[int, MBState]) -> dict:
    """The re-run's answers beside the recorded ones, on the steps both have."""
    steps = sorted(set(recorded) & set(rerun))
    if not steps:
        raise ValueError("the recording and the re-run have no lockstep step in common")
    old = [recorded[s] for s in steps]
    new = [rerun[s] for s in steps]
    homing = np.array([s.mode == "home" for s in old])
    steer_old = np.array([s.steering for s in old])
    steer_new = np.array([s.steering for s in new])
    unf_old = np.array([s.unfamiliarity for s in old], dtype=float)
    unf_new = np.array([s.unfamiliarity for s in new], dtype=float)
    result = {"steps_compared": len(steps),
              "steps_missing_in_rerun": len(set(recorded) - set(rerun)),
              "homing_steps": int(homing.sum())}
    if homing.any():
        result["steering"] = {
            "agreement": float(np.mean(turn(steer_old[homing]) == turn(steer_new[homing]))),
            "mean_abs_difference": float(np.mean(np.abs(steer_old - steer_new)[homing])),
        }
    result["unfamiliarity"] = {
        name: {"mean_abs_difference": float(np.mean(np.abs(unf_old[:, i] - unf_new[:, i]))),
               "correlation": _correlation(unf_old[:, i], unf_new[:, i])}
        for i, name in enumerate(MBON_NAMES)}
    result["learned_views"] = {
        "recorded": {label: sum(s.learned == label for s in old) for label in LABELS[:3]},
        "rerun": {label: sum(s.learned == label for s in new) for label in LABELS[:3]}}
    return result


def _correlation(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson's r, or None where either trace is constant (r undefined)."""
    if a.std() == 0 or b.std() == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def plot(recorded: dict[int, MBState], rerun: dict[int, MBState], out: Path,
         label: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = sorted(set(recorded) & set(rerun))
    fig, axes = plt.subplots(len(MBON_NAMES), 1, figsize=(10, 9), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, MBON_NAMES, strict=True)):
        ax.plot(steps, [recorded[s].unfamiliarity[i] for s in steps], lw=1, label="recorded")
        ax.plot(steps, [rerun[s].unfamiliarity[i] for s in steps], lw=1, label=label)
        ax.set_ylabel(f"{name}\nunfamiliarity")
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("lockstep step")
    fig.suptitle("MBON unfamiliarity: recorded run and re-run")
    fig.tight_layout()
    fig.savefig(out / "familiarity.png", dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(10, 3))
    ax.plot(steps, [recorded[s].steering for s in steps], lw=1, label="recorded")
    ax.plot(steps, [rerun[s].steering for s in steps], lw=1, label=label)
    ax.set_xlabel("lockstep step")
    ax.set_ylabel("steering (+ left)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "steering.png", dpi=100)
    plt.close(fig)
    return ["familiarity.png", "steering.png"]


def relearn(path: Path, out: Path, overrides: list[str], config_path: str | None = None,
            allow_truncated: bool = False, render: bool = False, raw: bool = False) -> dict:
    """Re-run the recording through a fresh mushroom (with `render`, a simulated camera and a
    fresh mushroom; with `raw`, the optic lobes on the recorded frames first); writes
    relearn.json and the plots."""
    if render and raw:
        raise ValueError("--render and --raw are two ways to re-run the optic lobes: pick one")
    items = load(path, allow_truncated)
    if render and not any(topic_name(item) == "pose" for item in items):
        raise RecordingError(f"{path}: no poses recorded: --render needs a recording of the "
                             "simulated robot")
    recorded = States()
    if raw:
        items = views_from_frames(items, antcar_config.load(config_path, overrides), path)
    for item in items:
        if topic_name(item) == "mb_state":
            recorded.add(item.message)
    state = fresh_run_state(output_folder(out), "relearn.json")  # a fresh memory every re-run
    settings = [*overrides, *override_strings(
        {"mushroom.memory_path": str((state / "memory.acmb").resolve())})]
    rerun = States()
    services, inputs, view = (["camera", "mushroom"], RENDER_INPUTS, Pose) if render else \
        (["mushroom"], INPUTS, Thumbnail)
    with Stack(settings, robot="relearn", log_dir=out / "logs", config_path=config_path,
               services=services) as stack:
        stack.wait_live(120)
        with Bus("relearn", stack.bus_config()) as bus:
            bus.subscribe("mb_state", MBState, rerun.add)
            replayed = Replayer(bus, rate=None, lockstep=True, topics=inputs,
                                view=view).replay(items)
    results = {"recording": str(path), "overrides": overrides, "rendered": render, "raw": raw,
               "replay": replayed.to_dict(),
               **compare(recorded.snapshot(), rerun.snapshot())}
    label = "re-run: " + (", ".join(overrides) or "same config")
    results["plots"] = plot(recorded.snapshot(), rerun.snapshot(), out, label)
    write_atomically(out / "relearn.json", json.dumps(results, indent=2) + "\n")
    return results


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="an MCAP file from `antcar record`")
    parser.add_argument("--out", type=Path, default=Path("out") / "relearn",
                        help="relearn.json, the plots and the logs go here")
    parser.add_argument("--config", help="TOML config file (default: config/antcar.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="TABLE.KEY=VALUE", help="the config value to try (repeatable)")
    parser.add_argument("--render", action="store_true",
                        help="render the views again from the recorded poses with the simulated "
                             "camera, so camera and optic-lobe settings are re-run too "
                             "(recordings of the simulated robot)")
    parser.add_argument("--raw", action="store_true",
                        help="run the optic lobes on the recorded raw frames, so optic-lobe "
                             "settings are re-run too (recordings with [camera.raw] frames)")
    add_replay_arguments(parser)


def run(args: argparse.Namespace) -> int:
    try:
        results = relearn(args.recording, args.out, args.overrides, args.config,
                          args.allow_truncated, args.render, args.raw)
    except (RecordingError, ValueError, StackError) as exc:
        print(f"antcar relearn: {exc}", file=sys.stderr)
        # 1: the re-run's stack failed once started; 2: a bad recording, option or setting
        return 1 if isinstance(exc, StackError) else 2
    print(json.dumps(results, indent=2))
    return 0
