"""Teleop for learning walks: scripted walks and a gamepad, sent as teleop DriveCommands.

Library API (for experiments):

    from antcar_drive.teleop import NestSpin, Orbit, RandomWalk, TeleopLink

    link = TeleopLink(bus, lockstep=True, dt=0.125)
    link.place(5.0, 5.0, 0.0)
    link.run_walk(Orbit((5.0, 5.0), radius=2.0, direction="ccw"), n_steps=400)
    link.run_walk(NestSpin(), n_steps=None)          # learn_nest start ... stop

`python -m antcar_drive.teleop` and `antcar teleop` run them from the command line
(`antcar_drive.teleop_cli`); the gamepad source is `antcar_drive.teleop.gamepad`.
"""

from antcar_drive.teleop.link import TeleopLink, WalkResult, WalkTimeout
from antcar_drive.teleop.walks import NestSpin, Orbit, RandomWalk, Spiral

__all__ = ["NestSpin", "Orbit", "RandomWalk", "Spiral", "TeleopLink", "WalkResult",
           "WalkTimeout"]
