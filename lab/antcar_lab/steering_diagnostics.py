"""`antcar diagnose-steering`: where a learned memory's steering signal points, place by place,
round the nest of a closed-loop run (why a car homes, circles or drives off).

    antcar exp4 --world seville --seed 15 --out out/exp4-seville-15
    antcar diagnose-steering out/exp4-seville-15

Offline, without the bus, from the run folder an `antcar exp2|exp3|exp4|demo` wrote: its
config.toml (world, nest, optic lobes, steering) and its learned memory (state/memory.acmb, or
`--memory`). At `--bearings` places on each ring of `--distances` round the nest, the views at
`--headings` evenly spaced headings give the raw steering signal of `outputs.steering_signal`
(positive: turn left), as learned (the mushroom service's signal) and with the side MBONs
balanced (`outputs.side_balance`, `[mushroom.steering] balance_sides`). Per place
(`antcar_lab.homing_metrics`):

- **catch**: the share of starting headings from which turning the way the signal says ends
  within 45 degrees of the nest direction (1: every heading; 0.25 is what a random heading
  would give);
- **stable headings**: how many headings the signal holds a car at;
- **bias**: the signal's mean over headings, a turn asked for whatever the heading (a lopsided
  walk's side reads as more familiar everywhere, and its cars circle), and its **magnitude**,
  the mean |signal| (what the gain multiplies);
- the side MBONs' mean **unfamiliarity** (how lost the place looks to the memory), and the AUC
  of "views within `NEAR_M` are more familiar than views at the farthest ring".

Writes results.json and steering_field.png (the stable headings on a map, and catch against
distance) to --out (default: RUN/diagnose-steering).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from antcar.cli_types import number, whole_number
from antcar.files import output_folder
from antcar_lab import homing_metrics
from antcar_lab.nest_familiarity import separation_auc
from antcar_mushroom.outputs import SIDE_MBONS

DISTANCES_M = (1.0, 2.0, 4.0, 6.0, 8.0, 12.0)
BEARINGS = 12
HEADINGS = 36
CATCH_TOLERANCE_DEG = 45.0
CLEARANCE_M = 0.3
NEAR_M = 4.0


def place_poses(nest: tuple[float, float], distances, bearings: int, n_headings: int,
                is_clear) -> tuple[np.ndarray, np.ndarray]:
    """The clear places (P, 2) round the nest, `bearings` per ring (one at distance 0), and the
    (P * n_headings, 3) poses of their heading sweeps, place by place."""
    places = []
    for distance in distances:
        count = 1 if distance == 0 else bearings
        angle = np.linspace(0.0, 2 * math.pi, count, endpoint=False)
        places.append(np.asarray(nest, float) + distance * np.column_stack(
            [np.cos(angle), np.sin(angle)]))
    places = np.concatenate(places)
    places = places[is_clear(places)]
    yaw = homing_metrics.scan_headings(n_headings)
    poses = np.column_stack([np.repeat(places, n_headings, axis=0),
                             np.tile(yaw, len(places))])
    return places, poses


def signals(unfamiliarity: np.ndarray, mean_weight: np.ndarray) -> dict[str, np.ndarray]:
    """The raw steering signal (..., ) of unfamiliarities (..., 5), as learned and balanced."""
    from antcar_mushroom.outputs import side_balance, steering_signal

    return {"as learned": steering_signal(unfamiliarity),
            "sides balanced": steering_signal(unfamiliarity * side_balance(mean_weight))}


def summarise(places: np.ndarray, nest, unfamiliarity: np.ndarray, mean_weight: np.ndarray,
              distances) -> dict:
    """Per signal and ring: catch, stable headings, bias; the side MBONs' unfamiliarity per
    ring. `unfamiliarity` is (P, H, 5), a heading sweep per place."""
    offset = places - np.asarray(nest, float)
    at = np.round(np.hypot(*offset.T), 6)
    home = np.arctan2(-offset[:, 1], -offset[:, 0])
    tolerance = math.radians(CATCH_TOLERANCE_DEG)
    on_ring = {float(d): at == round(float(d), 6) for d in distances}
    on_ring = {d: mask for d, mask in on_ring.items() if mask.any()}
    rings = list(on_ring)
    document = {"distance_m": rings, "places": [
        {"x": float(x), "y": float(y), "distance_m": float(d)}
        for (x, y), d in zip(places, at, strict=True)], "signals": {}}
    for name, signal in signals(unfamiliarity, mean_weight).items():
        stable = [[direction for direction, _, _ in homing_metrics.stable_crossings(s)]
                  for s in signal]
        catch = np.array([homing_metrics.catch(s, h, tolerance)
                          for s, h in zip(signal, home, strict=True)])
        n_stable = np.array([len(headings) for headings in stable])
        bias = np.array([float(np.mean(s)) for s in signal])  # each sweep's float32 mean
        magnitude = np.abs(signal).mean(axis=-1)
        document["signals"][name] = {
            "catch": [float(catch[on_ring[d]].mean()) for d in rings],
            "stable_headings": [float(n_stable[on_ring[d]].mean()) for d in rings],
            "bias": [float(bias[on_ring[d]].mean()) for d in rings],
            "magnitude": [float(magnitude[on_ring[d]].mean()) for d in rings],
            "catch_all": float(catch.mean()),
        }
        for place, headings in zip(document["places"], stable, strict=True):
            place[name] = [round(h, 4) for h in headings]
    side = unfamiliarity[..., SIDE_MBONS].mean(axis=-1)  # (P, H)
    document["side_unfamiliarity"] = [float(side[on_ring[d]].mean()) for d in rings]
    farthest = max(rings)
    near, far = side[at <= NEAR_M].ravel(), side[on_ring[farthest]].ravel()
    document["lost_auc"] = (separation_auc(near, far) if len(near) and len(far) and
                            farthest > NEAR_M else None)
    return document


def diagnose(run_dir: Path, memory_path: Path | None, distances, bearings: int,
             n_headings: int, show_progress: bool) -> dict:
    from antcar.config import load
    from antcar.sim_settings import sim_settings
    from antcar_lab.sim_views import SimViews
    from antcar_mushroom import memory_file

    started = time.perf_counter()
    config_path = run_dir / "config.toml"
    if not config_path.exists():
        raise ValueError(f"{run_dir} has no config.toml: give the folder an antcar exp2, exp3, "
                         "exp4 or demo run wrote (--out)")
    config = load(config_path)
    memory_path = memory_path or run_dir / "state" / "memory.acmb"
    memory = memory_file.load(memory_path)
    sim = sim_settings(config)
    nest = (sim.nest_x, sim.nest_y)
    views = SimViews(config)
    places, poses = place_poses(nest, distances, bearings, n_headings,
                                lambda p: views.world.clearance(p) >= CLEARANCE_M)
    if not len(places):
        raise ValueError(f"no clear place round the nest {nest} at {list(distances)} m")
    unfamiliarity = memory.unfamiliarity_batch(views.pns(poses, show_progress))
    unfamiliarity = unfamiliarity.reshape(len(places), n_headings, -1)
    mean_weight = memory.weights.mean(axis=1)
    return {"command": "diagnose-steering", "run": str(run_dir), "memory": str(memory_path),
            "world": sim.world_file or sim.world, "seed": sim.seed, "nest": list(nest),
            "views_learned": {label.name.lower(): n for label, n in memory.n_views.items()},
            "mean_weight": [round(float(w), 4) for w in mean_weight],
            "headings": n_headings, "catch_tolerance_deg": CATCH_TOLERANCE_DEG,
            "near_m": NEAR_M,
            **summarise(places, nest, unfamiliarity, mean_weight, distances),
            "wall_seconds": round(time.perf_counter() - started, 2)}


def summary_text(document: dict) -> str:
    lines = [f"{document['world']} seed {document['seed']}, nest ({document['nest'][0]:.2f}, "
             f"{document['nest'][1]:.2f}), views learned {document['views_learned']}",
             "  distance (m)         " + " ".join(f"{d:6g}" for d in document["distance_m"])]
    for name, s in document["signals"].items():
        lines.append(f"  catch, {name:14s}" + " ".join(f"{c:6.2f}" for c in s["catch"])
                     + f"   (all places {s['catch_all']:.2f}; random 0.25)")
        lines.append(f"  bias, {name:15s}" + " ".join(f"{b:+6.3f}" for b in s["bias"]))
    lines.append("  side unfamiliarity   " + " ".join(
        f"{u:6.3f}" for u in document["side_unfamiliarity"]))
    if document["lost_auc"] is not None:
        lines.append(f"  near (<= {document['near_m']:g} m) vs farthest ring, side "
                     f"unfamiliarity AUC {document['lost_auc']:.2f}")
    return "\n".join(lines)


def figure(document: dict, out: Path) -> str:
    """steering_field.png: each place's stable headings as arrows (as learned), and catch
    against distance for both signals."""
    import matplotlib.pyplot as plt

    from antcar_lab.plots import NEST_STYLE, save_figure

    fig, (ax_map, ax_catch) = plt.subplots(1, 2, figsize=(11, 5))
    scale = 0.07 * max(document["distance_m"])  # arrow length: readable on the whole map
    for place in document["places"]:
        home = math.atan2(document["nest"][1] - place["y"], document["nest"][0] - place["x"])
        for h in place["as learned"]:
            good = homing_metrics.angular_error(h, home) <= math.radians(CATCH_TOLERANCE_DEG)
            ax_map.arrow(place["x"], place["y"], scale * math.cos(h), scale * math.sin(h),
                         width=scale * 0.08, color="tab:green" if good else "tab:red",
                         length_includes_head=True)
        if not place["as learned"]:
            ax_map.plot(place["x"], place["y"], "o", color="tab:red", markersize=3)
    ax_map.plot(*document["nest"], linestyle="none", **NEST_STYLE)
    ax_map.set_aspect("equal")
    ax_map.set_title("stable headings, as learned (green: within 45 deg of the nest; "
                     "dot: none)", fontsize=8)
    ax_map.set_xlabel("x (m)")
    ax_map.set_ylabel("y (m)")
    for name, s in document["signals"].items():
        ax_catch.plot(document["distance_m"], s["catch"], marker="o", label=name)
    ax_catch.axhline(CATCH_TOLERANCE_DEG * 2 / 360, color="grey", linestyle=":",
                     label="random heading")
    ax_catch.set_ylim(0, 1)
    ax_catch.set_xlabel("distance from the nest (m)")
    ax_catch.set_ylabel("catch: share of headings that turn towards the nest")
    ax_catch.set_title(f"{document['world']} seed {document['seed']}", fontsize=9)
    ax_catch.legend(fontsize=8)
    return save_figure(fig, out / "steering_field.png")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from antcar_lab.results_json import add_diagnosis_arguments

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "Writes results.json and steering_field.png. docs/closed_loop.md, Experiment 4."
    parser.add_argument("run", type=Path, help="a run folder of antcar exp2, exp3, exp4 or demo")
    parser.add_argument("--memory", type=Path,
                        help="memory file (default: RUN/state/memory.acmb)")
    parser.add_argument("--distances", type=number(at_least=0), nargs="+",
                        default=list(DISTANCES_M), metavar="M",
                        help="rings round the nest (default "
                             f"{' '.join(f'{d:g}' for d in DISTANCES_M)})")
    parser.add_argument("--bearings", type=whole_number(1, 360), default=BEARINGS,
                        help=f"places per ring (default {BEARINGS})")
    parser.add_argument("--headings", type=whole_number(3, 360), default=HEADINGS,
                        help=f"headings per place (default {HEADINGS})")
    parser.add_argument("--out", type=Path, help="default: RUN/diagnose-steering")
    add_diagnosis_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from antcar.config import ConfigError
    from antcar_lab.results_json import write_diagnosis

    try:
        if not args.run.is_dir():
            raise ValueError(f"{args.run}: no such run folder")
        output_folder(args.out or args.run / "diagnose-steering")  # before the work
        document = diagnose(args.run, args.memory, sorted(set(args.distances)), args.bearings,
                            args.headings, not args.quiet)
    except (ConfigError, ValueError, OSError) as error:  # a bad memory file: a ValueError
        print(f"antcar diagnose-steering: {error}", file=sys.stderr)
        return 2
    return write_diagnosis(document, args.out or args.run / "diagnose-steering", figure,
                           summary_text, args.json)
