"""Metrics of one run, computed from its recorded time series."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

#: Command outputs whose peak |value| is reported (those a controller has).
COMMAND_OUTPUTS = ("v_cmd", "omega_cmd", "force_cmd", "torque_cmd")

#: Metric columns of ``runs.csv``, in order.
METRIC_COLUMNS = (
    "final_error_px",
    "rms_error_window_px",
    "metrics_window_s",
    "max_error_px",
    "settling_time_s",
    *(f"peak_{c}" for c in COMMAND_OUTPUTS),
    "projection_active",
    "projection_active_fraction",
    "bounds_hit",
    "visible_fraction",
    "simulated_until_s",
)


def run_metrics(series: Mapping[str, np.ndarray], controller: str, camera: str, *,
                window: float, settle_threshold: float) -> dict[str, float | bool]:
    """Metrics of one run from its columns (``time`` and ``instance.output``).

    * ``final_error_px``: |Δy| at the last recorded time;
    * ``rms_error_window_px``: RMS of |Δy| over the last ``window`` seconds, or over the last half of
      the run when it is shorter than 2·window (``metrics_window_s`` is the window used);
    * ``settling_time_s``: first time after which |Δy| stays below ``settle_threshold`` up to the
      end (NaN if it does not end below it);
    * ``peak_<command>``: max |command| over the run (NaN for commands the controller lacks);
    * ``projection_active``: whether any estimate was held at a bound at any recorded time.
    """
    t = np.asarray(series["time"], float)
    err = np.asarray(series.get(f"{controller}.image_error_norm", np.full(t.shape, np.nan)), float)
    out: dict[str, float | bool] = {}
    if t.size == 0:
        out = {c: math.nan for c in METRIC_COLUMNS}
        out["projection_active"] = False
        return out
    t_end = float(t[-1])
    duration = t_end - float(t[0])
    used = window if duration >= 2 * window else duration / 2
    in_window = t >= t_end - used
    finite = np.isfinite(err)
    out["final_error_px"] = float(err[-1])
    w = err[in_window]
    out["rms_error_window_px"] = float(np.sqrt(np.mean(w * w))) if w.size else math.nan
    out["metrics_window_s"] = used
    out["max_error_px"] = float(np.max(err)) if finite.all() else math.inf
    above = ~(finite & (err < settle_threshold))
    if above[-1]:
        out["settling_time_s"] = math.nan
    elif not above.any():
        out["settling_time_s"] = float(t[0])
    else:
        last = int(np.flatnonzero(above)[-1])
        out["settling_time_s"] = float(t[last + 1])
    for c in COMMAND_OUTPUTS:
        col = series.get(f"{controller}.{c}")
        out[f"peak_{c}"] = float(np.max(np.abs(col))) if col is not None else math.nan
    proj = series.get(f"{controller}.projection_active")
    if proj is not None:
        active = np.asarray(proj) > 0.5
        out["projection_active"] = bool(active.any())
        out["projection_active_fraction"] = float(active.mean())
    else:
        out["projection_active"] = False
        out["projection_active_fraction"] = math.nan
    out["bounds_hit"] = math.nan
    vis = series.get(f"{camera}.visible")
    out["visible_fraction"] = float(np.mean(np.asarray(vis) > 0.5)) if vis is not None else math.nan
    out["simulated_until_s"] = t_end
    return out


def bounds_hit(series: Mapping[str, np.ndarray], controller: str,
               parameters: Mapping[str, object]) -> float:
    """How many estimates touched a bound of a non-degenerate box (lower < upper) during the run.

    Counted from the recorded estimates (at the output interval), whereas the controllers'
    ``projection_active`` is evaluated at every controller step (neither counts a frozen {0} box
    of a zero nominal value). NaN when the scenario does not set the bounds explicitly.
    """
    hits = 0
    for vec, n in (("phi_a", 8), ("phi_b", 5)):
        for i in range(1, n + 1):
            lo, hi = parameters.get(f"{vec}_lower_{i}"), parameters.get(f"{vec}_upper_{i}")
            col = series.get(f"{controller}.{vec}_{i}")
            if not isinstance(lo, int | float) or not isinstance(hi, int | float) or col is None:
                return math.nan
            if hi <= lo or col.size == 0:
                continue
            tol = 1e-9 * max(abs(lo), abs(hi))
            if np.any(col <= lo + tol) or np.any(col >= hi - tol):
                hits += 1
    return float(hits)
