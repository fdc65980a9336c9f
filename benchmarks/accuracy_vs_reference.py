"""Accuracy of the co-simulation against the monolithic reference, per paper scenario.

For pcc, upcc, tlc-phi-b-1e8 and tcc-phi-b-1e8 (the AVSDC without actuator limits, as
the reference; the shipped tlc/tcc are in benchmarks/error_budget.py): run the scenario at its
default rates and ``wmr_fmu.reference`` (solve_ivp, rtol = atol = 1e-9) on the same horizon, and print the max
and RMS image-point difference after the first 0.5 s. Then every step divided by 4 and the ratio
(4 = first order). For the AVSDC the convergence runs use frames at the controller rate and the
``finite_difference`` ẏ estimator (the default ``model`` estimator's ẏ comes from the estimated
model, an error no step size removes; see docs/master.md), and are also reported at the
default estimator. Run: ``.venv/bin/python benchmarks/accuracy_vs_reference.py [--stop-time T]``
(default 20 s for pcc/upcc, 3 s for the AVSDC, whose 5 kHz controllers make ÷4 runs slow).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from wmr_fmu.master import run_scenario
from wmr_fmu.master.compare import ImagePointDifference, image_point_difference, refined
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.reference import ReferenceResult, get_scenario, simulate
from wmr_fmu.scenario import Scenario, load_scenario, with_overrides, with_steps

REPO = Path(__file__).resolve().parents[1]


def difference(sc: Scenario, ref: ReferenceResult, after: float = 0.5) -> ImagePointDifference:
    with tempfile.TemporaryDirectory(prefix="wmr_acc_") as out:
        res = run_scenario(sc, out, progress=False)
        names, data = read_result_csv(res.csv_path)
    cols = {n: data[:, i] for i, n in enumerate(names)}
    return image_point_difference(cols, ref.time, ref.columns, after=after)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=None)
    ap.add_argument("names", nargs="*", default=["pcc", "upcc", "tlc-phi-b-1e8", "tcc-phi-b-1e8"])
    args = ap.parse_args()
    print(f"{'scenario':22s} {'T [s]':>6s} {'max':>8s} {'rms':>8s} {'max ÷4':>8s} "
          f"{'rms ÷4':>8s} {'ratio':>6s}   (image point, px, t >= 0.5 s)")
    for name in args.names:
        stop = args.stop_time or (20.0 if name in ("pcc", "upcc") else 3.0)
        ref = simulate(get_scenario(name), stop_time=stop)
        base = with_overrides(load_scenario(REPO / "scenarios" / f"{name}.toml"), stop_time=stop)
        variants = [(name, base)]
        if "frame_period" in base.instances["controller"].parameters:
            fd = with_steps(base, {"camera": base.instances["controller"].step})
            fd = with_overrides(fd, [
                f"controller.frame_period={float(fd.instances['camera'].step)!r}",
                "controller.velocity_estimator=finite_difference"])
            variants.append((f"{name} (fd ẏ, 5 kHz)", fd))
        for label, sc in variants:
            a = difference(sc, ref)
            b = difference(refined(sc, 4), ref)
            print(f"{label:22s} {stop:6g} {a.max_px:8.4f} {a.rms_px:8.4f} {b.max_px:8.4f} "
                  f"{b.rms_px:8.4f} {a.max_px / b.max_px:6.2f}", flush=True)


if __name__ == "__main__":
    main()
