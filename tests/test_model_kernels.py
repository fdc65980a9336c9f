"""The compiled kernels of the runtime (``fmi_runtime/wmr_kernels.c``) are the Python functions,
bit for bit.

The runtime binary is compiled as a build compiles it and loaded into this process by ctypes; its
exported ``wmr_kernels_module()`` hands over the module ``_wmr_kernels`` the runtime puts into an
FMU's interpreter. ``avsdc_terms`` and ``rk4_dynamic`` are called on 10⁵ random inputs each —
ordinary values, ±0, NaN, ±inf, huge and subnormal numbers, estimates at, beyond and on frozen
bounds, zero masses — and every result is compared with the Python function's by its bits
(``float.hex``; -0.0 told from 0.0; any NaN compared as NaN). Where the Python raises the kernel
must decline (None: the slave then runs the Python, which raises), and nowhere else.
"""

from __future__ import annotations

import ctypes
import math
import random
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import pytest

from wmr_fmu import fmubuild
from wmr_fmu.fmu_contract import avsdc_kernel
from wmr_fmu.model.avsdc import AvsdcController, AvsdcGains, AvsdcTerms, avsdc_terms
from wmr_fmu.model.avskc import SINGULAR_TOLERANCE, SingularInteractionError
from wmr_fmu.model.camera import camera_from_preset
from wmr_fmu.model.projection import ParameterBox
from wmr_fmu.model.robot import (
    ActuatorLimits,
    PlantModel,
    RobotParameters,
    SinusoidalDisturbance,
    rk4_dynamic,
)
from wmr_fmu.model.settings import estimates_with_factors

N = 100_000
RAISES = (ValueError, ZeroDivisionError, OverflowError)
SPECIAL = (0.0, -0.0, math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -5e-324, 1.0)


def bits(value: object) -> object:
    """A hashable image of a result that tells every double apart (−0.0 from 0.0)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, float):
        return "nan" if math.isnan(value) else value.hex()
    if isinstance(value, tuple):
        return ("tuple", *(bits(v) for v in value))
    if isinstance(value, list):
        return ("list", *(bits(v) for v in value))
    raise TypeError(type(value))


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def kernels(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    binary = fmubuild.compile_runtime(tmp_path_factory.mktemp("runtime"), request.param)
    assert binary is not None, "these tests need a C compiler (as the FMU builds do)"
    library = ctypes.PyDLL(str(binary))
    make = library.wmr_kernels_module
    make.restype = ctypes.py_object
    module = make()
    assert module.__name__ == "_wmr_kernels"
    return module


def number(rng: random.Random, special: float = 0.05) -> float:
    if rng.random() < special:
        return rng.choice(SPECIAL)
    return rng.uniform(-2.0, 2.0) * 10.0 ** rng.randint(-3, 3)


def box(rng: random.Random, n: int) -> ParameterBox:
    lower, upper = [], []
    for _ in range(n):
        a = rng.uniform(-3.0, 3.0)
        b = a if rng.random() < 0.2 else a + rng.uniform(0.0, 2.0)  # frozen elements
        lower.append(a)
        upper.append(b)
    return ParameterBox(tuple(lower), tuple(upper))


def estimate(rng: random.Random, b: ParameterBox) -> list[float]:
    out = []
    for lo, hi in zip(b.lower, b.upper, strict=True):
        r = rng.random()
        out.append(lo if r < 0.2 else hi if r < 0.4 else lo - 1.0 if r < 0.45 else hi + 1.0 if r < 0.5
                   else number(rng, 0.02) if r < 0.6 else rng.uniform(lo, hi))
    return out


def python_or_raises(function: Callable[..., Any], *args: Any) -> Any:
    try:
        return function(*args)
    except RAISES:
        return None


def test_avsdc_terms_bit_for_bit(kernels: Any) -> None:
    rng = random.Random(14)
    c_terms = kernels.avsdc_terms
    compared = declined = 0
    for i in range(N):
        if i % 500 == 0:  # new gains and boxes now and then
            gains = AvsdcGains(*(rng.uniform(0.1, 10.0) * 10.0 ** rng.randint(-1, 4) for _ in range(6)))
            box_a, box_b = box(rng, 8), box(rng, 5)
            consts = (gains.gamma, gains.beta_tau, gains.beta_y, gains.adaptation_gain_a,
                      gains.adaptation_gain_b, gains.adaptation_gain_d, SINGULAR_TOLERANCE,
                      *box_a.lower, *box_a.upper, *box_b.lower, *box_b.upper)
        pa, pb = estimate(rng, box_a), estimate(rng, box_b)
        pd = [number(rng) for _ in range(5)]
        vecs = [(number(rng), number(rng)) for _ in range(5)]
        scalars = [number(rng) for _ in range(5)]
        if i % 7 == 0:  # near-zero rates and commands: the projection's ±0 cases
            scalars[3] = rng.choice((0.0, -0.0))
            vecs[1] = (rng.choice((0.0, -0.0)), rng.choice((0.0, -0.0)))
        args = (pa, pb, pd, *vecs, *scalars)
        expected = python_or_raises(avsdc_terms, *args, gains, box_a, box_b)
        got = c_terms(consts, *args)
        if expected is None:
            assert got is None, args
            declined += 1
            continue
        assert got is not None, args
        assert bits(tuple(AvsdcTerms._make(got))) == bits(tuple(expected)), args
        compared += 1
    assert compared > N // 2 and declined > 100  # both sides exercised


def test_rk4_dynamic_bit_for_bit(kernels: Any) -> None:
    rng = random.Random(58)
    c_rk4 = kernels.rk4_dynamic
    compared = declined = 0
    for i in range(N):
        state = [number(rng, 0.01) for _ in range(5)]
        t0 = abs(number(rng, 0.01))
        h = rng.choice((1e-4, 2e-4, 1e-3, 0.01, number(rng, 0.05)))
        substeps = rng.choice((1, 1, 2, 3, 10)) if i % 200 else rng.choice((0, -1))
        u1, u2, f1, f2 = (number(rng, 0.02) for _ in range(4))
        constants = tuple(0.0 if rng.random() < 0.005 else rng.uniform(0.01, 20.0)
                          for _ in range(5))
        dist = None
        if rng.random() < 0.5:
            dist = SimpleNamespace(amplitude=number(rng, 0.02), rate=number(rng, 0.02),
                                   phase=number(rng, 0.02))
        args = (state, t0, h, substeps, u1, u2, f1, f2, constants)
        expected = python_or_raises(rk4_dynamic, *args, dist)
        got = c_rk4(*args, None if dist is None else (dist.amplitude, dist.rate, dist.phase))
        if expected is None:
            assert got is None, args
            declined += 1
            continue
        if substeps <= 0:  # Python: no step, the state list itself; the kernel declines
            assert got is None
            continue
        assert got is not None, args
        assert bits(got) == bits(expected), args
        compared += 1
    assert compared > N // 2 and declined > 50


def test_kernels_decline_what_they_do_not_take(kernels: Any) -> None:
    consts = (1.0,) * 33
    assert kernels.avsdc_terms(consts, [1.0] * 7, [1.0] * 5, [1.0] * 5, *([(0.0, 0.0)] * 5),
                               0.0, 0.0, 0.0, 0.0, 0.0) is None  # φ_a of 7
    assert kernels.avsdc_terms() is None
    assert kernels.rk4_dynamic([0.0] * 5, 0.0, 0.1, 1.5, 0.0, 0.0, 0.0, 0.0, (1.0,) * 5, None) is None
    assert kernels.rk4_dynamic([0.0] * 5, 0.0, 0.1, 1, 0.0, 0.0, 0.0, 0.0, (1.0,) * 5,
                               (1.0, 2.0)) is None
    assert kernels.rk4_dynamic(["x"] * 5, 0.0, 0.1, 1, 0.0, 0.0, 0.0, 0.0, (1.0,) * 5, None) is None
    assert kernels.rk4_dynamic([0.0] * 5, 0.0, 0.1, 1, 0.0, 0.0, 0.0, 0.0, (1.0,) * 5, None) == [
        0.0, 0.0, 0.0, 0.0, 0.0]


def test_models_step_with_the_kernels_as_without(kernels: Any) -> None:
    """The AVSDC law and the dynamic plant in a closed loop (frames every 1 ms, actuator limits,
    disturbance (58)) with the kernels as the FMUs give them: the same states at every step; and
    the wrapper raises the Python's error where the kernel declines."""
    robot, cam = RobotParameters(), camera_from_preset("pcc")
    est = estimates_with_factors(cam, robot.feature_offset, robot=robot)
    used: list[bool] = []

    def counted(*args: Any) -> Any:
        r = kernels.avsdc_terms(*args)
        used.append(r is not None)
        return r

    def run(with_kernels: bool) -> list[object]:
        law = AvsdcController(AvsdcGains(adaptation_gain_b=1e8), est.box_a, est.box_b,
                              est.phi_a_initial, est.phi_b_initial, est.phi_d_initial,
                              frame_period=1e-3)
        plant = PlantModel(robot, "dynamic", x0=0.05, y0=-0.1, theta0=0.2,
                           limits=ActuatorLimits(max_force=4.0, max_torque=1.5),
                           disturbance=SinusoidalDisturbance())
        if with_kernels:
            law.kernel = avsdc_kernel(law, counted)
            plant.rk4_kernel = kernels.rk4_dynamic
        out: list[object] = []
        y = (0.0, 0.0)
        for k in range(3000):
            t = k * 2e-4
            xb, yb, th, v, w = plant.state
            xp, yp = plant.feature_point()
            if cam.depth(xp, yp) > 0.0:
                u, vv, _ = cam.project(xp, yp)
                y = (u, vv)
            force, torque = law.step(2e-4, y, (310.0 + 20.0 * math.sin(t), 350.0),
                                     (20.0 * math.cos(t), 0.0), (-20.0 * math.sin(t), 0.0),
                                     th, xb, yb, v, w)
            plant.step(1e-4, force, torque, 0.1, -0.1, substeps=2, t=t)
            plant.step(1e-4, force, torque, 0.1, -0.1, substeps=2)
            out.append(bits(tuple(law.get_state()) + tuple(plant.state)))
        return out

    assert run(True) == run(False)
    assert len(used) == 3000 and all(used)
    law = AvsdcController(AvsdcGains(), est.box_a, est.box_b, est.phi_a_initial,
                          est.phi_b_initial, est.phi_d_initial)
    kernel = avsdc_kernel(law, kernels.avsdc_terms)
    assert kernel is not None
    with pytest.raises(SingularInteractionError, match="estimated interaction matrix"):
        kernel([0.0] * 8, [0.0] * 5, [1.0] * 5, (0.0, 0.0), (0.0, 0.0), (1.0, 1.0), (0.0, 0.0),
               (0.0, 0.0), 0.0, 0.0, 0.0, 0.0, 0.0)
