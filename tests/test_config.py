"""Configuration files and overrides."""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

import pytest

from antcar.config import (
    Config,
    ConfigError,
    apply_overrides,
    load,
    not_a_setting,
    read_table,
    same_table,
    setting,
    with_values,
)
from antcar.sim_settings import sim_settings
from antcar_camera.settings import camera_settings
from antcar_drive.settings import drive_settings, teleop_settings
from antcar_mushroom.settings import MushroomSettings
from antcar_pi.settings import PiSettings


def test_default_config_loads_with_sim_table():
    config = load()
    assert config["sim"]["dt"] > 0


def test_overrides_are_typed():
    config = apply_overrides({"sim": {"seed": 0}}, ["sim.seed=3", "sim.world=city", "a.b.c=1.5"])
    assert config["sim"] == {"seed": 3, "world": "city"}
    assert config["a"]["b"]["c"] == 1.5


def test_bad_override_and_bad_file(tmp_path):
    with pytest.raises(ConfigError, match="table.key=value"):
        apply_overrides({}, ["nonsense"])
    bad = tmp_path / "bad.toml"
    bad.write_text("[sim\n")
    with pytest.raises(ConfigError, match="bad.toml"):
        load(bad)
    with pytest.raises(ConfigError, match="not found"):
        load(tmp_path / "missing.toml")


def test_a_preset_file_applies_its_values_in_order(tmp_path):
    preset = tmp_path / "preset.toml"
    preset.write_text('[mushroom]\nlearning_rule = "one_shot_depression"\n'
                      '[mushroom.sparsity]\nvalue = 0.02\n')
    base = {"mushroom": {"learning_rule": "partial_depression", "n_kc": 5000,
                         "sparsity": {"mode": "fraction", "value": 0.01}}}
    config = apply_overrides(base, [f"@{preset}", "mushroom.n_kc=100"])
    assert config["mushroom"] == {"learning_rule": "one_shot_depression", "n_kc": 100,
                                  "sparsity": {"mode": "fraction", "value": 0.02}}
    later = apply_overrides(base, [f"@{preset}", "mushroom.learning_rule=x"])
    assert later["mushroom"]["learning_rule"] == "x"  # a later --set wins
    assert base["mushroom"]["learning_rule"] == "partial_depression"  # not changed in place
    with pytest.raises(ConfigError, match="preset file not found"):
        apply_overrides(base, [f"@{tmp_path / 'missing.toml'}"])
    with pytest.raises(ConfigError, match="mushroom is not a table"):
        apply_overrides({"mushroom": 3}, [f"@{preset}"])


def test_the_paper_preset_sets_the_papers_model():
    config = load(None, ["@config/presets/paper.toml"])
    assert config["mushroom"]["learning_rule"] == "one_shot_depression"
    assert config["mushroom"]["pn_adaptation"] == "none"
    assert config["camera"]["normalisation"] == "none"
    assert config["mushroom"]["n_kc"] == load()["mushroom"]["n_kc"]  # the rest is kept


@dataclass(frozen=True)
class Example:
    """Settings exercising every kind of check `read_table` makes."""

    mode: str = setting("fast", choices=("fast", "slow"))
    gain: float = setting(1.0, lo=0.0, hi=2.0)
    rate_hz: float = setting(10.0, above=0)
    count: int = setting(3, lo=1)
    enabled: bool = True
    device: int | str = setting(0, lo=0)
    offset: float | None = setting(None, lo=-1.0, hi=1.0)


def test_read_table_defaults_and_types():
    assert read_table(Example, None, "ex") == Example()
    assert read_table(Example, {}, "ex") == Example()
    got = read_table(Example, {"gain": 2, "device": "/dev/video1", "offset": -1,
                               "enabled": False, "mode": "slow"}, "ex")
    assert got == Example(gain=2.0, device="/dev/video1", offset=-1.0, enabled=False,
                          mode="slow")
    assert type(got.gain) is float and type(got.offset) is float  # TOML's 2 read as 2.0
    assert read_table(Example, {"device": 2}, "ex").device == 2  # int | str keeps the int
    # inclusive bounds take their edge values
    assert read_table(Example, {"gain": 0.0, "count": 1}, "ex").count == 1


@pytest.mark.parametrize("table, message", [
    ({"gain": "high"}, "ex.gain='high' must be a number"),
    ({"gain": True}, "ex.gain=True must be a number"),
    ({"count": 2.0}, "ex.count=2.0 must be an integer"),
    ({"count": True}, "ex.count=True must be an integer"),
    ({"enabled": 1}, "ex.enabled=1 must be true or false"),
    ({"device": 1.5}, "ex.device=1.5 must be an integer or a string"),
    ({"offset": "left"}, "ex.offset='left' must be a number"),
    ({"gain": float("nan")}, "ex.gain=nan must be finite"),
    ({"gain": -0.5}, "ex.gain=-0.5 is below the minimum 0.0"),
    ({"gain": 2.5}, "ex.gain=2.5 is above the maximum 2.0"),
    ({"rate_hz": 0}, "ex.rate_hz=0.0 must be > 0"),
    ({"count": 0}, "ex.count=0 is below the minimum 1"),
    ({"device": -1}, "ex.device=-1 is below the minimum 0"),
    ({"offset": 1.5}, "ex.offset=1.5 is above the maximum 1.0"),
    ({"mode": "medium"}, "ex.mode='medium'; choose one of fast, slow"),
    ({"gian": 1.0}, "unknown key(s) ex.gian; known keys: mode, gain"),
])
def test_read_table_errors_name_the_key_and_value(table, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        read_table(Example, table, "ex")


def test_read_table_skips_keys_the_caller_reads():
    table = {"gain": 0.5, "sub": {"anything": 1}, "count": "read elsewhere"}
    got = read_table(Example, table, "ex", skip=("sub", "count"))
    assert got == Example(gain=0.5)  # count keeps its default: the caller reads it
    with pytest.raises(ConfigError, match=r"ex\.other.*known keys: .*device, offset, sub, count"):
        read_table(Example, {"other": 1}, "ex", skip=("sub", "count"))


def test_read_table_refuses_a_non_table():
    with pytest.raises(ConfigError, match=r"\[ex\.sub\] must be a table, got int"):
        read_table(Example, 3, "ex.sub")



# --- the one reader on real files -----------------------------------------------------------

def config_file(tmp_path, text: str):
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path, load(path)


@pytest.mark.parametrize("text, read, message", [
    ("[sim]\nlockstpe = true\n", sim_settings, "unknown key(s) sim.lockstpe"),
    ("[sim]\ndt = 'fast'\n", sim_settings, "sim.dt='fast' must be a number"),
    ("[mushroom]\nn_kcc = 10\n", MushroomSettings.from_config, "unknown key(s) mushroom.n_kcc"),
    ("[mushroom.steering]\ngian = 4.0\n", MushroomSettings.from_config,
     "unknown key(s) mushroom.steering.gian"),
    ("[mushroom]\nn_pn = 700\n", MushroomSettings.from_config, "unknown key(s) mushroom.n_pn"),
    ("[mushroom]\nsave_every = 0\n", MushroomSettings.from_config,
     "mushroom.save_every=0 is below the minimum 1"),
    # a dataclass's own check (MBConfig.__post_init__) also names the file
    ("[mushroom]\nlearning_rule = 'forget'\n", MushroomSettings.from_config,
     "mushroom.learning_rule 'forget' is not one of"),
    ("[mushroom.throttle_calibration]\nenabled = 1\n", MushroomSettings.from_config,
     "mushroom.throttle_calibration.enabled=1 must be true or false"),
    ("[drive.sim]\nwheelbase = 0.2\n", lambda c: drive_settings(c),
     "unknown key(s) drive.sim.wheelbase"),
    ("[camera]\nnormalization = 'ring'\n", camera_settings, "unknown key(s) camera.normalization"),
    ("[camera]\nnormalisation = 'rings'\n", camera_settings, "normalisation='rings'"),
])
def test_errors_name_the_key_and_the_file(tmp_path, text, read, message):
    path, config = config_file(tmp_path, text)
    with pytest.raises(ConfigError) as error:
        read(config)
    assert message in str(error.value) and str(path) in str(error.value)


def test_overrides_are_named_with_the_file():
    config = load(None, ["sim.dt=-1"])
    with pytest.raises(ConfigError, match=r"antcar\.toml with --set sim\.dt=-1: sim\.dt=-1\.0"):
        sim_settings(config)


def test_the_repository_config_reads_into_the_model():
    config = load()
    settings = MushroomSettings.from_config(config)
    table = config["mushroom"]
    assert settings.model.n_kc == table["n_kc"] and settings.model.seed == table["seed"]
    assert settings.model.sparsity.value == table["sparsity"]["value"]
    assert settings.save_every == table["save_every"]
    assert settings.throttle_calibration.enabled == table["throttle_calibration"]["enabled"]
    changed = MushroomSettings.from_config(load(None, ["mushroom.n_kc=300",
                                                       "@config/presets/paper.toml"]))
    assert changed.model.n_kc == 300 and changed.model.learning_rule == "one_shot_depression"
    assert not changed.throttle_calibration.enabled


# The bare model classes are the paper's model (the tests of the model are written against it);
# config/antcar.toml chooses the project's (docs/exp1.md); config/presets/paper.toml goes back.
PAPER_DEFAULTS = {"camera.normalisation", "mushroom.pn_per_kc", "mushroom.learning_rule",
                  "mushroom.pn_adaptation", "mushroom.pn_adaptation_warmup",
                  "mushroom.nest_learning_rule", "mushroom.nest_view_turns",
                  "mushroom.throttle.smoothing", "mushroom.steering.gain",
                  "mushroom.steering.balance_sides", "mushroom.steering.search_turn"}


def _flat(value, where: str) -> dict:
    if dataclasses.is_dataclass(value):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {k: v for name, item in value.items()
                for k, v in _flat(item, f"{where}.{name}").items()}
    return {where: value}


def test_one_default_per_parameter():
    """Every value config/antcar.toml states is its field's default, but the paper's model."""
    readers = {"sim": sim_settings, "camera": camera_settings, "pi": PiSettings.from_config,
               "mushroom": MushroomSettings.from_config,
               "drive": lambda c: drive_settings(c)[0], "drive.sim": lambda c: drive_settings(c)[1],
               "drive.hw": lambda c: drive_settings(c)[2],
               "teleop": lambda c: teleop_settings(c)[0],
               "teleop.gamepad": lambda c: teleop_settings(c)[1]}
    config, empty = load(), Config({}, "no file")
    stated = _flat(dict(config), "").keys()
    read = {}
    for table, reader in readers.items():
        for settings in (reader(config), reader(empty)):
            for key, value in _flat(settings, f".{table}").items():
                read.setdefault(key.replace(".model.", ".").replace(".optic_lobes.", "."),
                                []).append(value)
    differing = {key[1:] for key in stated if key in read and read[key][0] != read[key][1]}
    assert differing == PAPER_DEFAULTS
    assert all(key in read for key in stated)  # every value the file states was compared


def test_programs_set_typed_values_and_the_file_is_still_named(tmp_path):
    base = load(None, ["sim.seed=1"])
    changed = with_values(base, {"sim.seed": 4, "mushroom.throttle.max_throttle": 0.25})
    assert sim_settings(changed).seed == 4 and base["sim"]["seed"] == 1  # a copy
    assert MushroomSettings.from_config(changed).model.throttle.max_throttle == 0.25
    # an error names the file and the values the program set (from a command's options)
    assert changed.source == (f"{base.source} and the command's options sim.seed=4, "
                              "mushroom.throttle.max_throttle=0.25")
    assert apply_overrides(changed, []).source == changed.source
    again = apply_overrides(changed, ["sim.dt=0.2"])
    assert again.source == f"{changed.source} with --set sim.dt=0.2"
    with pytest.raises(ConfigError, match="value sim.seed.x: seed is not a table"):
        with_values(base, {"sim.seed.x": 1})
    with pytest.raises(ConfigError, match=re.escape(
            f"{base.source} and the command's options sim.dt='slow': sim.dt='slow'")):
        sim_settings(with_values(base, {"sim.dt": "slow"}))


def test_an_unknown_table_or_a_value_outside_a_table_names_itself_and_the_file(tmp_path):
    """A typo'd table or a --set without its table would be read by no one."""
    typo = tmp_path / "typo.toml"
    typo.write_text("[simm]\nseed = 3\n")
    with pytest.raises(ConfigError, match=re.escape(f"{typo}: unknown table [simm]; the tables "
                                                    "are [sim], [camera]")):
        load(typo)
    with pytest.raises(ConfigError, match=r"with --set world=city: world = 'city' is not a "
                                          r"table; write world\.KEY = VALUE"):
        load(typo, ["world=city"], tables=("simm", "world"))
    with pytest.raises(ConfigError, match="unknown table \\[world\\]"):
        load(None, ["world=city"])
    with pytest.raises(ConfigError, match="is a directory, not a TOML file"):
        load(tmp_path)
    assert load(typo, tables=("simm",))["simm"]["seed"] == 3  # a command with tables of its own


@dataclass(frozen=True)
class Nested:
    """A sub-table, a same-table part, a list of numbers and a value no file sets."""

    nest: tuple[float, float] | None = None
    copies_deg: tuple[float, ...] = ()
    sub: Example = dataclasses.field(default_factory=Example)
    inline: Example = same_table(Example)
    measured: int = not_a_setting(0)


def test_nested_inline_and_list_settings():
    got = read_table(Nested, {"nest": [1, 2.5], "copies_deg": [45], "sub": {"gain": 2},
                              "count": 7}, "n")
    assert got.nest == (1.0, 2.5) and got.copies_deg == (45.0,)
    assert got.sub == Example(gain=2.0) and got.inline == Example(count=7)
    for table, message in [({"nest": [1.0]}, "n.nest=[1.0] must be a list of 2 finite numbers"),
                           ({"copies_deg": ["a"]}, "n.copies_deg=['a'] must be a list"),
                           ({"sub": {"gian": 1}}, "unknown key(s) n.sub.gian"),
                           ({"count": 0}, "n.count=0 is below the minimum 1"),
                           ({"measured": 3}, "unknown key(s) n.measured")]:
        with pytest.raises(ConfigError, match=re.escape(message)):
            read_table(Nested, table, "n", source="f.toml")


def test_a_config_file_that_is_not_text_names_itself(tmp_path):
    image = tmp_path / "photo.toml"
    image.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    with pytest.raises(ConfigError, match=re.escape(f"config file {image} is not a text (TOML) "
                                                    "file")):
        load(image)
