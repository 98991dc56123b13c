"""Writing a command's results: JSON with numpy values, atomically, and a diagnostic command's
ending (its figure, results.json and a summary or the JSON on stdout)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def write_json(path: Path, document: dict) -> None:
    """Write JSON atomically (temp file, fsync, rename)."""
    from antcar.files import write_atomically

    write_atomically(path, (json.dumps(document, indent=1, default=_json_default) + "\n")
                     .encode())


def add_diagnosis_arguments(parser: argparse.ArgumentParser) -> None:
    """--json and --quiet, as a diagnostic command (`write_diagnosis`) takes them."""
    parser.add_argument("--json", action="store_true", help="print results.json on stdout")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def write_diagnosis(document: dict, out: Path, figure, summary_text, as_json: bool) -> int:
    """A diagnostic command's ending: `figure(document, out)` and results.json written to `out`,
    then the document (`as_json`) or `summary_text(document)` printed. Returns 0."""
    out.mkdir(parents=True, exist_ok=True)
    document["plots"] = [figure(document, out)]
    write_json(out / "results.json", document)
    if as_json:
        print(json.dumps(document, indent=1, default=_json_default))
    else:
        print(summary_text(document))
        print(f"written: {out / 'results.json'}, {out / document['plots'][0]}")
    return 0


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
