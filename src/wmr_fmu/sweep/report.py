"""``wmr-fmu sweep-report DIR``: plots and tables of a sweep's ``runs.csv``.

Writes into ``DIR/report/``:

* ``settling_time.png`` — distribution of the time to stay below the threshold (per grid variant),
  with the runs that never settle counted in the title;
* ``final_error.png`` — distribution of the final image error (log scale);
* ``error_vs_<parameter>.png`` — final error and RMS error over the window vs each swept
  numeric parameter (per-element factors: one panel per element);
* ``worst_runs.md`` — the runs with the largest RMS error (failed runs first), with status and
  message;
* ``summary.md`` — per grid variant: runs, ok, failed by status, median / 90th percentile of the
  settling time and final error, how many never settle, how many hit a bound.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import WmrFmuError
from .metrics import METRIC_COLUMNS
from .store import LEADING_COLUMNS, read_runs, write_text_atomic

REPORT_DIR = "report"


def _variant_label(rec: dict[str, Any], grid_keys: list[str]) -> str:
    if not grid_keys:
        return "all runs"
    return ", ".join(f"{k.split('.')[-1]}={rec[k]}" for k in grid_keys)


def _numeric(values: list[Any]) -> np.ndarray:
    out = []
    for v in values:
        out.append(float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan)
    return np.asarray(out, float)


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:.{digits}g}"


def summary_table(records: list[dict[str, Any]], grid_keys: list[str],
                  settle_threshold: float) -> str:
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        groups[_variant_label(r, grid_keys)].append(r)
    lines = [
        f"| variant | runs | ok | failed | settle < {settle_threshold:g} px: median [s] | p90 [s] "
        "| never settle | final error median [px] | p90 [px] | max [px] | RMS window median [px] "
        "| bound hit |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]
        failed: dict[str, int] = defaultdict(int)
        for r in rs:
            if r["status"] != "ok":
                failed[r["status"]] += 1
        settle = _numeric([r["settling_time_s"] for r in ok])
        final = _numeric([r["final_error_px"] for r in ok])
        rms = _numeric([r["rms_error_window_px"] for r in ok])
        hits = _numeric([r.get("bounds_hit") for r in ok])
        settled = settle[np.isfinite(settle)]
        fin = final[np.isfinite(final)]
        lines.append(
            f"| {label} | {len(rs)} | {len(ok)} | "
            + (", ".join(f"{n} {s}" for s, n in sorted(failed.items())) or "0") + " | "
            + f"{_fmt(float(np.median(settled))) if settled.size else '–'} | "
            + f"{_fmt(float(np.percentile(settled, 90))) if settled.size else '–'} | "
            + f"{int(np.sum(~np.isfinite(settle)))} | "
            + f"{_fmt(float(np.median(fin))) if fin.size else '–'} | "
            + f"{_fmt(float(np.percentile(fin, 90))) if fin.size else '–'} | "
            + f"{_fmt(float(np.max(fin))) if fin.size else '–'} | "
            + f"{_fmt(float(np.nanmedian(rms))) if np.isfinite(rms).any() else '–'} | "
            + f"{int(np.sum(hits > 0))} |"
        )
    return "\n".join(lines) + "\n"


def worst_runs_table(records: list[dict[str, Any]], parameter_columns: list[str],
                     count: int = 15) -> str:
    def badness(r: dict[str, Any]) -> tuple[int, float]:
        rms = r.get("rms_error_window_px")
        rms = rms if isinstance(rms, int | float) and not isinstance(rms, bool) else math.nan
        return (0 if r["status"] == "ok" else 1, math.inf if math.isnan(rms) else rms)

    worst = sorted(records, key=badness, reverse=True)[:count]
    shown = [c for c in parameter_columns if not c.startswith("estimates.factors")][:6]
    header = ["index", "status", *shown, "final [px]", "RMS window [px]", "settle [s]",
              "bounds hit", "message"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in worst:
        cells = [str(r["index"]), r["status"]]
        cells += [_fmt(r[c], 4) if isinstance(r[c], float) else str(r[c]) for c in shown]
        cells += [_fmt(r["final_error_px"]), _fmt(r["rms_error_window_px"]),
                  _fmt(r["settling_time_s"]), _fmt(r.get("bounds_hit", math.nan)),
                  (r["message"] or "").replace("|", "/")[:120]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def make_report(directory: Path | str) -> list[Path]:
    """Write the plots and tables of a sweep directory; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import json

    import matplotlib.pyplot as plt

    d = Path(directory)
    columns, records = read_runs(d)
    if not records:
        raise WmrFmuError(f"{d}: runs.csv has no finished runs yet")
    meta: dict[str, Any] = {}
    if (d / "sweep.json").is_file():
        meta = json.loads((d / "sweep.json").read_text(encoding="utf-8"))
    grid_keys = list(meta.get("grid", {}))
    settle_threshold = float(meta.get("limits", {}).get("settle_threshold", 1.0))
    skip = set(LEADING_COLUMNS) | set(METRIC_COLUMNS)
    params = [c for c in columns if c not in skip]
    out = d / REPORT_DIR
    out.mkdir(exist_ok=True)
    written: list[Path] = []
    name = meta.get("name", d.name)

    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        groups[_variant_label(r, grid_keys)].append(r)
    many_variants = len(groups) > 6

    # distributions
    for metric, fname, title, log in (
        ("settling_time_s", "settling_time.png", f"time to stay below {settle_threshold:g} px [s]",
         False),
        ("final_error_px", "final_error.png", "final image error [px]", True),
    ):
        fig, ax = plt.subplots(figsize=(7, 4))
        never = 0
        series = []
        for label, rs in groups.items():
            vals = _numeric([r[metric] for r in rs if r["status"] == "ok"])
            never += int(np.sum(~np.isfinite(vals)))
            vals = vals[np.isfinite(vals)]
            if log:
                vals = vals[vals > 0]
            if vals.size:
                series.append((label, vals))
        if series:
            allv = np.concatenate([v for _, v in series])
            if log:
                bins = np.logspace(math.log10(allv.min()), math.log10(allv.max()) + 1e-9, 30)
                ax.set_xscale("log")
            else:
                bins = np.linspace(allv.min(), allv.max() + 1e-9, 30)
            for label, vals in (series if not many_variants else [("all", allv)]):
                ax.hist(vals, bins=bins, alpha=0.55, label=label)
            ax.legend(fontsize=7)
        ax.set_xlabel(title)
        ax.set_ylabel("runs")
        extra = f" ({never} ok runs never settle)" if metric == "settling_time_s" else ""
        ax.set_title(f"{name}: {title}{extra}", fontsize=9)
        fig.tight_layout()
        path = out / fname
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    # error vs each swept numeric parameter
    scalar_params = [c for c in params if not c.split(".")[-1].startswith("factors_")]
    vector_params: dict[str, list[str]] = defaultdict(list)
    for c in params:
        stem = c.rsplit("_", 1)[0]
        if c.split(".")[-1].startswith("factors_"):
            vector_params[stem].append(c)
    plots: list[tuple[str, list[str]]] = [(c, [c]) for c in scalar_params]
    plots += list(vector_params.items())
    for stem, cols in plots:
        xs_all = [_numeric([r[c] for r in records]) for c in cols]
        if not any(np.isfinite(x).any() for x in xs_all):
            continue
        ncol = min(len(cols), 4)
        nrow = math.ceil(len(cols) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol + 1, 2.6 * nrow + 0.6),
                                 squeeze=False)
        # colour by the other grid axes (e.g. the controller when plotting against the tilt)
        other_keys = [g for g in grid_keys if g not in cols]
        by_other: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for r in records:
            by_other[_variant_label(r, other_keys)].append(r)
        series_groups = list(by_other.items()) if len(by_other) <= 6 else [("all", records)]
        for k, c in enumerate(cols):
            ax = axes[k // ncol][k % ncol]
            for label, rs in series_groups:
                x = _numeric([r[c] for r in rs])
                y = _numeric([r["rms_error_window_px"] for r in rs])
                bad = np.array([r["status"] != "ok" for r in rs])
                ax.scatter(x[~bad], y[~bad], s=10, alpha=0.6, label=label)
                if bad.any():
                    top = np.nanmax(y[np.isfinite(y)]) if np.isfinite(y).any() else 1.0
                    ax.scatter(x[bad], np.full(int(bad.sum()), top), marker="x", color="red",
                               s=20, label=f"{label}: failed")
            ax.set_yscale("log")
            ax.set_xlabel(c.replace("estimates.", ""), fontsize=8)
            if k % ncol == 0:
                ax.set_ylabel("RMS |Δy| window [px]", fontsize=8)
            ax.tick_params(labelsize=7)
        for k in range(len(cols), nrow * ncol):
            axes[k // ncol][k % ncol].axis("off")
        axes[0][0].legend(fontsize=6)
        fig.suptitle(f"{name}: RMS image error vs {stem}", fontsize=9)
        fig.tight_layout()
        safe = stem.replace(".", "_").replace("/", "_")
        path = out / f"error_vs_{safe}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    text = (f"# {name}: summary\n\n{len(records)} runs of {meta.get('size', '?')}; stop time "
            f"{meta.get('stop_time', '?')} s; RMS window = last "
            f"{meta.get('limits', {}).get('metrics_window', 5.0)} s (half the run if shorter).\n\n"
            + summary_table(records, grid_keys, settle_threshold))
    path = out / "summary.md"
    write_text_atomic(path, text)
    written.append(path)
    path = out / "worst_runs.md"
    write_text_atomic(path, f"# {name}: worst runs (failed first, then by RMS error)\n\n"
                      + worst_runs_table(records, params))
    written.append(path)
    return written
