"""Does adaptation ever pay? Paired AVSKC / baseline analysis of a ``wmr-fmu sweep`` result.

Reads ``DIR/runs.csv`` of ``scenarios/sweeps/adaptation-gains.toml`` (grid: controller ×
camera tilt; random: Φ_a, Φ_b, α, per-element initial estimates — the same draws for both
controllers of a sample) and prints, per tilt: the paired ratio RMS_AVSKC / RMS_baseline of the
image error over the last 5 s (median, 10–90 %), how often adaptation cuts it by ≥ 2× (and how
often it doubles it), runaways (final |Δy| ≥ 10 px) of each controller, and the wins among the
pairs where neither runs away, with their gains and peak commands. ``--plot FILE`` draws the
paired ratio against Φ_a and Φ_b (log axes).

Run: ``.venv/bin/wmr-fmu sweep scenarios/sweeps/adaptation-gains.toml --workers 2 --out DIR``
then ``.venv/bin/python benchmarks/adaptation_pays.py DIR [--plot ratio.png]``.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

RUNAWAY_PX = 10.0


def number(row: dict[str, str], key: str) -> float:
    try:
        return float(row[key])
    except (KeyError, ValueError):
        return math.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir", type=Path)
    ap.add_argument("--plot", type=Path, default=None)
    args = ap.parse_args()
    with open(args.sweep_dir / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    runs = {(r["camera.tilt_deg"], r["sample"], r["controller.fmu"]): r for r in rows}
    tilts = sorted({r["camera.tilt_deg"] for r in rows}, key=float)
    points: dict[str, tuple[list[float], list[float], list[float]]] = {}
    for tilt in tilts:
        samples = sorted({r["sample"] for r in rows if r["camera.tilt_deg"] == tilt}, key=int)
        pairs = [(runs[(tilt, s, "AvskcController")], runs[(tilt, s, "BaselineController")])
                 for s in samples]
        ratio = np.array([number(a, "rms_error_window_px") / number(b, "rms_error_window_px")
                          for a, b in pairs])
        away_a = np.array([number(a, "final_error_px") >= RUNAWAY_PX for a, _ in pairs])
        away_b = np.array([number(b, "final_error_px") >= RUNAWAY_PX for _, b in pairs])
        clean = ~away_a & ~away_b
        peak_a = np.array([number(a, "peak_v_cmd") for a, _ in pairs])
        peak_b = np.array([number(b, "peak_v_cmd") for _, b in pairs])
        bounds = np.array([number(a, "bounds_hit") > 0 for a, _ in pairs])
        print(f"tilt {float(tilt):g}°: {len(pairs)} pairs; RMS ratio AVSKC/baseline median "
              f"{np.median(ratio):.4f} (10-90 % {np.percentile(ratio, 10):.3f}-"
              f"{np.percentile(ratio, 90):.3f}); cut >= 2x in {(ratio <= 0.5).sum()}, "
              f"doubled in {(ratio >= 2).sum()}")
        print(f"  runaways (final >= {RUNAWAY_PX:g} px): AVSKC {away_a.sum()}, baseline "
              f"{away_b.sum()} (only AVSKC {(away_a & ~away_b).sum()}, only baseline "
              f"{(~away_a & away_b).sum()}); peak v_cmd > 100 m/s: AVSKC {(peak_a > 100).sum()}, "
              f"baseline {(peak_b > 100).sum()}; AVSKC estimates at a bound in {bounds.sum()} runs")
        rc = ratio[clean]
        print(f"  {clean.sum()} pairs where neither runs away: ratio median {np.median(rc):.4f} "
              f"(10-90 % {np.percentile(rc, 10):.3f}-{np.percentile(rc, 90):.3f}); cut >= 2x in "
              f"{(rc <= 0.5).sum()}, doubled in {(rc >= 2).sum()}")
        for k in np.nonzero(clean & (ratio <= 0.5))[0]:
            a, b = pairs[k]
            print(f"    win: ratio {ratio[k]:.3f}, Φ_a {number(a, 'controller.adaptation_gain_a'):.3g}, "
                  f"Φ_b {number(a, 'controller.adaptation_gain_b'):.3g}, α "
                  f"{number(a, 'controller.alpha'):.3g}: RMS {number(a, 'rms_error_window_px'):.3g} vs "
                  f"{number(b, 'rms_error_window_px'):.3g} px, peak v_cmd {peak_a[k]:.3g} vs "
                  f"{peak_b[k]:.3g} m/s")
        la = np.log10([number(a, "controller.adaptation_gain_a") for a, _ in pairs])
        lb = np.log10([number(a, "controller.adaptation_gain_b") for a, _ in pairs])
        lr = np.log10(ratio)
        print(f"  correlation of log ratio with log Φ_a {np.corrcoef(la, lr)[0, 1]:.2f}, "
              f"with log Φ_b {np.corrcoef(lb, lr)[0, 1]:.2f}")
        points[tilt] = (list(la), list(lb), list(ratio))
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
        for tilt, (la, lb, ratio) in points.items():
            for ax, x in zip(axes, (la, lb), strict=True):
                ax.scatter(np.power(10.0, x), ratio, s=10, alpha=0.7, label=f"tilt {float(tilt):g}°")
        for ax, name in zip(axes, ("Φ_a", "Φ_b"), strict=True):
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.axhline(0.5, color="k", lw=0.8, ls="--")
            ax.axhline(1.0, color="k", lw=0.5)
            ax.set_xlabel(name)
        axes[0].set_ylabel("RMS |Δy| last 5 s: AVSKC / baseline")
        axes[0].legend(fontsize=8)
        fig.suptitle("Paired on the same draws; below the dashed line adaptation cuts the error ≥ 2×",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=90)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
