#!/usr/bin/env python3
"""Draws the fusion trade-off for docs/fusion.md from fusion-threshold sweeps.

    benches/fusion_tradeoff.py SWEEP.csv [SWEEP.csv ...] --out docs/fusion/tradeoff.png

Each CSV has one row per fusion run (columns: label, config, kept, acc_units, comp_units,
fscore1, ...; written by the sweep described in docs/fusion.md): `label` names the scene and
prediction (e.g. s9102-160-d48), `config` the fusion config; the rows whose config is `paper`
or `adaptive` are the two presets, every other row a point of the threshold grid. Left panel:
kept fraction of pixels against cloud accuracy (mean prediction->GT distance in depth
intervals of the scene's 48-plane sweep); right panel: accuracy against completeness. One
colour per label; the grid as small dots, the paper preset as a square, the adaptive default
as a star, joined by an arrow.

Needs matplotlib (e.g. `python3 -m venv V && V/bin/pip install matplotlib`).
"""
import argparse
import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv", nargs="+")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    rows = []
    for path in a.csv:
        with open(path, newline="") as f:
            rows += list(csv.DictReader(f))
    labels = list(dict.fromkeys(r["label"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    cmap = plt.get_cmap("tab10")
    panels = [("acc_units", "kept", "accuracy (depth intervals, lower is better)",
               "kept fraction of pixels"),
              ("comp_units", "acc_units", "completeness (depth intervals)",
               "accuracy (depth intervals)")]
    for ax, (xk, yk, xl, yl) in zip(axes, panels):
        for i, label in enumerate(labels):
            col = cmap(i % 10)
            mine = [r for r in rows if r["label"] == label]
            grid = [r for r in mine if r["config"] not in ("paper", "adaptive")]
            if grid:
                ax.scatter([float(r[xk]) for r in grid], [float(r[yk]) for r in grid],
                           s=6, color=col, alpha=0.35, linewidths=0)
            preset = {r["config"]: r for r in mine if r["config"] in ("paper", "adaptive")}
            if "paper" in preset and "adaptive" in preset:
                p, q = preset["paper"], preset["adaptive"]
                ax.annotate("", xy=(float(q[xk]), float(q[yk])),
                            xytext=(float(p[xk]), float(p[yk])),
                            arrowprops=dict(arrowstyle="->", color=col, lw=1.2))
            if "paper" in preset:
                r = preset["paper"]
                ax.scatter(float(r[xk]), float(r[yk]), marker="s", s=45, color=col,
                           edgecolors="black", linewidths=0.6, zorder=3)
            if "adaptive" in preset:
                r = preset["adaptive"]
                ax.scatter(float(r[xk]), float(r[yk]), marker="*", s=140, color=col,
                           edgecolors="black", linewidths=0.6, zorder=3, label=label)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.5, color="grey", lw=0.8, ls="--")
    axes[0].legend(fontsize=8, title="star: adaptive (default)\nsquare: paper preset",
                   title_fontsize=8, loc="lower right")
    fig.suptitle("Fusion thresholds: paper preset (D²HC 0.25 px, 1/1300) vs adaptive default "
                 "(dots: threshold grid)", fontsize=10)
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
