"""`antcar` finds its subcommands through the `antcar.commands` entry points of the installed
packages: the shared library names none of them, and `antcar --help` imports none of their
modules."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Every command of the packages this repository installs (`make install`).
COMMAND_NAMES = {"demo", "exp1", "exp1-table", "diagnose", "report", "exp2", "exp3", "exp4",
                 "worlds", "bench", "bench-loop", "up", "status", "gnss", "camera", "drive",
                 "teleop"}
SERVICE_PACKAGES = ("antcar_lab", "antcar_camera", "antcar_pi", "antcar_drive",
                    "antcar_mushroom")


def run_python(code: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, env=env)


def test_help_lists_every_command_and_imports_no_command_module():
    done = run_python(textwrap.dedent("""
        import contextlib, io, json, sys
        from antcar.cli import main
        with contextlib.redirect_stdout(io.StringIO()) as text:
            code = main(["--help"])
        print(json.dumps({"code": code, "help": text.getvalue(),
                          "modules": sorted(m for m in sys.modules if m.startswith("antcar"))}))
    """))
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["code"] == 0
    listed = {line.split()[0] for line in result["help"].splitlines()
              if line.startswith("  ") and not line.startswith("   ")}
    assert COMMAND_NAMES <= listed, COMMAND_NAMES - listed
    # Only the packages and their command tables: no command module, so no numpy or zenoh.
    loaded = [m for m in result["modules"]
              if m not in ("antcar", "antcar.cli", *SERVICE_PACKAGES)
              and not m.endswith(".commands")]
    assert loaded == [], loaded


def test_the_shared_cli_names_none_of_its_dependents():
    source = (REPO / "shared" / "antcar" / "cli.py").read_text()
    named = [package for package in SERVICE_PACKAGES if package in source]
    assert named == [], f"shared/antcar/cli.py names {named}"


def write_plugin(root: Path, commands: dict[str, tuple[str, str]], modules: dict[str, str]
                 ) -> dict[str, str]:
    """A distribution `antcar-plugin` on `root`, registering `commands` the way the project's
    own packages do; returns an environment that puts it on the path."""
    package = root / "antcar_plugin"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "commands.py").write_text(f"COMMANDS = {commands!r}\n")
    for name, source in modules.items():
        (package / f"{name}.py").write_text(textwrap.dedent(source))
    info = root / "antcar_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: antcar-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[antcar.commands]\nantcar_plugin = antcar_plugin.commands:COMMANDS\n")
    return {**os.environ, "PYTHONPATH": str(root)}


def antcar(*argv: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "antcar.cli", *argv], capture_output=True,
                          text=True, timeout=60, env=env)


def test_a_package_adds_a_command_by_its_entry_point_alone(tmp_path):
    env = write_plugin(
        tmp_path,
        {"hello": ("antcar_plugin.hello", "greet someone"),
         "broken": ("antcar_plugin.broken", "needs a library that is not installed")},
        {"hello": """
            def add_arguments(parser):
                parser.add_argument("--name", required=True)

            def run(args):
                print(f"hello {args.name}")
                return 3
         """,
         "broken": "import antcar_no_such_library\n"})
    listing = antcar("--help", env=env)
    assert listing.returncode == 0, listing.stderr
    assert "commands of antcar-plugin:" in listing.stdout
    assert "greet someone" in listing.stdout

    hello = antcar("hello", "--name", "ant", env=env)
    assert (hello.returncode, hello.stdout) == (3, "hello ant\n"), hello.stderr

    broken = antcar("broken", env=env)
    assert broken.returncode == 2
    assert "antcar_no_such_library" in broken.stderr and "antcar-plugin" in broken.stderr


def test_a_command_registered_twice_is_an_error_naming_both_packages(tmp_path):
    env = write_plugin(tmp_path, {"status": ("antcar_plugin.status", "a second status")}, {})
    done = antcar("--help", env=env)
    assert done.returncode != 0
    assert "'status'" in done.stderr and "antcar-plugin" in done.stderr
    assert "antcar-shared" in done.stderr


def test_an_unknown_command_names_the_installed_ones():
    done = antcar("no-such-command", env=dict(os.environ))
    assert done.returncode == 2
    assert "unknown command 'no-such-command'" in done.stderr
    assert "status" in done.stderr and "exp1" in done.stderr
    assert "make install" in done.stderr
