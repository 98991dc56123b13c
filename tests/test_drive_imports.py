"""The simulated drive and the teleop import and start without the hardware libraries."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def test_sim_stack_needs_neither_smbus2_nor_evdev():
    script = textwrap.dedent("""
        import sys
        sys.modules["smbus2"] = None  # any `import smbus2` now raises ImportError
        sys.modules["evdev"] = None
        import argparse
        import antcar_drive.__main__, antcar_drive.cli, antcar_drive.teleop_cli
        import antcar_drive.teleop, antcar_drive.teleop.gamepad
        from antcar.config import load
        from antcar_drive.service import make_part
        part = make_part(argparse.Namespace(backend="sim", realtime=False), load())
        print(part.backend, part.core.clock.lockstep)
        try:
            make_part(argparse.Namespace(backend="hw", realtime=False), load())
        except ModuleNotFoundError as exc:
            print("hw:", exc)
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "sim True"
    assert "smbus2" in lines[1] and "antcar-drive[hw]" in lines[1]
