"""`antcar diagnose-steering` on run folders whose memory was learned from real rendered views
(the scan statistics it uses are tested in test_homing_metrics.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import tomlkit

from antcar.cli import main
from antcar.config import load as load_config
from antcar.config import with_values
from antcar_lab.sim_views import SimViews
from antcar_mushroom import Label, MushroomBody
from antcar_mushroom.memory_file import save
from antcar_mushroom.settings import MushroomSettings


def _run_folder(tmp_path, swap_sides: bool):
    """A run folder: the default config in the field world, and a memory that learned the views
    along a 3 m ring round the nest facing along it, each labelled by the side the nest is on
    (or the wrong side)."""
    nest = (1.0, 2.0)
    config = with_values(load_config(), {"sim.world": "field", "sim.seed": 3,
                                         "sim.nest_x": nest[0], "sim.nest_y": nest[1],
                                         "mushroom.n_kc": 1000})
    views = SimViews(config)
    bearing = np.linspace(0, 2 * math.pi, 48, endpoint=False)
    places = np.asarray(nest) + 3.0 * np.column_stack([np.cos(bearing), np.sin(bearing)])
    turn = np.array([-0.3, 0.0, 0.3])
    poses, labels = [], []
    for (x, y), b in zip(places, bearing, strict=True):
        for side, label in ((1, Label.LEFT), (-1, Label.RIGHT)):  # counter-clockwise: nest left
            if swap_sides:
                label = Label.RIGHT if label == Label.LEFT else Label.LEFT
            for t in turn:
                poses.append([x, y, b + side * math.pi / 2 + t])
                labels.append(int(label))
    settings = MushroomSettings.from_config(config)
    memory = MushroomBody(settings.model.for_views(views.lobes.n_pn, None))
    memory.learn_batch(views.pns(np.array(poses)), np.array(labels))
    run = tmp_path / ("swapped" if swap_sides else "run")
    (run / "state").mkdir(parents=True)
    (run / "config.toml").write_text(tomlkit.dumps(config))
    save(memory, run / "state" / "memory.acmb")
    return run


def test_diagnose_steering_finds_the_learned_ring_turning_cars_home(tmp_path, capsys):
    run = _run_folder(tmp_path, swap_sides=False)
    code = main(["diagnose-steering", str(run), "--distances", "0", "3", "--bearings", "8",
                 "--headings", "24", "--json", "-q"])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    out = run / "diagnose-steering"
    document = json.loads((out / "results.json").read_text())
    assert printed["signals"] == document["signals"]
    assert (out / "steering_field.png").stat().st_size > 10_000
    assert document["distance_m"] == [0.0, 3.0]
    assert document["views_learned"]["left"] == document["views_learned"]["right"] == 144
    assert len(document["places"]) == 9
    ring = document["distance_m"].index(3.0)
    # On the ring it learned, the memory turns most headings towards the nest (random: 0.25).
    assert document["signals"]["as learned"]["catch"][ring] >= 0.6
    for signal in document["signals"].values():  # |mean| <= mean |x| (float32), a real signal
        assert all(abs(b) <= m + 1e-6
                   for b, m in zip(signal["bias"], signal["magnitude"], strict=True))
        assert signal["magnitude"][ring] > 0
    # As many views on each side: balancing them keeps the ring turning cars home.
    assert document["signals"]["sides balanced"]["catch"][ring] >= 0.6


def test_diagnose_steering_with_the_sides_swapped_turns_cars_away(tmp_path, capsys):
    run = _run_folder(tmp_path, swap_sides=True)
    assert main(["diagnose-steering", str(run), "--distances", "3", "--bearings", "8",
                 "--headings", "24", "--out", str(tmp_path / "d"), "-q"]) == 0
    assert "catch, as learned" in capsys.readouterr().out
    document = json.loads((tmp_path / "d" / "results.json").read_text())
    assert document["signals"]["as learned"]["catch"][0] <= 0.2


def test_diagnose_steering_refuses_a_folder_without_a_run(tmp_path, capsys):
    assert main(["diagnose-steering", str(tmp_path), "-q"]) == 2
    assert "no config.toml" in capsys.readouterr().err
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(tomlkit.dumps(load_config()))
    assert main(["diagnose-steering", str(run), "-q"]) == 2
    assert "memory.acmb" in capsys.readouterr().err
    for bad, message in ((["--bearings", "0"], "argument --bearings: 0: give a whole number"),
                         (["--headings", "2"], "argument --headings: 2: give a whole number")):
        with pytest.raises(SystemExit) as refused:  # an argparse error
            main(["diagnose-steering", str(run), *bad, "-q"])
        assert refused.value.code == 2 and message in capsys.readouterr().err
