"""The master with FMI 3.0 FMUs: co-simulation (FMU3Slave), mixed FMI 2 + FMI 3 systems, the
checks on FMI 3.0 types, failures, observers, SSP round trip, and model exchange (FMU3Model
integrated by the master's RK4).

The FMI 3.0 FMUs are twins of the FMI 2.0 test FMUs built with pythonfmu3
(``tests/master_fmus3``, :mod:`master_support3`): the same equations, so a system's
``result.csv`` must be the same bytes whichever FMI version each instance uses.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from master_support import build_test_fmu
from master_support3 import build_all_test_fmus3

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.master import Master, SimulationFailedError, load_system, run_scenario
from wmr_fmu.master.observers import Observer
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.scenario import load_scenario


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """FMI 2.0 (``ramp``, ``gain``, …) and FMI 3.0 (``ramp3``, ``gain3``, …) test FMUs."""
    out = tmp_path_factory.mktemp("fmi3_fmus")
    built = {m.removeprefix("wmrtest3_") + "3": p
             for m, p in build_all_test_fmus3(out / "fmi3").items()}
    for m in ("wmrtest_ramp", "wmrtest_gain", "wmrtest_integrator", "wmrtest_counter"):
        built[m.removeprefix("wmrtest_")] = build_test_fmu(m, out / "fmi2")
    return built


def write(tmp_path: Path, text: str, name: str = "case") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(text, encoding="utf-8")
    return p


def columns(csv: Path) -> dict[str, np.ndarray]:
    names, data = read_result_csv(csv)
    return {n: data[:, i] for i, n in enumerate(names)}


CHAIN = """stop_time = 2.0
output_interval = 0.05
coupling = "{coupling}"
connections = ["ramp.y -> gain.u", "gain.y -> integ.u"]
[instances.ramp]
fmu = "{ramp}"
step = 0.05
parameters = {{ slope = 0.7, offset = 0.1 }}
[instances.gain]
fmu = "{gain}"
step = 0.025
parameters = {{ k = 3.1 }}
[instances.integ]
fmu = "{integ}"
step = 0.1
parameters = {{ x0 = 0.3 }}
"""


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_fmi3_and_mixed_systems_give_the_fmi2_bytes(tmp_path: Path, fmus: dict[str, Path],
                                                    coupling: str) -> None:
    """Every choice of FMI 2 / FMI 3 per instance of ramp → gain (feed-through) → integrator:
    the same result.csv, byte for byte, under both couplings."""
    results = {}
    for versions in itertools.product("23", repeat=3):
        paths = {name: fmus[name + ("3" if v == "3" else "")]
                 for name, v in zip(("ramp", "gain", "integrator"), versions, strict=True)}
        p = write(tmp_path, CHAIN.format(coupling=coupling, ramp=paths["ramp"], gain=paths["gain"],
                                         integ=paths["integrator"]), f"chain{''.join(versions)}")
        result = run_scenario(load_scenario(p), tmp_path / f"out{''.join(versions)}",
                              progress=False)
        assert result.meta["status"] == "ok"
        results["".join(versions)] = result.csv_path.read_bytes()
    reference = results["222"]
    cols = columns(tmp_path / "out222" / "result.csv")
    assert cols["integ.x"][-1] != cols["integ.x"][0]  # something happened
    assert {k for k, v in results.items() if v != reference} == set()


def test_fmi3_types_int32_boolean_enumeration(tmp_path: Path, fmus: dict[str, Path]) -> None:
    """FMI 2 Integer/Boolean outputs feed FMI 3 Int32/Boolean inputs; an Enumeration parameter
    is set by item name; Int32, Boolean and Enumeration outputs are recorded."""
    text = f"""stop_time = 0.5
output_interval = 0.1
connections = ["src.steps -> c3.count", "src.odd -> c3.flag", "c3.steps -> sink.count",
               "c3.odd -> sink.flag"]
[instances.src]
fmu = "{fmus['counter']}"
step = 0.1
[instances.c3]
fmu = "{fmus['counter3']}"
step = 0.1
parameters = {{ mode = "fast" }}
[instances.sink]
fmu = "{fmus['counter']}"
step = 0.1
"""
    result = run_scenario(load_scenario(write(tmp_path, text)), tmp_path / "out", progress=False)
    cols = columns(result.csv_path)
    n = np.arange(6)
    assert np.array_equal(cols["c3.steps"], 2 * n)  # mode fast = 2
    assert np.array_equal(cols["c3.level"], np.full(6, 2))
    assert np.array_equal(cols["c3.odd"], n % 2)
    # derived Gauss–Seidel: over the step ending at t the inputs were the sources' values at
    # t - h (src.steps = k - 1 at step k)
    assert np.array_equal(cols["c3.seen_count"][1:], n[:-1])
    assert np.array_equal(cols["c3.seen_flag"][1:], n[:-1] % 2)
    assert np.array_equal(cols["sink.seen_count"][1:], 2 * n[:-1])
    assert np.array_equal(cols["c3.y"], n.astype(float))
    # by value: the same run
    by_value = write(tmp_path, text.replace('mode = "fast"', "mode = 2"), "byvalue")
    again = run_scenario(load_scenario(by_value), tmp_path / "out2", progress=False)
    assert again.csv_path.read_bytes() == result.csv_path.read_bytes()
    assert result.meta["instances"]["c3"]["steps_done"] == 5
    assert result.meta["instances"]["c3"]["freed"] is True


@pytest.mark.parametrize(("edit", "message"), [
    ('mode = "medium"', r"parameters\.mode: 'medium' is not an item of the Enumeration "
                        r"\(items: slow, fast\)"),
    ("mode = 3", r"parameters\.mode: 3 is not the value of an item of the Enumeration "
                 r"\(items: slow = 1, fast = 2\)"),
    ("mode = 1.5", r"parameters\.mode: Enumeration parameter needs an integer or an item name"),
    ("y = 1.0", r"'c3\.y' is an output, not a parameter"),
    ("nope = 1", r"unknown parameter: c3 \(WmrTest3Counter\) has no variable 'nope'"),
])
def test_fmi3_parameter_checks(tmp_path: Path, fmus: dict[str, Path], edit: str,
                               message: str) -> None:
    text = f"""stop_time = 0.5
output_interval = 0.1
[instances.c3]
fmu = "{fmus['counter3']}"
step = 0.1
parameters = {{ {edit} }}
"""
    with pytest.raises(WmrFmuError, match=message):
        load_system(load_scenario(write(tmp_path, text)))


@pytest.mark.parametrize(("connection", "message"), [
    ("ramp.y -> c3.count", r"type mismatch: 'ramp\.y' is Float64, 'c3\.count' is Int32"),
    ("src.steps -> c3.flag", r"type mismatch: 'src\.steps' is Integer, 'c3\.flag' is Boolean"),
    ("c3.y -> integ.u", r"unit mismatch: 'c3\.y' is \[None\], 'integ\.u' is \[m\]|^$"),
    ("c3.count -> integ.u", r"source 'c3\.count' is an input, not an output"),
    ("ramp.z -> integ.u", r"source 'ramp\.z': ramp \(WmrTest3Ramp\) has no variable 'z'"),
    ("src.last_time -> integ3.u", r"unit mismatch: 'src\.last_time' is \[s\], 'integ3\.u' is \[m\]"),
])
def test_fmi3_connection_checks(tmp_path: Path, fmus: dict[str, Path], connection: str,
                                message: str) -> None:
    """Ports, causality, types (named as the FMU names them) and units across FMI 2 and 3."""
    text = f"""stop_time = 0.5
output_interval = 0.1
connections = ["{connection}"]
[instances.ramp]
fmu = "{fmus['ramp3']}"
step = 0.1
[instances.src]
fmu = "{fmus['counter']}"
step = 0.1
[instances.c3]
fmu = "{fmus['counter3']}"
step = 0.1
[instances.integ]
fmu = "{fmus['integrator']}"
step = 0.1
[instances.integ3]
fmu = "{fmus['integrator3']}"
step = 0.1
"""
    p = write(tmp_path, text)
    if message.endswith("|^$"):  # an undeclared unit connects to anything
        load_system(load_scenario(p)).cleanup()
        return
    with pytest.raises(WmrFmuError, match=message):
        load_system(load_scenario(p))


def test_fmi_keys(tmp_path: Path, fmus: dict[str, Path]) -> None:
    base = f"""stop_time = 0.5
output_interval = 0.1
{{top}}
[instances.ramp]
fmu = "{fmus['ramp']}"
step = 0.1
{{inst}}
"""
    with pytest.raises(WmrFmuError, match=r"case\.toml: fmi: must be 2 or 3 \(the FMI version\), "
                                          "got 4"):
        load_scenario(write(tmp_path, base.format(top="fmi = 4", inst="")))
    with pytest.raises(WmrFmuError, match=r"instances\.ramp\.solver_steps: must be >= 1"):
        load_scenario(write(tmp_path, base.format(top="", inst="solver_steps = 0")))
    # a file is what it is: an instance that asks for another version is refused
    sc = load_scenario(write(tmp_path, base.format(top="", inst="fmi = 3")))
    assert sc.fmi_of("ramp") == 3
    with pytest.raises(WmrFmuError, match=r"instances\.ramp\.fmi: asks for FMI 3\.0 but "
                                          r".*WmrTestRamp\.fmu is FMI 2\.0"):
        load_system(sc)
    with pytest.raises(WmrFmuError, match=r"instances\.ramp\.solver_steps: only for a model "
                                          r"exchange FMU; .*WmrTestRamp\.fmu is a co-simulation"):
        load_system(load_scenario(write(tmp_path, base.format(top="", inst="solver_steps = 2"))))
    # the scenario's fmi applies to our FMUs by name: a given file is left as it is
    sc = load_scenario(write(tmp_path, base.format(top="fmi = 3", inst="")))
    assert sc.fmi_of("ramp") == 3
    load_system(sc).cleanup()


def test_fmi3_resolver_gets_the_version(tmp_path: Path, fmus: dict[str, Path]) -> None:
    """An instance naming an FMU (not a path) is resolved with ``fmi=3`` when it asks for 3."""
    asked = []

    def resolve(name: str, fmi: int = 2) -> Path:
        asked.append((name, fmi))
        return fmus[name + ("3" if fmi == 3 else "")]

    text = """stop_time = 0.5
output_interval = 0.1
fmi = 3
connections = ["ramp.y -> gain.u"]
[instances.ramp]
fmu = "ramp"
step = 0.1
[instances.gain]
fmu = "gain"
step = 0.1
fmi = 2
"""
    system = load_system(load_scenario(write(tmp_path, text)), resolve)
    try:
        assert asked == [("ramp", 3), ("gain", 2)]
        assert system.instance_fmu["ramp"].fmi_version == 3
        assert system.instance_fmu["gain"].fmi_version == 2
    finally:
        system.cleanup()


class CallNames(Observer):
    """Collects the names of the wrapped FMI functions."""

    def __init__(self) -> None:
        self.names: set[tuple[str, str]] = set()
        self.rows = 0

    def wrap_call(self, instance, function, call):  # type: ignore[no-untyped-def]
        self.names.add((instance, function))
        return call

    def sample(self, t, row):  # type: ignore[no-untyped-def]
        self.rows += 1


def test_fmi3_observers_and_memory(tmp_path: Path, fmus: dict[str, Path]) -> None:
    text = CHAIN.format(coupling="gauss-seidel", ramp=fmus["ramp3"], gain=fmus["gain"],
                        integ=fmus["integrator3"])
    obs = CallNames()
    system = load_system(load_scenario(write(tmp_path, text)))
    result = Master(system, None, progress=False, observers=[obs]).run()
    assert result.meta["status"] == "ok"
    assert obs.rows == 41
    assert {("ramp", "fmi3DoStep"), ("ramp", "fmi3GetFloat64"), ("integ", "fmi3SetFloat64"),
            ("gain", "fmi2DoStep"), ("gain", "fmi2SetReal")} <= obs.names


FAILING = """stop_time = 1.0
output_interval = 0.1
connections = ["ramp.y -> integ.u"]
[instances.ramp]
fmu = "{ramp}"
step = 0.1
[instances.integ]
fmu = "{integ}"
step = 0.1
parameters = {{ x0 = {x0} }}
"""


def test_fmi3_failure_stops_the_run_and_frees(tmp_path: Path, fmus: dict[str, Path]) -> None:
    """An FMI 3 FMU whose step raises: the run stops naming the instance and fmi3DoStep,
    the rows before are kept, every other instance is terminated and freed."""
    script = tmp_path / "wmrtest3_boom.py"
    source = (Path(__file__).parent / "master_fmus3" / "wmrtest3_integrator.py").read_text()
    script.write_text(source.replace("class WmrTest3Integrator", "class WmrTest3Boom").replace(
        "        self.x = self.x + step_size * self.u\n",
        "        self.x = self.x + step_size * self.u\n"
        "        if current_time >= 0.45:\n"
        "            raise RuntimeError('boom at %g' % current_time)\n"), encoding="utf-8")
    from pythonfmu3.builder import FmuBuilder

    boom = Path(FmuBuilder.build_FMU(script, dest=tmp_path / "boom"))
    p = write(tmp_path, FAILING.format(ramp=fmus["ramp3"], integ=boom, x0=0.0))
    with pytest.raises(SimulationFailedError, match=r"instance 'integ' returned (Error|Fatal) "
                                                    r"from fmi3DoStep at t = 0\.5 s.*boom at 0\.5"
                                                    r".*results up to t = 0\.5 s") as info:
        run_scenario(load_scenario(p), tmp_path / "out", progress=False)
    meta = info.value.meta
    assert meta["status"] == "failed"
    assert meta["instances"]["ramp"]["freed"] is True
    cols = columns(tmp_path / "out" / "result.csv")
    assert cols["time"][-1] == pytest.approx(0.5)


def test_fmi3_ssp_round_trip(tmp_path: Path, fmus: dict[str, Path]) -> None:
    """A mixed system exported as SSP carries its FMI 3.0 FMUs; the import runs them to the
    same bytes."""
    from wmr_fmu.ssp import export_ssp, load_ssp

    text = CHAIN.format(coupling="gauss-seidel", ramp=fmus["ramp3"], gain=fmus["gain"],
                        integ=fmus["integrator3"])
    sc = load_scenario(write(tmp_path, text))
    direct = run_scenario(sc, tmp_path / "direct", progress=False)
    ssp = export_ssp(sc, tmp_path / "chain.ssp")
    imported = load_ssp(ssp, extract_dir=tmp_path / "x")
    again = run_scenario(imported, tmp_path / "again", progress=False)
    assert again.csv_path.read_bytes() == direct.csv_path.read_bytes()
    versions = {n: load_system(imported).instance_fmu[n].fmi_version for n in ("ramp", "gain")}
    assert versions == {"ramp": 3, "gain": 2}


# ----------------------------------------------------------------------- model exchange


DECAY = """stop_time = 2.0
output_interval = 0.5
[instances.decay]
fmu = "{decay}"
step = {h}
solver_steps = {n}
parameters = {{ k = 1.5, x0 = 2.0 }}
"""


def decay_end(tmp_path: Path, fmus: dict[str, Path], h: float, n: int) -> float:
    p = write(tmp_path, DECAY.format(decay=fmus["decay3"], h=h, n=n), f"decay{n}")
    result = run_scenario(load_scenario(p), tmp_path / f"decay{h}_{n}", progress=False)
    assert result.meta["instances"]["decay"]["steps_done"] == round(2.0 / h)
    return float(columns(result.csv_path)["decay.x"][-1])


def test_model_exchange_rk4_exact_recurrence(tmp_path: Path, fmus: dict[str, Path]) -> None:
    """x' = -k x: classical RK4 with step dt multiplies x by 1 - z + z²/2 - z³/6 + z⁴/24
    (z = k dt) per step; the master's RK4 gives that to rounding."""
    h, n, k, x0 = 0.5, 4, 1.5, 2.0
    z = k * h / n
    growth = 1 - z + z * z / 2 - z ** 3 / 6 + z ** 4 / 24
    assert decay_end(tmp_path, fmus, h, n) == pytest.approx(x0 * growth ** (n * 4), rel=1e-13)


def test_model_exchange_converges_with_order_4(tmp_path: Path, fmus: dict[str, Path]) -> None:
    exact = 2.0 * math.exp(-1.5 * 2.0)
    errors = [abs(decay_end(tmp_path, fmus, 0.5, n) - exact) for n in (1, 2, 4, 8)]
    ratios = [a / b for a, b in itertools.pairwise(errors)]
    # order 4: halving the step divides the error by 2^4 = 16 (asymptotically)
    assert all(13.0 < r < 19.0 for r in ratios[1:]), ratios
    assert errors[-1] < 1e-5


def test_model_exchange_with_held_input(tmp_path: Path, fmus: dict[str, Path]) -> None:
    """An FMI 2 ramp feeds the ME FMU's input, held over each communication step: with k = 0,
    x' = u and RK4 integrates the held constant exactly: x(t + h) = x(t) + h u(t)."""
    text = f"""stop_time = 1.0
output_interval = 0.1
connections = ["ramp.y -> decay.u"]
[instances.ramp]
fmu = "{fmus['ramp']}"
step = 0.1
parameters = {{ slope = 1.0, offset = 0.0 }}
[instances.decay]
fmu = "{fmus['decay3']}"
step = 0.1
solver_steps = 3
parameters = {{ k = 0.0, x0 = 0.0 }}
"""
    result = run_scenario(load_scenario(write(tmp_path, text)), tmp_path / "out", progress=False)
    cols = columns(result.csv_path)
    t, x = cols["time"], cols["decay.x"]
    # x(t_j) = sum over earlier steps of h * ramp(t_i) = h² (0 + 1 + … + (j - 1))
    j = np.round(t / 0.1)
    assert np.allclose(x, 0.01 * j * (j - 1) / 2, rtol=0, atol=1e-14)
    assert result.meta["instances"]["decay"]["freed"] is True
    decay = result.meta["instances"]["decay"]
    assert (decay["fmi"], decay["interface"]) == (3, "me")
    assert (result.meta["instances"]["ramp"]["fmi"], result.meta["instances"]["ramp"]["interface"]
            ) == (2, "cs")


def test_model_exchange_plant_reproduces_the_cs_plant(tmp_path: Path, fmus: dict[str, Path],
                                                      built_fmus: dict[str, Path]) -> None:
    """upcc (2 s) with the plant an FMI 3.0 model exchange unicycle whose derivatives are
    WmrPlant's own (kinematic mode), integrated by the master's RK4 with solver_steps = the CS
    plant's substeps: every column both have is the same, bit for bit."""
    from interop_support import SCENARIOS, resolver

    from wmr_fmu.scenario import with_overrides

    cs = with_overrides(load_scenario(SCENARIOS / "upcc.toml"), stop_time="2.0")
    ref = run_scenario(cs, tmp_path / "cs", resolve_fmu=resolver(built_fmus), progress=False)
    text = (SCENARIOS / "upcc.toml").read_text(encoding="utf-8")
    plant = text.index("[instances.plant]")
    end = text.index("[instances.camera]")
    text = (text[:plant] + f'[instances.plant]\nfmu = "{fmus["unicycle3"]}"\nstep = 0.005\n'
            "solver_steps = 5\nparameters = { x0 = 0.1, y0 = 0.1, theta0 = 0.0, "
            "feature_offset = 0.3 }\n\n" + text[end:])
    me = with_overrides(load_scenario(write(tmp_path, text, "upcc_me")), stop_time="2.0")
    got = run_scenario(me, tmp_path / "me", resolve_fmu=resolver(built_fmus), progress=False)
    assert got.meta["instances"]["plant"]["interface"] == "me"
    a, b = columns(ref.csv_path), columns(got.csv_path)
    common = sorted(set(a) & set(b))
    assert len(common) == len(b) and len(b) == len(a) - 2  # all but the plant's v and omega
    assert b["plant.x_b"][-1] != b["plant.x_b"][0]
    for name in common:
        assert np.array_equal(a[name], b[name]), name


def test_fmi3_hang_is_caught_by_the_step_watchdog(tmp_path: Path, fmus: dict[str, Path]) -> None:
    """``--step-timeout`` watches the FMI 3.0 calls too: an FMI 3 step that never returns ends
    the run with exit status 3, the rows before it and meta.json status ``timeout``."""
    import json
    import subprocess
    import sys

    from pythonfmu3.builder import FmuBuilder

    script = tmp_path / "wmrtest3_hang.py"
    source = (Path(__file__).parent / "master_fmus3" / "wmrtest3_integrator.py").read_text()
    script.write_text(source.replace("class WmrTest3Integrator", "class WmrTest3Hang").replace(
        "        self.x = self.x + step_size * self.u\n",
        "        self.x = self.x + step_size * self.u\n"
        "        while current_time >= 0.45:\n"
        "            pass\n"), encoding="utf-8")
    hang = Path(FmuBuilder.build_FMU(script, dest=tmp_path / "hang"))
    p = write(tmp_path, FAILING.format(ramp=fmus["ramp3"], integ=hang, x0=0.0))
    done = subprocess.run([sys.executable, "-m", "wmr_fmu.cli", "run", str(p), "--no-plots",
                           "--no-progress", "--step-timeout", "1", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 3, done.stderr
    meta = json.loads((tmp_path / "out" / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "timeout"
    assert (meta["failure"]["instance"], meta["failure"]["function"]) == ("integ", "fmi3DoStep")
    assert columns(tmp_path / "out" / "result.csv")["time"][-1] == pytest.approx(0.4)


def _decay_variant(tmp_path: Path, cls: str, *edits: tuple[str, str]) -> Path:
    """The model exchange test FMU ``master_fmus3/wmrtest3_decay.py`` as class ``cls`` with the
    source replacements ``edits`` (each ``(old, new)``, which must occur), built with pythonfmu3."""
    from pythonfmu3.builder import FmuBuilder

    source = (Path(__file__).parent / "master_fmus3" / "wmrtest3_decay.py").read_text()
    source = source.replace("class WmrTest3Decay", f"class {cls}")
    for old, new in edits:
        assert old in source, old
        source = source.replace(old, new)
    script = tmp_path / f"{cls.lower()}.py"
    script.write_text(source, encoding="utf-8")
    return Path(FmuBuilder.build_FMU(script, dest=tmp_path / cls.lower()))


def _beside_a_ramp(fmus: dict[str, Path], name: str, fmu: Path) -> str:
    """A 1 s scenario of the FMI 3.0 ramp and instance ``name`` of ``fmu``, both at 0.1 s."""
    return f"""stop_time = 1.0
output_interval = 0.1
[instances.ramp]
fmu = "{fmus['ramp3']}"
step = 0.1
[instances.{name}]
fmu = "{fmu}"
step = 0.1
"""


def test_model_exchange_with_event_indicators_is_refused(tmp_path: Path,
                                                         fmus: dict[str, Path]) -> None:
    """State events are not handled: one line naming the instance, every instance freed."""
    events = _decay_variant(tmp_path, "WmrTest3Events", (
        "variability=Fmi3Variability.continuous, derivative=1))",
        "variability=Fmi3Variability.continuous, derivative=1),\n"
        "                               has_event_indicator=True)"), (
        "    def get_continuous_state_derivatives(self):",
        "    def get_event_indicators(self):\n        return [self.x]\n\n"
        "    def get_continuous_state_derivatives(self):"))
    text = _beside_a_ramp(fmus, "ev", events)
    with pytest.raises(WmrFmuError, match=r"'ev' \(WmrTest3Events\) declares event indicators "
                                          r"\(1\); the master's model exchange integrator"):
        run_scenario(load_scenario(write(tmp_path, text)), tmp_path / "out", progress=False)
    import json

    meta = json.loads((tmp_path / "out" / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "error"
    assert meta["instances"]["ramp"]["freed"] and meta["instances"]["ev"]["freed"]


def test_model_exchange_failure_names_the_call(tmp_path: Path, fmus: dict[str, Path]) -> None:
    """A model exchange FMU that fails mid-step (its ``set_time`` raises at a stage time): the
    run stops naming the instance, the failing FMI function and its status as returned (after
    Fatal the instance is not freed). (Not the derivatives: pythonfmu3 0.3's stock binary
    crashes the process when ``get_continuous_state_derivatives`` raises.)"""
    bad = _decay_variant(tmp_path, "WmrTest3BadDer", (
        "    def get_continuous_state_derivatives(self):\n",
        "    def set_time(self, time):\n"
        "        if time >= 0.45:\n"
        "            raise RuntimeError('bad time %g' % time)\n"
        "        self.time = time\n\n"
        "    def get_continuous_state_derivatives(self):\n"))
    text = _beside_a_ramp(fmus, "bad", bad)
    with pytest.raises(SimulationFailedError, match=r"instance 'bad' returned (Error|Fatal) from "
                                                    r"fmi3SetTime at t = 0\.4 s.*bad time 0\.45"
                                                    ) as info:
        run_scenario(load_scenario(write(tmp_path, text)), tmp_path / "out", progress=False)
    meta = info.value.meta
    status = meta["failure"]["status"]
    assert meta["instances"]["bad"]["freed"] is (status != "Fatal")
    assert meta["instances"]["ramp"]["freed"] is True
    assert columns(tmp_path / "out" / "result.csv")["time"][-1] == pytest.approx(0.4)


def test_fmi3_terminate_simulation_stops_the_run(tmp_path: Path, fmus: dict[str, Path]) -> None:
    """An FMI 3 step that returns OK with ``terminateSimulation``: the run stops there like a
    Discard of fmi3DoStep (rows up to that point kept, every instance terminated and freed)."""
    from pythonfmu3.builder import FmuBuilder

    script = tmp_path / "wmrtest3_quit.py"
    source = (Path(__file__).parent / "master_fmus3" / "wmrtest3_integrator.py").read_text()
    script.write_text(source.replace("class WmrTest3Integrator", "class WmrTest3Quit").replace(
        "from pythonfmu3 import ", "from pythonfmu3 import Fmi3StepResult, ").replace(
        "        self.x = self.x + step_size * self.u\n        return True\n",
        "        self.x = self.x + step_size * self.u\n"
        "        return Fmi3StepResult(terminateSimulation=current_time >= 0.55)\n"),
        encoding="utf-8")
    quit_fmu = Path(FmuBuilder.build_FMU(script, dest=tmp_path / "quit"))
    p = write(tmp_path, FAILING.format(ramp=fmus["ramp3"], integ=quit_fmu, x0=0.0))
    with pytest.raises(SimulationFailedError, match=r"instance 'integ' returned Discard from "
                                                    r"fmi3DoStep \(terminateSimulation\) at "
                                                    r"t = 0\.6 s") as info:
        run_scenario(load_scenario(p), tmp_path / "out", progress=False)
    meta = info.value.meta
    assert meta["instances"]["integ"]["freed"] and meta["instances"]["ramp"]["freed"]
    assert columns(tmp_path / "out" / "result.csv")["time"][-1] == pytest.approx(0.6)
