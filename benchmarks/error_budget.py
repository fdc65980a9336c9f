"""The error budget of each shipped scenario: what sampling does, what the co-simulation adds.

Per scenario with a continuous reference, on its output grid, the image-point distance
|y_a − y_b| (max in [0, 0.5 s) and max / RMS over [0.5 s, T]) between:

- continuous vs sampled reference (``wmr-fmu reference NAME`` vs ``--sampled``): the physics of a
  sampled controller and camera (and, for tlc/tcc, the actuator limits the reference lacks);
- sampled reference (plant RK4 ×10) vs sampled reference: the plant's own RK4 error;
- sampled reference vs co-simulation (derived Gauss–Seidel, the shipped coupling): what the
  master adds — nothing, if it is the textbook sampled-data loop it claims to be;
- sampled reference vs co-simulation under Jacobi (one step of delay per feed-through edge).

Run: ``.venv/bin/python benchmarks/error_budget.py [--stop-time T] [names...]``
(default T = 5 s: tlc/tcc through the FMUs take a while at 5 kHz).
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from wmr_fmu.master import SimulationFailedError, run_scenario
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.reference import get_scenario, simulate
from wmr_fmu.sampled import simulate_sampled
from wmr_fmu.scenario import Scenario, load_scenario, with_overrides

REPO = Path(__file__).resolve().parents[1]


def distance(t: np.ndarray, a: dict[str, np.ndarray], ta: np.ndarray,
             b: dict[str, np.ndarray]) -> tuple[float, float, float]:
    """(max over [0, 0.5), max over [0.5, T], rms over [0.5, T]) of |y_a − y_b| at times t."""
    n = min(len(t), len(ta))
    t = t[:n]
    d = np.hypot(a["camera.u"][:n] - np.interp(t, ta, b["camera.u"]),
                 a["camera.v"][:n] - np.interp(t, ta, b["camera.v"]))
    early, late = t < 0.5 - 1e-12, t >= 0.5 - 1e-12
    return (float(d[early].max()) if early.any() else float("nan"),
            float(d[late].max()) if late.any() else float("nan"),
            float(np.sqrt(np.mean(d[late] ** 2))) if late.any() else float("nan"))


def cosim(sc: Scenario) -> tuple[np.ndarray, dict[str, np.ndarray], str]:
    with tempfile.TemporaryDirectory(prefix="wmr_budget_") as out:
        try:
            res = run_scenario(sc, out, progress=False)
            path, note = res.csv_path, ""
        except SimulationFailedError as exc:
            path = Path(out) / "result.csv"
            note = f"fails at t = {exc.meta['failure']['time']:.4g} s"
        names, data = read_result_csv(path)
    cols = {n: data[:, i] for i, n in enumerate(names)}
    return cols["time"], cols, note


def fmt(x: tuple[float, float, float]) -> str:
    return f"{x[0]:9.3g} {x[1]:9.3g} {x[2]:9.3g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=5.0)
    ap.add_argument("names", nargs="*", default=["pcc", "upcc", "tlc", "tcc"])
    args = ap.parse_args()
    stop = args.stop_time
    print(f"T = {stop:g} s; image-point distance [px]: max t < 0.5 s, max t >= 0.5 s, rms t >= 0.5 s")
    for name in args.names:
        sc = with_overrides(load_scenario(REPO / "scenarios" / f"{name}.toml"), stop_time=repr(stop))
        ref = simulate(get_scenario(sc.reference or name), stop_time=stop)
        s1 = simulate_sampled(sc)
        s10 = simulate_sampled(sc, plant_refine=10)
        gs_t, gs, gs_note = cosim(sc)
        ja_t, ja, ja_note = cosim(replace(sc, coupling="jacobi", order=None))
        print(f"\n{name} (sampled reference {s1.status})")
        rows = (
            ("continuous vs sampled reference", distance(s1.time, s1.columns, ref.time, ref.columns), ""),
            ("sampled: plant RK4 x10 vs as shipped",
             distance(s1.time, s1.columns, s10.time, s10.columns), ""),
            ("sampled vs co-simulation (GS derived)", distance(gs_t, gs, s1.time, s1.columns), gs_note),
            ("sampled vs co-simulation (Jacobi)", distance(ja_t, ja, s1.time, s1.columns), ja_note),
        )
        for label, figures, note in rows:
            print(f"  {label:38s} {fmt(figures)} {note}", flush=True)


if __name__ == "__main__":
    main()
