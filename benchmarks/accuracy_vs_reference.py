"""Accuracy of the co-simulation against the monolithic reference, per paper scenario.

For pcc, upcc, tlc and tcc: run the shipped scenario at its default rates and with every step
divided by 4, run ``wmr_fmu.reference`` (solve_ivp, rtol = atol = 1e-9) on the same horizon, and
print the max and RMS image-point difference after the first 0.5 s and the ratio default / (÷4)
(4 = first order). Run: ``.venv/bin/python benchmarks/accuracy_vs_reference.py [--stop-time T]``
(default 20 s for pcc/upcc, 5 s for tlc/tcc, whose 5 kHz controllers make ÷4 runs slow).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from wmr_fmu.master import run_scenario
from wmr_fmu.master.compare import image_point_difference, refined
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.reference import get_scenario, simulate
from wmr_fmu.scenario import load_scenario, with_overrides

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=None)
    ap.add_argument("names", nargs="*", default=["pcc", "upcc", "tlc", "tcc"])
    args = ap.parse_args()
    print(f"{'scenario':8s} {'T [s]':>6s} {'max':>8s} {'rms':>8s} {'max ÷4':>8s} {'rms ÷4':>8s}"
          f" {'ratio':>6s}   (image point, px, t >= 0.5 s)")
    for name in args.names:
        stop = args.stop_time or (20.0 if name in ("pcc", "upcc") else 5.0)
        ref = simulate(get_scenario(name), stop_time=stop)
        base = with_overrides(load_scenario(REPO / "scenarios" / f"{name}.toml"), stop_time=stop)
        diffs = []
        for div in (1, 4):
            with tempfile.TemporaryDirectory(prefix="wmr_acc_") as out:
                res = run_scenario(refined(base, div), out, progress=False)
                names, data = read_result_csv(res.csv_path)
            cols = {n: data[:, i] for i, n in enumerate(names)}
            diffs.append(image_point_difference(cols, ref.time, ref.columns))
        a, b = diffs
        print(f"{name:8s} {stop:6g} {a.max_px:8.4f} {a.rms_px:8.4f} {b.max_px:8.4f} "
              f"{b.rms_px:8.4f} {a.max_px / b.max_px:6.2f}")


if __name__ == "__main__":
    main()
