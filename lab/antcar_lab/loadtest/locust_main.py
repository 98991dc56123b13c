"""Locust's own command line with the robots' locustfile: `python -m antcar_lab.loadtest.locust_main
[locust options]`. It finds the locustfile wherever the package is installed (a container, a
load-generator machine), so the master and every worker are started the same way."""

from __future__ import annotations

import importlib.util
import sys


def main() -> int:
    from locust.main import main as locust

    # Locust imports the locustfile by path; importing it here too would register its event
    # listeners twice, so only its location is looked up.
    locustfile = importlib.util.find_spec("antcar_lab.loadtest.robot").origin
    sys.argv = [sys.argv[0], "-f", locustfile, *sys.argv[1:]]
    return locust()


if __name__ == "__main__":
    sys.exit(main())
