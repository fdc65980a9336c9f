"""The master's step loop in C (:mod:`wmr_fmu.master.cloop`, ``wmrFmi2StepLoop`` of our FMI 2.0
runtime) against the Python loop (``WMR_FMU_STEP_LOOP=python``): the C loop is really used
where it applies (``meta.json`` says ``step_loop``), and every run gives the same bytes either
way — shipped scenarios, a failing FMU mid-run (every instance of upcc, every way of failing:
same rows, same message, same failure in ``meta.json``), a staged read that is a copy (an
observer that reads the table), the test FMUs on our runtime (staging, Integer/Boolean
inputs, multi-rate), and a stop request while the C loop runs.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import pytest
from interop_support import SCENARIOS, resolver
from master_support import CHAIN, build_test_fmu, with_our_runtime

from wmr_fmu.fmu_faults import build_fault_fmus
from wmr_fmu.master import SimulationFailedError, cloop, run_scenario
from wmr_fmu.master.cloop import ENV_SWITCH
from wmr_fmu.master.observers import Observer
from wmr_fmu.scenario import load_scenario, with_overrides
from wmr_fmu.stop import Interrupted, StopRequest

LOOPS = ("c", "python")
UPCC = {"plant": "WmrPlant", "camera": "CameraSensor", "trajectory": "ImageTrajectory",
        "controller": "AvskcController"}


@pytest.fixture(scope="module")
def fault_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Fault-injection builds (:mod:`wmr_fmu.fmu_faults`) of upcc's FMUs."""
    return build_fault_fmus(tmp_path_factory.mktemp("fault_fmus"), UPCC.values())


@pytest.fixture(scope="module")
def native_test_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The master's test FMUs (tests/master_fmus) with our C runtime as their binary."""
    root = tmp_path_factory.mktemp("native_test_fmus")
    return {m.removeprefix("wmrtest_"): with_our_runtime(build_test_fmu(m, root / "stock"),
                                                          root / "ours")
            for m in ("wmrtest_ramp", "wmrtest_gain", "wmrtest_counter", "wmrtest_integrator",
                      "wmrtest_failing")}


def _run(monkeypatch: pytest.MonkeyPatch, loop: str, scenario: object, out: Path,
         fmus: dict[str, Path] | None, **kw: object) -> tuple[dict, bytes]:
    if loop == "python":
        monkeypatch.setenv(ENV_SWITCH, "python")
    else:
        monkeypatch.delenv(ENV_SWITCH, raising=False)
    kw.setdefault("progress", False)
    result = run_scenario(scenario, out, resolve_fmu=resolver(fmus) if fmus else None,
                          **kw)  # type: ignore[arg-type]
    return result.meta, (out / "result.csv").read_bytes()


@pytest.mark.parametrize("name", ["upcc", "tcc"])
def test_the_c_loop_is_used_and_the_python_loop_gives_the_same_bytes(
        name: str, built_fmus: dict[str, Path], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = with_overrides(load_scenario(SCENARIOS / f"{name}.toml"), stop_time="3")
    seen = {}
    for loop in LOOPS:
        meta, data = _run(monkeypatch, loop, scenario, tmp_path / loop, built_fmus)
        assert meta["status"] == "ok" and meta["step_loop"] == loop
        seen[loop] = (data, {n: i["steps_done"] for n, i in meta["instances"].items()},
                      meta["rows"], meta["simulated_until"])
    assert seen["c"] == seen["python"]
    assert seen["c"][1]["plant"] == seen["c"][1]["controller"] * 2 > 0  # (200 and 100 Hz)


@pytest.mark.parametrize("kind", ["error", "discard", "raise", "nan"])
@pytest.mark.parametrize("instance", sorted(UPCC))
def test_a_failing_fmu_mid_run_gives_the_same_rows_and_message_with_both_loops(
        instance: str, kind: str, fault_fmus: dict[str, Path], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = with_overrides(
        load_scenario(SCENARIOS / "upcc.toml"),
        [f'{instance}.fault_kind="{kind}"', f"{instance}.fault_time=0.505"], stop_time="1")
    seen = {}
    for loop in LOOPS:
        out = tmp_path / loop
        with pytest.raises(SimulationFailedError) as info:
            _run(monkeypatch, loop, scenario, out, fault_fmus)
        meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
        assert meta["step_loop"] == loop and meta["status"] == "failed"
        assert meta["failure"]["instance"] == instance
        message = str(info.value).replace(str(out), "OUT")
        seen[loop] = ((out / "result.csv").read_bytes(), message, meta["failure"],
                      meta["simulated_until"], meta["rows"],
                      {n: i["steps_done"] for n, i in meta["instances"].items()},
                      {n: i["freed"] for n, i in meta["instances"].items()})
    assert seen["c"] == seen["python"]
    assert 0.49 < seen["c"][3] <= 0.52 and seen["c"][4] > 40  # (failed in the step at 0.505-0.51)


class _ReadsTable(Observer):
    """An observer that looks at the table after the run: staged outputs go through a staging
    buffer then (no direct stage), and nothing makes the runner leave the C loop."""

    name = "table reader"
    reads_table = True

    def __init__(self) -> None:
        self.last: list[float] = []

    def run_finished(self, run: object) -> None:
        self.last = list(run.table.real_c)  # type: ignore[attr-defined]


def test_staged_reads_through_a_staging_buffer_give_the_same_bytes(
        built_fmus: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = with_overrides(load_scenario(SCENARIOS / "upcc.toml"), stop_time="2")
    seen = {}
    for loop in LOOPS:
        observer = _ReadsTable()
        meta, data = _run(monkeypatch, loop, scenario, tmp_path / loop, built_fmus,
                          observers=[observer])
        assert meta["step_loop"] == loop
        seen[loop] = (data, observer.last)
    assert seen["c"] == seen["python"] and seen["c"][1]


CASES = {
    # multi-rate: the 10 ms integrator samples and holds the 0.1 s chain (gains feed through)
    "chain": (CHAIN, "gauss-seidel"),
    # a fast source into a slower counter (Integer and Boolean outputs recorded)
    "counter": ("""
connections = ["ramp.y -> counter.u"]
[instances.ramp]
fmu = "{ramp}"
step = 0.02
parameters = {{ slope = 1.0, offset = 0.0 }}
[instances.counter]
fmu = "{counter}"
step = 0.05
""", "jacobi"),
    # Integer and Boolean connections (the counter's 3 input types, each set when its source
    # was read), two rates
    "integers": ("""
connections = ["c1.steps -> c2.count", "c1.odd -> c2.flag", "c1.seen -> c2.u", "ramp.y -> c1.u"]
[instances.ramp]
fmu = "{ramp}"
step = 0.05
parameters = {{ slope = 2.0, offset = 1.0 }}
[instances.c1]
fmu = "{counter}"
step = 0.05
[instances.c2]
fmu = "{counter}"
step = 0.1
""", "gauss-seidel"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_test_fmus_on_our_runtime_give_the_same_bytes_with_both_loops(
        case: str, native_test_fmus: dict[str, Path], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    body, coupling = CASES[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(f'stop_time = 1.0\noutput_interval = 0.05\ncoupling = "{coupling}"\n'
                    + body.format(**{k: str(v) for k, v in native_test_fmus.items()}),
                    encoding="utf-8")
    seen = {}
    for loop in LOOPS:
        meta, data = _run(monkeypatch, loop, load_scenario(path), tmp_path / loop, None)
        assert meta["status"] == "ok" and meta["step_loop"] == loop
        seen[loop] = (data, {n: i["steps_done"] for n, i in meta["instances"].items()})
    assert seen["c"] == seen["python"]
    assert data.count(b"\n") == 22  # the header and 21 rows


def test_a_stop_request_during_the_c_loop_ends_the_run_with_every_row(
        built_fmus: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_SWITCH, raising=False)
    scenario = with_overrides(load_scenario(SCENARIOS / "upcc.toml"), stop_time="10000")
    stop = StopRequest()
    out = tmp_path / "stopped"
    # requested from another thread once the run steps (the C loop holds the GIL, the FMUs'
    # Python code lets the thread in); the loop sees it after the point it is at
    started = threading.Event()

    class _Started(Observer):
        name = "started"

        def initialized(self, run: object) -> None:
            started.set()

    timer = threading.Thread(target=lambda: started.wait(60) and (threading.Event().wait(0.1),
                                                                  stop.request()))
    timer.start()
    with pytest.raises(Interrupted):
        run_scenario(scenario, out, resolve_fmu=resolver(built_fmus), progress=False, stop=stop,
                     observers=[_Started()])
    timer.join()
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["status"] == "interrupted" and meta["step_loop"] == "c"
    assert all(i["freed"] for i in meta["instances"].values())
    data = (out / "result.csv").read_bytes()
    until = meta["simulated_until"]
    rows = data.count(b"\n") - 1
    assert rows == meta["rows"] == math.floor(until / 0.01 + 1e-9) + 1 > 1
    # the rows of an uninterrupted run up to there, byte for byte
    reference = with_overrides(scenario, stop_time=repr(math.ceil(until) + 1))
    _, ref = _run(monkeypatch, "python", reference, tmp_path / "reference", built_fmus)
    assert data == b"".join(ref.splitlines(keepends=True)[:rows + 1])


class _Progress(Observer):
    """A progress display (``coarse_steps``): told every few points by the C loop."""

    name = "progress"
    reads_table = False
    coarse_steps = True

    def __init__(self) -> None:
        self.told: list[float] = []

    def step_finished(self, t: float) -> None:
        self.told.append(t)


def test_a_progress_display_keeps_the_c_loop(built_fmus: dict[str, Path], tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = with_overrides(load_scenario(SCENARIOS / "upcc.toml"), stop_time="2")
    seen = {}
    for loop in LOOPS:
        progress = _Progress()
        meta, data = _run(monkeypatch, loop, scenario, tmp_path / loop, built_fmus,
                          observers=[progress])
        assert meta["step_loop"] == loop
        seen[loop] = (data, progress.told)
    assert seen["c"][0] == seen["python"][0]
    every, fine = seen["c"][1], seen["python"][1]  # (fine: every point, 200 Hz)
    assert len(fine) == 401 and fine[-1] == every[-1] == 2.0
    assert set(every) <= set(fine) and 5 < len(every) < 20 and every == sorted(every)
    # the CLI's progress bar is such a display: the C loop there too
    meta, data = _run(monkeypatch, "c", scenario, tmp_path / "bar", built_fmus, progress=True)
    assert meta["step_loop"] == "c" and data == seen["c"][0]


FAILING = """
connections = ["bad.y -> counter.u", "ramp.y -> g.u"]
[instances.counter]
fmu = "{counter}"
step = 0.1
[instances.bad]
fmu = "{failing}"
step = 0.1
parameters = {{ fail_at = 0.3, raise_exception = false, fail_in_get = IN_GET }}
[instances.ramp]
fmu = "{ramp}"
step = 0.05
parameters = {{ slope = 1.0, offset = 0.0 }}
[instances.g]
fmu = "{gain}"
step = 0.05
"""


@pytest.mark.parametrize("in_get", [False, True])
def test_a_failing_test_fmu_on_our_runtime_gives_the_same_result_with_both_loops(
        in_get: bool, native_test_fmus: dict[str, Path], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The step fails, or (``in_get``) the get of its outputs after it: a staged read (the get
    made with the step) reports that failure where the read would have been, in Python."""
    path = tmp_path / "failing.toml"
    path.write_text('stop_time = 1.0\noutput_interval = 0.05\ncoupling = "gauss-seidel"\n'
                    + FAILING.replace("IN_GET", str(in_get).lower()).format(
                        **{k: str(v) for k, v in native_test_fmus.items()}), encoding="utf-8")
    seen = {}
    for loop in LOOPS:
        out = tmp_path / loop
        with pytest.raises(SimulationFailedError) as info:
            _run(monkeypatch, loop, load_scenario(path), out, None)
        meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
        assert meta["step_loop"] == loop
        seen[loop] = ((out / "result.csv").read_bytes(), str(info.value).replace(str(out), "OUT"),
                      meta["failure"], meta["simulated_until"],
                      {n: i["steps_done"] for n, i in meta["instances"].items()})
    assert seen["c"] == seen["python"]
    failure = seen["c"][2]
    assert failure["instance"] == "bad" and failure["status"] == "Error"
    assert failure["function"] == ("fmi2GetReal" if in_get else "fmi2DoStep")
    assert failure["time"] == pytest.approx(0.4 if in_get else 0.3)


def test_a_binary_of_another_loop_layout_leaves_the_python_loop(
        built_fmus: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``wmrFmi2StepLoop`` checks the layout version (``WMR_LOOP_ABI``) and the size of what it
    is given before anything else: another one (a master of another version) runs in Python."""
    scenario = with_overrides(load_scenario(SCENARIOS / "upcc.toml"), stop_time="1")
    _, expected = _run(monkeypatch, "c", scenario, tmp_path / "c", built_fmus)
    monkeypatch.setattr(cloop, "LOOP_ABI", cloop.LOOP_ABI + 1000)
    meta, data = _run(monkeypatch, "c", scenario, tmp_path / "other", built_fmus)
    assert meta["step_loop"] == "python" and meta["status"] == "ok" and data == expected


def test_times_are_left_to_the_c_loop_only_where_doubles_give_python_s_quotient() -> None:
    assert cloop.exact_times(0, 4000, 1, 200)  # upcc: ticks of 5 ms
    assert cloop.exact_times(-(2 ** 40), 2 ** 40, 2 ** 12, 3)
    assert not cloop.exact_times(0, 2 ** 53, 1, 1000)  # ticks * num not exact in a double
    assert not cloop.exact_times(0, 2 ** 30, 2 ** 24, 7)
    assert not cloop.exact_times(0, 100, 1, 2 ** 53)  # den not exact


def test_a_watched_instance_keeps_its_outputs_out_of_the_table_until_read(
        native_test_fmus: dict[str, Path], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    # a staged instance may write its outputs straight into the table (direct stage) only
    # where nobody looks before their read: an observer's watch_limit looks after every point,
    # even with reads_table off
    from wmr_fmu.master import Master, load_system
    from wmr_fmu.master.runner import Master as Runner

    found: list[set[str]] = []
    original = Runner._direct_stages

    def spy(self, plan):  # type: ignore[no-untyped-def]
        direct = original(self, plan)
        found.append({self.scheme.names[i] for i in direct})
        return direct

    monkeypatch.setattr(Runner, "_direct_stages", spy)

    class _Watch(Observer):
        name = "watch"
        reads_table = False
        coarse_steps = True

        def __init__(self, instance: str) -> None:
            self.instance = instance

        def watched_outputs(self) -> tuple[tuple[str, str], ...]:
            return ((self.instance, "y"),)

        def watch_limit(self) -> tuple[str, str, float]:
            return (self.instance, "y", 1e300)

        def step_finished(self, t: float) -> None:
            pass

    body = CASES["chain"][0]
    path = tmp_path / "chain.toml"
    path.write_text('stop_time = 1.0\noutput_interval = 0.05\ncoupling = "jacobi"\n'
                    + body.format(**{k: str(v) for k, v in native_test_fmus.items()}),
                    encoding="utf-8")
    scenario = load_scenario(path)
    for observers in ([], [_Watch("ramp")], [_Watch("g1")]):
        Master(load_system(scenario), None, progress=False, observers=observers).run()
    unwatched, ramp_watched, g1_watched = found
    assert unwatched, "no direct stage in this system: the test shows nothing"
    for watched, name in ((ramp_watched, "ramp"), (g1_watched, "g1")):
        assert name not in watched and watched == unwatched - {name}
