"""Figures of the experiments (matplotlib, headless: the Agg backend).

Closed loop (Experiments 2-4, `antcar demo`), from a results dict of `antcar_lab.closed_loop`:

- `plot_learning_walk`: the learning walks, each learned view coloured by its label: left
  (nest on the left) orange, right yellow, nest blue, as in the paper's figures;
- `plot_homing_tracks`: the homing trajectories, each from its release cross, over the
  learning walks (grey), with the 1 m success circle round the nest; framed on the releases,
  so a track that drives far away leaves the frame (the title counts them);
- `plot_polar_positions`: where the car spent its homing time, as a polar histogram of
  (bearing, distance) from the nest out to a little beyond the farthest release, per m² so
  that the cells near the nest, small, are comparable with the outer ones (the paper's
  "catching area"), the release points as crosses;
- `plot_speed`: speed over time of each homing run (Experiment 4's stopping at the nest);
- `plot_nest_unfamiliarity`: the nest MBON's unfamiliarity at every homing pose against its
  distance from the nest, with the mean per 0.5 m band and, where the throttle curve was
  fitted from the learning walk, the two levels it was fitted between (Experiment 4: whether
  the nest MBON can tell the nest from a metre away);
- `closed_loop_figures`: all of them as PNG files in a folder.

Experiment 1 (`antcar exp1`), from the per-nest results of `antcar_lab.exp1_evaluation.evaluate`:

- `plot_bearing_map`: the estimated homing direction at every test position as an arrow
  coloured by its angular error, over the learning walk (paper Fig. 2B);
- `plot_stream`: streamlines of the same direction field (paper Fig. 2C);
- `plot_error_vs_distance`: every position's error against its distance from the nest, with
  the per-band mean and sd and the 90 degree chance level;
- `exp1_figures`: the three as PNG files in a folder.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)
import numpy as np  # noqa: E402

LABEL_COLORS = {"left": "tab:orange", "right": "gold", "nest": "tab:blue"}
NEST_STYLE = {"marker": "*", "color": "black", "markersize": 14, "zorder": 5}


def save_figure(fig, path: Path) -> str:
    """Write `fig` as a PNG at `path`, close it, return the file name."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path.name


def _nest_and_circle(ax, nest, radius: float) -> None:
    ax.plot(*nest, linestyle="none", label="nest", **NEST_STYLE)
    ax.add_patch(plt.Circle(nest, radius, fill=False, linestyle="--", color="grey"))


def plot_learning_walk(ax, walks: list[dict], views: list[dict], nest) -> None:
    for walk in walks:
        path = np.asarray(walk["path"]).reshape(-1, 2)
        ax.plot(path[:, 0], path[:, 1], color="lightgrey", linewidth=0.8, zorder=1)
    for label, color in LABEL_COLORS.items():
        xy = np.array([(v["x"], v["y"]) for v in views if v["label"] == label]).reshape(-1, 2)
        if len(xy):
            ax.scatter(xy[:, 0], xy[:, 1], s=6, color=color, label=f"{label} ({len(xy)})",
                       zorder=2)
    ax.plot(*nest, linestyle="none", **NEST_STYLE)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("learned views")
    ax.legend(loc="upper right", fontsize=8)


def homing_frame_m(runs: list[dict], nest) -> float:
    """Half the side of the homing figures' frame: a quarter beyond the farthest release."""
    farthest = max(math.hypot(r["release"]["x"] - nest[0], r["release"]["y"] - nest[1])
                   for r in runs)
    return 1.25 * max(farthest, 1.0)


def plot_homing_tracks(ax, runs: list[dict], nest, success_m: float,
                       walks: list[dict] = ()) -> None:
    for walk in walks:
        path = np.asarray(walk["path"]).reshape(-1, 2)
        ax.plot(path[:, 0], path[:, 1], color="lightgrey", linewidth=0.6, zorder=1)
    frame = homing_frame_m(runs, nest)
    outside = 0
    for i, run in enumerate(runs):
        track, release = run["track"], run["release"]
        color = f"C{i % 10}"
        x, y = np.asarray(track["x"]), np.asarray(track["y"])
        ax.plot(x, y, color=color, linewidth=1.0, zorder=2)
        ax.plot(release["x"], release["y"], marker="x", color=color, markersize=9, mew=2,
                zorder=3)
        outside += bool(np.any(np.maximum(abs(x - nest[0]), abs(y - nest[1])) > frame))
        contact = run["metrics"].get("contact")
        if contact is not None:
            ax.plot(contact["x"], contact["y"], marker="s", color="black", markersize=7,
                    zorder=4)
    _nest_and_circle(ax, nest, success_m)
    ax.set_xlim(nest[0] - frame, nest[0] + frame)
    ax.set_ylim(nest[1] - frame, nest[1] + frame)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    reached = sum(r["metrics"]["reached"] for r in runs)
    title = f"homing: {reached}/{len(runs)} within {success_m:g} m"
    if outside:
        title += f" ({outside} leave the frame)"
    contacts = sum(r["metrics"].get("contact") is not None for r in runs)
    if contacts:
        title += f"\n{contacts} ran into the world (■)"
    ax.set_title(title)


def plot_polar_positions(ax, runs: list[dict], nest) -> np.ndarray:
    """The polar histogram; returns each cell's share of all homing poses per m² (bearing x
    distance); the poses beyond the frame are counted in the title only."""
    x = np.concatenate([run["track"]["x"] for run in runs])
    y = np.concatenate([run["track"]["y"] for run in runs])
    bearing = np.arctan2(y - nest[1], x - nest[0])
    distance = np.hypot(x - nest[0], y - nest[1])
    r_max = homing_frame_m(runs, nest)
    theta_edges = np.linspace(-np.pi, np.pi, 25)  # 15° sectors
    r_edges = np.linspace(0.0, r_max, 13)
    counts, _, _ = np.histogram2d(bearing, distance, bins=[theta_edges, r_edges])
    cell_m2 = np.diff(theta_edges)[:, None] * np.diff(r_edges ** 2)[None, :] / 2
    density = counts / max(len(distance), 1) / cell_m2
    mesh = ax.pcolormesh(theta_edges, r_edges, np.ma.masked_equal(density, 0.0).T,
                         cmap="viridis", norm=matplotlib.colors.LogNorm(), shading="flat")
    ax.get_figure().colorbar(mesh, ax=ax, shrink=0.7, pad=0.1,
                             label="share of homing poses per m²")
    for run in runs:
        dx, dy = run["release"]["x"] - nest[0], run["release"]["y"] - nest[1]
        ax.plot(math.atan2(dy, dx), math.hypot(dx, dy), marker="x", color="red", markersize=7,
                mew=1.5)
    ax.set_ylim(0.0, r_max)
    beyond = float(np.mean(distance > r_max)) if len(distance) else 0.0
    ax.set_title(f"positions during homing (distance from the nest, m; {beyond:.0%} beyond "
                 f"{r_max:.1f} m)", fontsize=9)
    return density


def plot_speed(ax, runs: list[dict], stop_speed: float | None) -> None:
    for i, run in enumerate(runs):
        ax.plot(run["track"]["t"], run["track"]["speed"], color=f"C{i % 10}",
                label=f"release {i + 1} ({run['metrics']['start_m']:.1f} m)")
    if stop_speed is not None:
        ax.axhline(stop_speed, color="grey", linestyle="--", linewidth=0.8, label="stop")
    ax.set_xlabel("time since release (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_title("speed during homing")
    ax.legend(fontsize=8)


def plot_nest_unfamiliarity(ax, experiments: list[dict], title: str = "") -> None:
    """The nest MBON's unfamiliarity at every homing pose of `experiments` (results dicts, each
    with its own nest) against the distance from that nest, out to 1.5 times the farthest
    release (a run that drives off would stretch the axis over what does not matter here)."""
    from antcar_lab.mb_statistics import binned_means

    pooled_d, pooled_u = [np.zeros(0)], [np.zeros(0)]
    for results in experiments:
        nest = results["setup"]["nest"]
        for i, run in enumerate(results["runs"]):
            track = run["track"]
            u = np.array(track["nest_unfamiliarity"], dtype=float)  # None (unanswered): NaN
            answered = ~np.isnan(u)
            d = np.hypot(np.asarray(track["x"]) - nest[0], np.asarray(track["y"]) - nest[1])
            ax.scatter(d[answered], u[answered], s=3, alpha=0.3, color=f"C{i % 10}")
            pooled_d.append(d[answered])
            pooled_u.append(u[answered])
    distance, unfamiliarity = np.concatenate(pooled_d), np.concatenate(pooled_u)
    if distance.size:
        bands = binned_means(distance, unfamiliarity, 0.5)
        ax.plot(bands["centre_m"], bands["mean"], color="black", label="mean per 0.5 m")
    calibration = experiments[0]["learning"].get("throttle_calibration") \
        if len(experiments) == 1 else None
    if calibration and calibration.get("fitted"):
        ax.axhline(calibration["far_low"], color="tab:green", linestyle="--", linewidth=0.8,
                   label="full speed above (walk views 1-2 m out)")
        ax.axhline(calibration["near_high"], color="tab:red", linestyle="--", linewidth=0.8,
                   label="stop below (walk views at the nest)")
    farthest = max(run["metrics"]["start_m"] for results in experiments
                   for run in results["runs"])
    ax.set_xlim(0.0, 1.5 * farthest)
    ax.set_xlabel("distance from the nest (m)")
    ax.set_ylabel("nest MBON unfamiliarity")
    ax.set_ylim(0.0, 1.0)
    ax.set_title(title or "the nest MBON during homing", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")


def nest_unfamiliarity_by_family(experiments: dict[str, list[dict]], path: Path) -> str:
    """One `plot_nest_unfamiliarity` panel per world family (its seeds pooled), as a PNG."""
    fig, axes = plt.subplots(1, len(experiments), figsize=(3.4 * len(experiments), 3.4),
                             sharey=True, squeeze=False)
    for ax, (name, results) in zip(axes[0], experiments.items(), strict=True):
        plot_nest_unfamiliarity(ax, results, f"{name} ({len(results)} seed(s))")
    return save_figure(fig, path)


def closed_loop_figures(results: dict, out: str | Path) -> list[str]:
    """Write the closed-loop figures of `results` to `out`; returns the file names."""
    out = Path(out)
    nest = tuple(results["setup"]["nest"])
    rules = results["setup"]["homing_rules"]
    runs = results["runs"]
    names: list[str] = []

    def save(fig, name: str) -> None:
        names.append(save_figure(fig, out / name))

    fig, ax = plt.subplots(figsize=(6, 6))
    plot_learning_walk(ax, results["learning"]["walks"], results["learning"]["views"], nest)
    save(fig, "learning_walk.png")
    fig, ax = plt.subplots(figsize=(6, 6))
    plot_homing_tracks(ax, runs, nest, rules["success_m"], results["learning"]["walks"])
    save(fig, "homing.png")
    fig = plt.figure(figsize=(6, 5))
    plot_polar_positions(fig.add_subplot(projection="polar"), runs, nest)
    save(fig, "homing_polar.png")
    if rules.get("stop_speed_mps") is not None:
        fig, ax = plt.subplots(figsize=(7, 4))
        plot_speed(ax, runs, rules["stop_speed_mps"])
        save(fig, "speed.png")
        fig, ax = plt.subplots(figsize=(7, 4))
        plot_nest_unfamiliarity(ax, [results])
        save(fig, "nest_unfamiliarity.png")
    return names


def plot_bearing_map(ax, result: dict, inner_half: float, walk_radius: float) -> None:
    """Quiver of one nest's estimated homing directions (nest at the origin)."""
    offsets = result["offsets"]
    estimate = result["zero_crossing"]
    found = np.isfinite(estimate)
    walk = result.get("walk_offsets")
    if walk is not None:
        for name, colour in LABEL_COLORS.items():
            mine = result["walk_labels"] == ("left", "right", "nest").index(name)
            ax.plot(walk[mine, 0], walk[mine, 1], ".", markersize=1.5, color=colour, alpha=0.6)
    quiver = ax.quiver(offsets[found, 0], offsets[found, 1], np.cos(estimate[found]),
                       np.sin(estimate[found]), np.degrees(result["error"][found]),
                       cmap="viridis_r", clim=(0, 180), scale=30, width=0.004)
    ax.plot(offsets[~found, 0], offsets[~found, 1], "x", color="grey", markersize=4,
            label="no stable crossing")
    ax.get_figure().colorbar(quiver, ax=ax, label="angular error (deg)", shrink=0.8)
    ax.add_patch(plt.Rectangle((-inner_half, -inner_half), 2 * inner_half, 2 * inner_half,
                               fill=False, linestyle="--", color="grey"))
    _nest_and_circle(ax, (0.0, 0.0), walk_radius)
    ax.set_aspect("equal")
    ax.set_xlabel("x from nest (m)")
    ax.set_ylabel("y from nest (m)")
    ax.legend(loc="upper right", fontsize=7)


def plot_stream(ax, result: dict, walk_radius: float) -> None:
    """Streamlines of one nest's direction field on its (regular) test grid."""
    offsets = result["offsets"]
    xs = np.unique(np.round(offsets[:, 0], 6))
    ys = np.unique(np.round(offsets[:, 1], 6))
    u = np.full((len(ys), len(xs)), np.nan)
    v = np.full((len(ys), len(xs)), np.nan)
    col = np.searchsorted(xs, np.round(offsets[:, 0], 6))
    row = np.searchsorted(ys, np.round(offsets[:, 1], 6))
    u[row, col] = np.cos(result["zero_crossing"])
    v[row, col] = np.sin(result["zero_crossing"])
    missing = ~np.isfinite(u)
    ax.streamplot(xs, ys, np.ma.array(np.nan_to_num(u), mask=missing),
                  np.ma.array(np.nan_to_num(v), mask=missing), density=1.4, color="tab:blue",
                  linewidth=0.8, arrowsize=0.8)
    _nest_and_circle(ax, (0.0, 0.0), walk_radius)
    ax.set_aspect("equal")
    ax.set_xlabel("x from nest (m)")
    ax.set_ylabel("y from nest (m)")


def plot_error_vs_distance(ax, per_nest: list[dict], bands: list[dict],
                           walk_radius: float) -> None:
    """Errors of every nest's positions against distance, with the band statistics."""
    distance = np.concatenate([r["distance"] for r in per_nest])
    error = np.degrees(np.concatenate([r["error"] for r in per_nest]))
    ax.plot(distance, error, ".", markersize=2, alpha=0.3, color="tab:grey", label="position")
    centres = [(b["from_m"] + b["to_m"]) / 2 for b in bands if b["n"]]
    ax.errorbar(centres, [b["mean"] for b in bands if b["n"]],
                yerr=[b["sd"] for b in bands if b["n"]], fmt="o-", color="tab:red",
                capsize=3, label="band mean ± sd")
    ax.axhline(90.0, linestyle=":", color="black", label="chance (90°)")
    for multiple in (1, 2):
        ax.axvline(multiple * walk_radius, linestyle="--", color="grey", linewidth=0.8)
    ax.set_xlabel("distance from nest (m); dashed: 1x and 2x walk radius")
    ax.set_ylabel("angular error (deg)")
    ax.set_ylim(0, 180)
    ax.legend(fontsize=7)


def exp1_figures(results: dict, per_nest: list[dict], out: str | Path) -> list[str]:
    """Write Experiment 1's figures (the first nest's maps, all nests' errors) to `out`."""
    out = Path(out)
    config = results["config"]
    radius = config["walk"]["radius_m"] if config["protocol"] == "walk" else config[
        "inner_half_m"]
    model = "perfect memory" if config["model"] == "perfect" else f"MB N={config['n_kc']}"
    title = (f"{results['world']['name']}, {config['protocol']} protocol, {model}, "
             f"r={config['deg_per_px']:g}")
    names: list[str] = []

    def save(fig, name: str) -> None:
        names.append(save_figure(fig, out / name))

    fig, ax = plt.subplots(figsize=(7, 6))
    plot_bearing_map(ax, per_nest[0], config["inner_half_m"], radius)
    ax.set_title(f"homing directions (nest 1): {title}", fontsize=9)
    save(fig, "bearing_map.png")
    fig, ax = plt.subplots(figsize=(6, 6))
    plot_stream(ax, per_nest[0], radius)
    ax.set_title(f"stream plot (nest 1): {title}", fontsize=9)
    save(fig, "stream.png")
    fig, ax = plt.subplots(figsize=(7, 4))
    plot_error_vs_distance(ax, per_nest, results["summary"]["bands"], radius)
    ax.set_title(f"error vs distance, {len(per_nest)} nests: {title}", fontsize=9)
    save(fig, "error_vs_distance.png")
    return names
