"""The figures of `antcar diagnose` (`antcar_lab.mb_diagnostics`), every nest on each."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def figures(document: dict, per_nest: list[dict], out: Path) -> list[str]:
    """The four figures (every nest on each)."""
    import matplotlib.pyplot as plt

    from antcar_lab.plots import save_figure

    config = document["config"]
    title = f"{document['world']['name']}, MB N={config['n_kc']}"
    names = []

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for h, ax in enumerate(axes):
        for i, r in enumerate(per_nest):
            ax.plot(np.arange(1, len(r["activity"][h]) + 1), r["activity"][h],
                    label=f"nest {i + 1}")
        k = per_nest[0]["codes"][h]["k"]
        ax.axhline(k / config["n_kc"], linestyle=":", color="black", label="every KC alike")
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_xlabel("KC rank (most active first)")
        ax.set_title(f"hemisphere {h + 1}")
    axes[0].set_ylabel("fraction of learned views the KC is active in")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"KC activity: {title}", fontsize=10)
    names.append(save_figure(fig, out / "kc_activity.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    mbons = ("left_1", "right_1", "left_2", "right_2", "nest")
    r = per_nest[0]
    for m, name in enumerate(mbons):
        line, = ax.plot(r["depression"]["learned"], r["depression"]["fraction"][:, m],
                        label=name)
        ax.plot(r["depression"]["learned"], r["depression"]["random"][:, m], linestyle=":",
                color=line.get_color())
    ax.set_xlabel("views learned (walk order)")
    ax.set_ylabel("depressed fraction of synapses")
    ax.set_title(f"depression (nest 1; dotted: independent random codes): {title}",
                 fontsize=9)
    ax.legend(fontsize=7)
    names.append(save_figure(fig, out / "depression.png"))

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    styles = {"mb": "tab:red", "perfect": "tab:blue"}
    for ax, group in zip(axes, ("sides", "nest"), strict=True):
        for key, curve in per_nest[0]["familiarity"].items():
            model, g, heading = key.split("/")
            if g == group:
                ax.plot(curve["centre_m"], curve["mean"], "o-" if heading == "best" else "s--",
                        color=styles[model], markersize=3,
                        label=f"{'MB' if model == 'mb' else 'perfect'}, "
                              f"{'best heading' if heading == 'best' else 'all headings'}")
        ax.set_xlabel("distance to the nearest learned view of the label (m)")
        ax.set_ylabel("unfamiliarity")
        ax.set_title("left/right MBONs" if group == "sides" else "nest MBON")
        ax.legend(fontsize=7)
    fig.suptitle(f"familiarity vs distance (nest 1): {title}", fontsize=10)
    names.append(save_figure(fig, out / "familiarity_vs_distance.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    for model, colour in styles.items():
        bands = [b for b in document["summary"]["homing"][model]["bands"] if b["n"]]
        ax.errorbar([(b["from_m"] + b["to_m"]) / 2 for b in bands], [b["mean"] for b in bands],
                    yerr=[b["sd"] for b in bands], fmt="o-", capsize=3, color=colour,
                    label="MB" if model == "mb" else "perfect memory")
    ax.axhline(90.0, linestyle=":", color="black", label="chance")
    ax.set_xlabel("distance from nest (m)")
    ax.set_ylabel("homing-direction error (deg)")
    ax.set_title(f"Experiment 1 error, MB / perfect = {document['summary']['mb_perfect_ratio']:.2f}"
                 f": {title}", fontsize=9)
    ax.legend(fontsize=7)
    names.append(save_figure(fig, out / "homing_error.png"))
    return names
