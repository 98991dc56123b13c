"""The closed-loop figures of Experiments 2-4 are written from a results dict, and show what
they claim: the homing frame holds every release cross, the catching-area histogram counts
the homing poses (per m², summing back to the share within the frame)."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest

from antcar_lab import plots

NEST = (10.0, 20.0)


def run(start_m: float, bearing: float, reached: bool, steps: int = 80) -> dict:
    """A straight track from a release `start_m` out, towards the nest or (not reached) away."""
    release = (NEST[0] + start_m * math.cos(bearing), NEST[1] + start_m * math.sin(bearing))
    end_m = 0.2 if reached else 3 * start_m
    r = np.linspace(start_m, end_m, steps)
    x, y = NEST[0] + r * math.cos(bearing), NEST[1] + r * math.sin(bearing)
    t = np.arange(steps) * 0.125
    speed = np.where(t < 5.0, 0.4, 0.0)
    nest_unfamiliarity = [None if i % 7 == 0 else round(min(1.0, 0.05 + 0.1 * d), 4)
                          for i, d in enumerate(r)]  # every 7th pose unanswered
    return {"release": {"x": release[0], "y": release[1], "yaw": 0.0},
            "metrics": {"reached": reached, "start_m": start_m},
            "track": {"t": t.tolist(), "x": x.tolist(), "y": y.tolist(),
                      "speed": speed.tolist(), "nest_unfamiliarity": nest_unfamiliarity}}


def results(stop_speed: float | None) -> dict:
    angles = np.linspace(0, 2 * np.pi, 60)
    walk = {"path": np.column_stack([NEST[0] + 3 * np.cos(angles),
                                     NEST[1] + 3 * np.sin(angles)]).tolist()}
    views = [{"x": x, "y": y, "yaw": 0.0, "label": label}
             for (x, y), label in zip(walk["path"], ["left", "right", "nest"] * 20, strict=True)]
    return {"setup": {"nest": list(NEST),
                      "homing_rules": {"success_m": 1.0, "stop_speed_mps": stop_speed}},
            "learning": {"walks": [walk], "views": views},
            "runs": [run(4.0, 0.3, True), run(8.0, 2.0, True), run(6.0, -1.5, False)]}


@pytest.mark.parametrize("stop_speed, names", [
    (None, ["learning_walk.png", "homing.png", "homing_polar.png"]),
    (0.05, ["learning_walk.png", "homing.png", "homing_polar.png", "speed.png",
            "nest_unfamiliarity.png"])])
def test_closed_loop_figures_are_written(tmp_path, stop_speed, names):
    assert plots.closed_loop_figures(results(stop_speed), tmp_path) == names
    assert all((tmp_path / name).stat().st_size > 5000 for name in names)


def test_homing_frame_holds_every_release_and_counts_the_tracks_that_leave():
    data = results(None)
    fig, ax = plt.subplots()
    plots.plot_homing_tracks(ax, data["runs"], NEST, 1.0, data["learning"]["walks"])
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    for r in data["runs"]:
        assert x0 < r["release"]["x"] < x1 and y0 < r["release"]["y"] < y1
    assert "1 leave the frame" in ax.get_title()  # the 6 m run drives out to 18 m
    assert "ran into the world" not in ax.get_title()
    plt.close(fig)


def test_a_contact_is_marked_where_it_was_and_counted_in_the_title():
    data = results(None)
    hit = data["runs"][2]
    hit["metrics"]["contact"] = {"t_s": 2.0, "x": hit["track"]["x"][16], "y": hit["track"]["y"][16],
                                 "distance_m": 7.0}
    fig, ax = plt.subplots()
    plots.plot_homing_tracks(ax, data["runs"], NEST, 1.0)
    marks = [line for line in ax.get_lines() if line.get_marker() == "s"]
    assert len(marks) == 1
    assert (marks[0].get_xdata()[0], marks[0].get_ydata()[0]) == (hit["track"]["x"][16],
                                                                  hit["track"]["y"][16])
    assert "1 ran into the world" in ax.get_title()
    plt.close(fig)


def test_catching_area_histogram_holds_the_homing_poses_within_the_frame():
    data = results(None)
    fig = plt.figure()
    density = plots.plot_polar_positions(fig.add_subplot(projection="polar"), data["runs"], NEST)
    plt.close(fig)
    frame = plots.homing_frame_m(data["runs"], NEST)
    assert frame == pytest.approx(1.25 * 8.0)
    theta = np.linspace(-np.pi, np.pi, density.shape[0] + 1)
    r = np.linspace(0.0, frame, density.shape[1] + 1)
    area = np.diff(theta)[:, None] * np.diff(r ** 2)[None, :] / 2
    distances = np.concatenate([np.hypot(np.array(run["track"]["x"]) - NEST[0],
                                         np.array(run["track"]["y"]) - NEST[1])
                                for run in data["runs"]])
    assert (density * area).sum() == pytest.approx(np.mean(distances <= frame))


def test_nest_unfamiliarity_figure_shows_the_band_means_and_the_fitted_levels():
    data = results(0.05)
    data["learning"]["throttle_calibration"] = {"fitted": True, "far_low": 0.2,
                                                "near_high": 0.07}
    fig, ax = plt.subplots()
    plots.plot_nest_unfamiliarity(ax, [data])
    distance, value = [], []
    for r in data["runs"]:
        for x, y, u in zip(r["track"]["x"], r["track"]["y"], r["track"]["nest_unfamiliarity"],
                           strict=True):
            if u is not None:
                distance.append(math.hypot(x - NEST[0], y - NEST[1]))
                value.append(u)
    band = np.floor(np.array(distance) / 0.5)
    means = [np.mean(np.array(value)[band == b]) for b in np.unique(band)]
    mean_line, *levels = ax.lines
    assert mean_line.get_ydata() == pytest.approx(means)
    assert [line.get_ydata()[0] for line in levels] == [0.2, 0.07]
    plt.close(fig)
    # Several seeds pooled in one panel: no single fitted level to draw.
    fig, ax = plt.subplots()
    plots.plot_nest_unfamiliarity(ax, [data, results(0.05)])
    assert len(ax.lines) == 1
    plt.close(fig)
