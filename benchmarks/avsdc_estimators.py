"""Which camera rate and which image-velocity estimator does the AVSDC need at the printed gains?

For tlc and tcc as shipped (Φ_b = 1e4, actuator limits ±300 N / ±30 N·m, φ̂_d projected,
controller 5 kHz) and
each camera rate (100 Hz, 1 kHz, the controller's 5 kHz; ``frame_period`` follows the camera) ×
each ẏ estimator (``model``, ``finite_difference``, ``fused``): converged or not (final
|Δy| < 1 px), the largest image-point distance to the *unlimited continuous* reference
(``wmr-fmu reference``, Φ_b = 1e4) over t ∈ [1.5 s, T], and the peak commanded force and torque
(the controller's output; the plant applies at most the limits). Then the shipped setting
(100 Hz, ``fused``) for other actuator limits, with φ̂_d projected and free as in (48): how
sensitive convergence is to them. Last, per-element initial estimates (the paper's uniform 0.8
makes the nominal model of ``fused`` exact): ``--draws`` random factors f_i ~ U(0.65, 1.25);
there the image error itself (max |Δy| over [1.5 s, T], final |Δy|) is reported — the
continuous reference from such estimates takes minutes per draw (stiff).

Runs through ``wmr_fmu.sampled`` (the scenario's loop without FMI; bit-identical to the
co-simulation, ``tests/test_sampled_reference.py``), so the whole table takes about a minute.
Run: ``.venv/bin/python benchmarks/avsdc_estimators.py [--stop-time 6]``
"""

from __future__ import annotations

import argparse
import random
from pathlib import Path

import numpy as np

from wmr_fmu.model import RobotParameters, camera_from_preset
from wmr_fmu.model.settings import estimates_with_factors
from wmr_fmu.reference import get_scenario, simulate
from wmr_fmu.sampled import simulate_sampled
from wmr_fmu.scenario import Scenario, load_scenario, with_overrides, with_steps

REPO = Path(__file__).resolve().parents[1]
CAMERAS = (("100 Hz", "0.01"), ("1 kHz", "0.001"), ("5 kHz (controller)", "0.0002"))
ESTIMATORS = ("model", "finite_difference", "fused")
LIMITS = ((150, 15), (200, 20), (250, 25), (300, 30), (500, 50), (1000, 100))


def variant(name: str, stop: float, camera: str, estimator: str,
            limits: tuple[float, float] | None = None, extra: tuple[str, ...] = ()) -> Scenario:
    sc = with_steps(load_scenario(REPO / "scenarios" / f"{name}.toml"), {"camera": camera})
    sets = [f"controller.frame_period={float(camera)!r}",
            f"controller.velocity_estimator={estimator}", *extra]
    if limits is not None:
        sets += [f"plant.max_force={float(limits[0])!r}", f"plant.max_torque={float(limits[1])!r}"]
    return with_overrides(sc, sets, stop_time=stop)


def row(sc: Scenario, ref_time: np.ndarray, ref: dict[str, np.ndarray]) -> str:
    r = simulate_sampled(sc)
    n = len(r.time)
    d = np.hypot(r.columns["camera.u"] - np.interp(r.time, ref_time, ref["camera.u"]),
                 r.columns["camera.v"] - np.interp(r.time, ref_time, ref["camera.v"]))
    late = r.time >= 1.5 - 1e-9
    err = r.columns["controller.image_error_norm"]
    ok = r.status == "ok" and n and bool(err[-1] < 1.0) and float(r.time[-1]) >= float(sc.stop_time)
    f = float(np.max(np.abs(r.columns["controller.force_cmd"])))
    t = float(np.max(np.abs(r.columns["controller.torque_cmd"])))
    far = float(d[late].max()) if late.any() else float("inf")
    return (f"{'yes' if ok else 'NO':4s} {far:10.3g} {f:10.3g} {t:10.3g}"
            + ("" if r.status == "ok" else f"  ({r.message[:50]})"))


def draws(name: str, stop: float, count: int) -> None:
    print(f"{name}, per-element initial estimates f ~ U(0.65, 1.25):")
    for draw in range(count):
        rng = random.Random(draw + 1)
        fa = [rng.uniform(0.65, 1.25) for _ in range(8)]
        fb = [rng.uniform(0.65, 1.25) for _ in range(5)]
        est = estimates_with_factors(camera_from_preset("upcc"), 0.3, fa, fb,
                                     robot=RobotParameters())
        sets = tuple(f"controller.phi_a_initial_{i}={x!r}"
                     for i, x in enumerate(est.phi_a_initial, 1)) + tuple(
            f"controller.phi_b_initial_{i}={x!r}" for i, x in enumerate(est.phi_b_initial, 1))
        for label, camera in CAMERAS[:2]:
            for e in ESTIMATORS:
                r = simulate_sampled(variant(name, stop, camera, e, extra=sets))
                err = r.columns["controller.image_error_norm"]
                late = r.time >= 1.5 - 1e-9
                ok = r.status == "ok" and bool(err[-1] < 1.0)
                print(f"  draw {draw + 1} camera {label:7s} {e:17s} {'yes' if ok else 'NO':4s} "
                      f"max |Δy| after 1.5 s {float(err[late].max()):9.3g} px, final "
                      f"{float(err[-1]):9.3g} px", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=6.0)
    ap.add_argument("--draws", type=int, default=5)
    ap.add_argument("--draws-only", action="store_true", help="only the per-element draws")
    ap.add_argument("names", nargs="*", default=["tlc", "tcc"])
    args = ap.parse_args()
    stop = args.stop_time
    head = f"{'':34s} {'conv':4s} {'max|y−y_ref|':>10s} {'peak F':>10s} {'peak T':>10s}"
    for name in args.names:
        if args.draws_only:
            draws(name, stop, args.draws)
            continue
        ref = simulate(get_scenario(name), stop_time=stop)
        print(f"\n{name}: T = {stop:g} s, distance to the continuous reference over [1.5 s, T] [px], "
              f"peak commands [N, N·m]; reference {ref.status}")
        print(head)
        for label, camera in CAMERAS:
            for est in ESTIMATORS:
                print(f"  camera {label:18s} {est:17s} "
                      f"{row(variant(name, stop, camera, est), ref.time, ref.columns)}", flush=True)
        print(f"{name}, camera 100 Hz, fused, other actuator limits:")
        for lim in LIMITS:
            for label, extra in (("φ̂_d projected", ()),
                                 ("φ̂_d free (48)", ("controller.phi_d_bounded=false",))):
                sc = variant(name, stop, "0.01", "fused", lim, extra)
                print(f"  ±{lim[0]:5g} N, ±{lim[1]:4g} N·m {label:16s} "
                      f"{row(sc, ref.time, ref.columns)}", flush=True)
        draws(name, stop, args.draws)


if __name__ == "__main__":
    main()
