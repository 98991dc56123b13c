"""`antcar bench`: how fast the mushroom-body model and the renderer run on this machine.

    antcar bench --json [--quick]

prints one JSON document:

- ``mb``: per layer size N (default 5,000, 10,000 and 50,000 KCs per hemisphere), the median
  time per view of the gather model (``gather``: the KC kernel the config picks, named in
  ``kernel``; ``numpy``: the numpy path forced, the fallback without numba) and of a dense
  reference (``pn @ W`` with the same wiring as a float32 matrix, then the same k-WTA,
  `antcar_mushroom.reference`), and dense / gather (``speedup``) and numpy / gather
  (``speedup_vs_numpy``) ratios, all measured in the same run, one view after the other.
  ``step_single_ms`` is `MushroomBody.unfamiliarity` (both hemispheres, five MBONs; the
  output stage is the same for all) on one view; ``kc_layer_single_ms`` one hemisphere's
  `KCLayer.activate`; ``batch_ms_per_view`` `unfamiliarity_batch` on a batch, divided by its
  size. Views are random PN vectors of ``n_pn`` values, cycled so that no timing reuses one
  view's caches.
  ``dense_identical`` checks that both give the same active KCs (integer-valued views, so
  float32 sums are exact in any order), ``numpy_identical`` that the kernel and the numpy path
  give the same active KCs and unfamiliarities on random views.
- ``learning``: median time to learn one view alone and in a batch (N = 5,000).
- ``memory``: for N = 5,000 after learning several numbers of views, the memory file size, the
  bit-packed weights alone, and the CSR layout the paper uses (8.74 kB reported for N = 5,000).
- ``configured``: the same single-view step for the model the services run (`[mushroom]` of
  ``--config``, default config/antcar.toml: its PNs per KC, learning rules and PN adaptation;
  the rows above use `MBConfig`'s defaults, the paper's structure with 4 PNs per KC), trained on
  the same views, with its ratio to the row above of the same N, and its memory file after
  1,000 views.
- ``renders``: `antcar_camera.sim.bench.renders_per_second()`, or an error if unavailable.
- ``machine``: where the figures come from; they are only valid for that machine.

Progress goes to stderr. Without ``--json`` a short table is printed instead of the JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from antcar.cli_types import COUNT, list_of, whole_number
from antcar_lab.cpu_idle import idle_states
from antcar_mushroom import Label, MBConfig, MushroomBody, memory_file
from antcar_mushroom.reference import dense_mushroom_body

DEFAULT_SIZES = (5000, 10_000, 50_000)
MODEL_SIZE = whole_number(100)  # KCs per hemisphere: 1 % of them is then at least one
N_PN = 800  # about the PN count of a 32 x 32 fisheye disk
MEMORY_VIEWS = (50, 200, 1000)
PAPER_CSR_BYTES = 8740


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a rough figure)")
    parser.add_argument("--sizes", type=list_of(MODEL_SIZE), default=DEFAULT_SIZES,
                        metavar="N,N,...",
                        help="KCs per hemisphere to benchmark (default 5000,10000,50000)")
    parser.add_argument("--n-pn", type=COUNT, default=N_PN, help=f"PN count (default {N_PN})")
    parser.add_argument("--batch", type=COUNT, default=256, help="batch size (default 256)")
    parser.add_argument("--config", help="TOML config whose [mushroom] model the `configured` "
                        "section measures (default: config/antcar.toml)")


class Progress:
    """One line per stage on stderr: ``[bench 3/12  4.1 s] N=10000 dense single``."""

    def __init__(self, total: int) -> None:
        self.total, self.done, self.start = total, 0, time.perf_counter()

    def __call__(self, what: str) -> None:
        self.done += 1
        elapsed = time.perf_counter() - self.start
        print(f"[bench {self.done}/{self.total} {elapsed:6.1f} s] {what}", file=sys.stderr,
              flush=True)


def median_ms(call: Callable[[int], object], repeats: int, warmup: int = 3) -> float:
    """Median wall time of call(i) in milliseconds, i = 0, 1, ... (the repeat's index)."""
    for i in range(warmup):
        call(i)
    times = []
    for i in range(repeats):
        start = time.perf_counter_ns()
        call(i)
        times.append(time.perf_counter_ns() - start)
    return statistics.median(times) / 1e6


def _views(count: int, n_pn: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random((count, n_pn), dtype=np.float32)


def _trained(config: MBConfig, views: int, seed: int = 0) -> MushroomBody:
    mb = MushroomBody(config)
    labels = [Label.LEFT, Label.RIGHT] * (views // 2) + [Label.NEST] * (views % 2)
    mb.learn_batch(_views(views, config.n_pn, seed), labels)
    return mb


def bench_size(n_kc: int, n_pn: int, batch: int, repeats: int, batch_repeats: int,
               progress: Progress) -> dict:
    config = MBConfig(n_pn=n_pn, n_kc=n_kc)
    mb = _trained(config, 60)
    numpy_mb = _trained(dataclasses.replace(config, kernel="numpy"), 60)
    dense = dense_mushroom_body(mb)
    pool = _views(64, n_pn, seed=n_kc)
    batch_views = _views(batch, n_pn, seed=n_kc + 1)
    result: dict = {"n_kc": n_kc, "k": mb.k, "n_pn": n_pn, "batch": batch,
                    "kernel": mb.hemispheres[0].kernel}
    for name, model in (("gather", mb), ("numpy", numpy_mb), ("dense", dense)):
        model_repeats = repeats if name != "dense" else max(10, repeats // 10)
        progress(f"N={n_kc} {name} single-view step and KC layer")
        result.setdefault("step_single_ms", {})[name] = median_ms(
            lambda i, m=model: m.unfamiliarity(pool[i % len(pool)]), model_repeats)
        layer = model.hemispheres[0]
        result.setdefault("kc_layer_single_ms", {})[name] = median_ms(
            lambda i, lay=layer: lay.activate(pool[i % len(pool)]), model_repeats)
        progress(f"N={n_kc} {name} batch of {batch}")
        result.setdefault("batch_ms_per_view", {})[name] = median_ms(
            lambda _i, m=model: m.unfamiliarity_batch(batch_views), batch_repeats, warmup=1
        ) / batch
    for key in ("step_single_ms", "kc_layer_single_ms", "batch_ms_per_view"):
        result[key]["speedup"] = result[key]["dense"] / result[key]["gather"]
        result[key]["speedup_vs_numpy"] = result[key]["numpy"] / result[key]["gather"]
    result["numpy_identical"] = bool(
        np.array_equal(mb.kc_active_batch(pool), numpy_mb.kc_active_batch(pool))
        and np.array_equal(mb.unfamiliarity_batch(pool), numpy_mb.unfamiliarity_batch(pool)))
    grey = np.random.default_rng(1).integers(0, 16, (8, n_pn)).astype(np.float32)
    result["dense_identical"] = bool(
        np.array_equal(mb.kc_active_batch(grey), dense.kc_active_batch(grey)))
    return result


def bench_learning(n_pn: int, batch: int, repeats: int, progress: Progress) -> dict:
    progress("learning (N=5000)")
    mb = MushroomBody(MBConfig(n_pn=n_pn))
    pool = _views(64, n_pn, seed=7)
    labels = [Label.LEFT, Label.RIGHT] * (batch // 2) + [Label.NEST] * (batch % 2)
    batch_views = _views(batch, n_pn, seed=8)
    return {
        "n_kc": 5000,
        "learn_single_ms": median_ms(lambda i: mb.learn(pool[i % 64], Label(i % 3)), repeats),
        "learn_batch_ms_per_view": median_ms(
            lambda _i: mb.learn_batch(batch_views, labels), max(3, repeats // 50), warmup=1
        ) / batch,
    }


def bench_memory(n_pn: int, progress: Progress) -> dict:
    progress("memory sizes (N=5000)")
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for views in MEMORY_VIEWS:
            mb = _trained(MBConfig(n_pn=n_pn), views, seed=views)
            path = Path(folder) / f"memory-{views}.acmb"
            file_bytes = memory_file.save(mb, path)
            rows.append({
                "views": views,
                "file_bytes": file_bytes,
                "weights_bytes": mb.memory_bytes(),
                "csr_bytes_uint16": memory_file.csr_bytes(mb.depression, 2),
                "csr_bytes_int32": memory_file.csr_bytes(mb.depression, 4),
                "depressed_fraction": [round(float(f), 4) for f in mb.depressed_fraction()],
            })
    return {"n_kc": 5000, "paper_csr_bytes": PAPER_CSR_BYTES, "by_views": rows}


def bench_configured(model: MBConfig, rows: list[dict], repeats: int,
                     progress: Progress) -> dict:
    """The services' model (`model`, n_pn and n_kc replaced) against the `mb` rows."""
    by_size = []
    for row in rows:
        progress(f"N={row['n_kc']} configured model single-view step")
        config = dataclasses.replace(model, n_pn=row["n_pn"], n_kc=row["n_kc"], pn_code=None)
        mb = _trained(config, 60)
        pool = _views(64, row["n_pn"], seed=row["n_kc"])
        step = median_ms(lambda i, m=mb, p=pool: m.unfamiliarity(p[i % len(p)]), repeats)
        by_size.append({"n_kc": row["n_kc"], "kernel": mb.hemispheres[0].kernel,
                        "step_single_ms": step,
                        "ratio_to_mb_row": step / row["step_single_ms"]["gather"]})
    learned = _trained(dataclasses.replace(model, n_pn=rows[0]["n_pn"], n_kc=5000, pn_code=None),
                       MEMORY_VIEWS[-1])
    parameters = {key: value for key, value in model.memory_parameters().items()
                  if key not in ("n_pn", "n_kc", "pn_code")}
    return {"model": parameters, "by_size": by_size,
            "memory_file_bytes_5000": memory_file.encoded_size(learned),
            "memory_views": MEMORY_VIEWS[-1]}


def bench_renders(quick: bool, progress: Progress) -> dict:
    progress("renders per second")
    try:
        from antcar_camera.sim.bench import renders_per_second
    except ImportError as exc:
        return {"error": f"antcar_camera.sim.bench.renders_per_second is not available: {exc}"}
    kwargs = {"quick": quick} if "quick" in inspect.signature(renders_per_second).parameters else {}
    try:
        return {"renders_per_second": renders_per_second(**kwargs)}
    except Exception as exc:  # report the failure in the document, never a made-up figure
        return {"error": f"renders_per_second failed: {type(exc).__name__}: {exc}"}


def machine() -> dict:
    """Where figures come from. The CPU and the numpy and numba versions matter beyond
    timings: floating point rounds differently with them, and Experiment 1's angular errors
    moved by up to 0.026 degrees between two hosts running the same code (README)."""
    info = {
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "processor": platform.processor() or None,
        **_cpu(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": _version_of("numba"),
        "cpu_idle": idle_states(),
    }
    try:
        info["blas"] = np.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"]
    except (TypeError, KeyError):
        info["blas"] = None
    return info


SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "asimd", "sve")  # numpy dispatches on


def _cpu() -> dict:
    """The CPU's model name and SIMD extensions from /proc/cpuinfo (Linux; None elsewhere)."""
    try:
        lines = Path("/proc/cpuinfo").read_text(errors="replace").splitlines()
    except OSError:
        return {"cpu_model": None, "cpu_simd": None}
    fields: dict[str, str] = {}
    for line in lines:
        name, _, value = line.partition(":")
        fields.setdefault(name.strip(), value.strip())
    flags = (fields.get("flags") or fields.get("Features") or "").split()
    return {"cpu_model": fields.get("model name") or fields.get("Model"),
            "cpu_simd": [flag for flag in SIMD_FLAGS if flag in flags]}


def _version_of(package: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(package)
    except PackageNotFoundError:
        return None


def benchmark(sizes=DEFAULT_SIZES, n_pn: int = N_PN, batch: int = 256, quick: bool = False,
              configured: MBConfig | None = None) -> dict:
    """The document (module docstring); `configured`: the services' model (default: the
    model of config/antcar.toml)."""
    if configured is None:
        configured = configured_model(None)
    repeats, batch_repeats = (50, 2) if quick else (400, 7)
    progress = Progress(total=3 * 2 * len(sizes) + len(sizes) + 3)
    rows = [bench_size(n, n_pn, batch, repeats, batch_repeats, progress) for n in sizes]
    return {
        "note": "figures measured on this machine only (see machine); medians over repeats",
        "quick": quick,
        "machine": machine(),
        "mb": rows,
        "configured": bench_configured(configured, rows, repeats, progress),
        "learning": bench_learning(n_pn, batch, repeats, progress),
        "memory": bench_memory(n_pn, progress),
        "renders": bench_renders(quick, progress),
    }


def configured_model(path: str | None) -> MBConfig:
    """The `[mushroom]` model of a config file (default config/antcar.toml)."""
    from antcar.config import load
    from antcar_mushroom.settings import MushroomSettings

    return MushroomSettings.from_config(load(path)).model


def _table(doc: dict) -> str:
    lines = [f"antcar bench ({doc['machine']['cpu_count']} CPUs, numpy {doc['machine']['numpy']};"
             f" x: dense / gather, np: numpy path / gather)",
             f"{'N':>7} {'kernel':>6} {'step ms':>9} {'numpy':>9} {'dense':>9} {'x':>6} "
             f"{'np':>5} {'layer ms':>9} {'x':>6} {'batch ms/view':>14} {'x':>6}"]
    for row in doc["mb"]:
        s, k, b = row["step_single_ms"], row["kc_layer_single_ms"], row["batch_ms_per_view"]
        lines.append(f"{row['n_kc']:>7} {row['kernel']:>6} {s['gather']:9.3f} {s['numpy']:9.3f} "
                     f"{s['dense']:9.3f} {s['speedup']:6.1f} {s['speedup_vs_numpy']:5.2f} "
                     f"{k['gather']:9.3f} {k['speedup']:6.1f} {b['gather']:14.3f} "
                     f"{b['speedup']:6.1f}")
    learning = doc["learning"]
    lines.append(f"learn: {learning['learn_single_ms']:.3f} ms/view single, "
                 f"{learning['learn_batch_ms_per_view']:.3f} ms/view batch")
    for row in doc["memory"]["by_views"]:
        lines.append(f"memory after {row['views']} views: file {row['file_bytes']} B, CSR "
                     f"{row['csr_bytes_uint16']} B (uint16) / {row['csr_bytes_int32']} B (int32)")
    configured = doc["configured"]
    lines.append("configured model (" + ", ".join(f"{k} {v}" for k, v in configured["model"].items()
                                                  if v is not None) + "):")
    for row in configured["by_size"]:
        lines.append(f"{row['n_kc']:>7} {row['kernel']:>6} {row['step_single_ms']:9.3f} ms "
                     f"({row['ratio_to_mb_row']:.2f}x the row above)")
    lines.append(f"  memory file after {configured['memory_views']} views: "
                 f"{configured['memory_file_bytes_5000']} B")
    lines.append(f"renders: {doc['renders']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from antcar.config import ConfigError

    try:
        model = configured_model(args.config)
    except ConfigError as error:
        print(f"antcar bench: {error}", file=sys.stderr)
        return 2
    try:  # both models, the default one and the configured, must fit the PNs
        MBConfig(n_pn=args.n_pn)
        dataclasses.replace(model, n_pn=args.n_pn)
    except ValueError as error:
        print(f"antcar bench: --n-pn {args.n_pn}: {error}", file=sys.stderr)
        return 2
    doc = benchmark(args.sizes, args.n_pn, args.batch, args.quick, model)
    print(json.dumps(doc, indent=2) if args.json else _table(doc))
    return 0
