"""The master against small real FMUs built with pythonfmu from ``tests/master_fmus/``.

Proves: exact integer-time communication points, sample-and-hold, Gauss–Seidel vs Jacobi
ordering (and the one-step delays), initial propagation in dependency order, algebraic-loop
detection, Integer/Boolean connections, chunked recording, FMU failure handling and the logger.
"""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from master_support import CHAIN, build_all_test_fmus

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.master import Master, SimulationFailedError, load_system, run_scenario
from wmr_fmu.master.recorder import read_result_csv
from wmr_fmu.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def test_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return build_all_test_fmus(tmp_path_factory.mktemp("master_fmus"))


def scenario_file(tmp_path: Path, fmus: dict[str, Path], body: str, *,
                  stop: float = 1.0, output: float = 0.1, coupling: str = "gauss-seidel",
                  extra: str = "", name: str = "case") -> Path:
    """A scenario; ``{ramp}`` etc. in ``body`` expand to the test FMU paths."""
    paths = {k.removeprefix("wmrtest_"): str(v) for k, v in fmus.items()}
    text = (f'stop_time = {stop}\noutput_interval = {output}\ncoupling = "{coupling}"\n'
            f"{extra}\n" + body.format(**paths))
    p = tmp_path / f"{name}.toml"
    p.write_text(text, encoding="utf-8")
    return p


def run(path: Path, out: Path, **kw: object) -> tuple[dict[str, np.ndarray], dict]:
    result = run_scenario(load_scenario(path), out, progress=False, **kw)  # type: ignore[arg-type]
    names, data = read_result_csv(result.csv_path)
    return {n: data[:, i] for i, n in enumerate(names)}, result.meta


RAMP_COUNTER = """
connections = ["ramp.y -> counter.u"]
[instances.ramp]
fmu = "{ramp}"
step = {h_ramp}
parameters = {{ slope = 1.0, offset = 0.0 }}
[instances.counter]
fmu = "{counter}"
step = {h_counter}
"""


def ramp_counter(h_ramp: float, h_counter: float) -> str:
    return RAMP_COUNTER.replace("{h_ramp}", str(h_ramp)).replace("{h_counter}", str(h_counter))


def test_communication_points_are_exact_multiples(tmp_path: Path, test_fmus: dict) -> None:
    p = scenario_file(tmp_path, test_fmus, ramp_counter(0.1, 0.1), stop=2000.0, output=0.1)
    cols, meta = run(p, tmp_path / "out")
    k = np.arange(len(cols["time"]))
    exact = np.array([float(Fraction(int(i), 10)) for i in k])
    assert np.array_equal(cols["time"], exact)
    # the counter reports the currentCommunicationPoint it was given: (k - 1) * 0.1 exactly
    assert np.array_equal(cols["counter.last_time"][1:], exact[:-1])
    assert np.all(cols["counter.last_step"][1:] == 0.1)
    assert cols["counter.steps"][-1] == 20000
    assert meta["instances"]["counter"]["steps_done"] == 20000
    assert meta["time_base_tick"] == "0.1"


def test_sample_and_hold_from_a_slow_source(tmp_path: Path, test_fmus: dict) -> None:
    # ramp every 0.1 s, counter every 0.01 s: over each of its steps the counter sees the ramp's
    # value at the ramp's last communication point (derived Gauss–Seidel: no look-ahead)
    p = scenario_file(tmp_path, test_fmus, ramp_counter(0.1, 0.01), stop=1.0, output=0.01)
    cols, meta = run(p, tmp_path / "out")
    t = cols["time"]
    seen = cols["counter.seen"]
    step_start = np.round((t[1:] - 0.01) * 100)  # in units of 0.01 s
    expected = np.floor(step_start / 10) / 10  # ramp(t) = t, sampled every 0.1 s
    assert np.allclose(seen[1:], expected, atol=1e-12)
    assert len(np.unique(np.round(seen[1:], 9))) == 10
    assert meta["order"] == ["ramp", "counter"]


@pytest.mark.parametrize(
    ("coupling", "order", "delay_steps"),
    [
        ("gauss-seidel", None, 1),  # derived: input over (t - h, t] is the sample at t - h
        ("gauss-seidel", '["ramp", "counter"]', 0),  # explicit order: look-ahead
        ("gauss-seidel", '["counter", "ramp"]', 1),
        ("jacobi", None, 1),
    ],
)
def test_coupling_delays(tmp_path: Path, test_fmus: dict, coupling: str, order: str | None,
                         delay_steps: int) -> None:
    h = 0.05
    extra = f"order = {order}" if order else ""
    p = scenario_file(tmp_path, test_fmus, ramp_counter(h, h), stop=1.0, output=h,
                      coupling=coupling, extra=extra)
    cols, _ = run(p, tmp_path / "out")
    t = cols["time"][1:]
    # counter.seen at t is the input it had over (t - h, t]
    assert np.allclose(cols["counter.seen"][1:], t - delay_steps * h, atol=1e-12)


@pytest.mark.parametrize(("coupling", "delay_steps"), [("gauss-seidel", 1), ("jacobi", 2)])
def test_feedthrough_delay_gauss_seidel_vs_jacobi(tmp_path: Path, test_fmus: dict,
                                                  coupling: str, delay_steps: int) -> None:
    # ramp -> gain (direct feed-through) -> counter: Gauss–Seidel resolves the gain at each
    # point (no extra delay); Jacobi reads the gain after its step: one more step of delay
    body = """
connections = ["ramp.y -> gain.u", "gain.y -> counter.u"]
[instances.counter]
fmu = "{counter}"
step = 0.05
[instances.gain]
fmu = "{gain}"
step = 0.05
parameters = {{ k = 2.0 }}
[instances.ramp]
fmu = "{ramp}"
step = 0.05
parameters = {{ slope = 1.0, offset = 0.0 }}
"""
    p = scenario_file(tmp_path, test_fmus, body, stop=1.0, output=0.05, coupling=coupling)
    cols, meta = run(p, tmp_path / "out")
    t = cols["time"]
    if coupling == "gauss-seidel":
        assert meta["order"] == ["gain", "counter", "ramp"]
    seen = cols["counter.seen"][delay_steps:]
    assert np.allclose(seen, 2 * (t[delay_steps:] - delay_steps * 0.05), atol=1e-12)




def test_initial_values_propagate_in_dependency_order(tmp_path: Path, test_fmus: dict) -> None:
    # declared in reverse order: propagation must follow the graph, not the file
    p = scenario_file(tmp_path, test_fmus, CHAIN, stop=0.2, output=0.01)
    system = load_system(load_scenario(p))
    try:
        assert system.order == ["g1", "g2", "integ", "ramp"]  # feed-through first, by deps
        assert [g for grp in system.init_groups for g in grp].index("g1") < [
            g for grp in system.init_groups for g in grp].index("g2")
    finally:
        system.cleanup()
    # Jacobi: the row at t = 0 shows the outputs as initialisation left them
    pj = scenario_file(tmp_path, test_fmus, CHAIN, stop=0.2, output=0.01, coupling="jacobi",
                       name="jacobi")
    cols, _ = run(pj, tmp_path / "jacobi")
    assert cols["ramp.y"][0] == 5.0
    assert cols["g1.y"][0] == 15.0  # not a made-up 0
    assert cols["g2.y"][0] == 30.0
    assert cols["integ.x"][0] == 1.0
    # ... and the integrator's first step used g2's initial output (30), not 0
    assert cols["integ.x"][1] == pytest.approx(1.0 + 0.01 * 30.0, abs=1e-12)
    # Gauss–Seidel: the gains (direct feed-through) report at t the outputs for the inputs at t
    cols, _ = run(p, tmp_path / "out")
    assert cols["ramp.y"][0] == 5.0
    assert cols["g1.y"][0] == 15.0 and cols["g2.y"][0] == 30.0
    assert cols["g1.y"][10] == pytest.approx(3 * 5.1)
    # the integrator integrates the held g2 output exactly: 30 over [0, 0.1]
    assert cols["integ.x"][10] == pytest.approx(1.0 + 0.1 * 30.0, abs=1e-12)


def test_algebraic_loop_is_reported_by_name(tmp_path: Path, test_fmus: dict) -> None:
    body = """
connections = ["a.y -> b.u", "b.y -> a.u"]
[instances.a]
fmu = "{gain}"
step = 0.1
[instances.b]
fmu = "{gain}"
step = 0.1
"""
    p = scenario_file(tmp_path, test_fmus, body)
    with pytest.raises(WmrFmuError) as info:
        load_system(load_scenario(p))
    msg = str(info.value)
    assert "algebraic loop" in msg and "a.y" in msg and "b.u" in msg and "b.y" in msg
    assert "\n" not in msg


def test_feedback_through_a_state_is_not_a_loop(tmp_path: Path, test_fmus: dict) -> None:
    # x' = -x: the gain (k = -1) feeds the integrator, which has no feed-through
    body = """
connections = ["integ.x -> g.u", "g.y -> integ.u"]
[instances.g]
fmu = "{gain}"
step = 0.001
parameters = {{ k = -1.0 }}
[instances.integ]
fmu = "{integrator}"
step = 0.001
parameters = {{ x0 = 1.0 }}
"""
    p = scenario_file(tmp_path, test_fmus, body, stop=1.0, output=0.5)
    cols, meta = run(p, tmp_path / "out")
    assert meta["order"] == ["g", "integ"]
    assert cols["integ.x"][-1] == pytest.approx((1 - 0.001) ** 1000, rel=1e-12)
    assert cols["integ.x"][-1] == pytest.approx(np.exp(-1.0), rel=1e-3)


def test_integer_and_boolean_connections(tmp_path: Path, test_fmus: dict) -> None:
    body = """
connections = ["c1.steps -> c2.count", "c1.odd -> c2.flag", "c1.seen -> c2.u"]
[instances.c1]
fmu = "{counter}"
step = 0.1
[instances.c2]
fmu = "{counter}"
step = 0.1
"""
    p = scenario_file(tmp_path, test_fmus, body, stop=1.0, output=0.1)
    cols, _ = run(p, tmp_path / "out")
    # both state-only: c2 steps with c1's outputs of the point where its step starts
    assert np.array_equal(cols["c2.seen_count"][1:], cols["c1.steps"][:-1])
    assert np.array_equal(cols["c2.seen_flag"][1:], cols["c1.odd"][:-1])
    assert set(np.unique(cols["c2.seen_flag"])) == {0.0, 1.0}


def test_chunked_recording_gives_the_same_file(tmp_path: Path, test_fmus: dict) -> None:
    p = scenario_file(tmp_path, test_fmus, CHAIN, stop=1.0, output=0.01)
    run(p, tmp_path / "a")
    Master(load_system(load_scenario(p)), tmp_path / "b", progress=False, chunk_rows=7).run()
    assert (tmp_path / "a/result.csv").read_text() == (tmp_path / "b/result.csv").read_text()
    header = (tmp_path / "a/result.csv").read_text().splitlines()[0]
    assert header.startswith('"time","g2.y"')
    assert not list((tmp_path / "a").glob(".*tmp"))


def test_record_selection_and_meta(tmp_path: Path, test_fmus: dict) -> None:
    p = scenario_file(tmp_path, test_fmus, CHAIN, stop=0.5, output=0.1,
                      extra='record = ["integ.x", "g1.y"]')
    cols, meta = run(p, tmp_path / "out")
    assert list(cols) == ["time", "integ.x", "g1.y"]
    assert meta["status"] == "ok" and meta["failure"] is None
    assert meta["instances"]["integ"]["steps_done"] == 50
    assert meta["instances"]["ramp"]["step"] == 0.1
    assert meta["real_time_factor"] > 0 and meta["wall_time_s"] > 0
    assert {"python", "fmpy", "pythonfmu", "numpy", "wmr_fmu"} <= set(meta["tool_versions"])
    assert json.loads((tmp_path / "out/meta.json").read_text()) == meta


def test_unsafe_characters_in_the_fmu_path(tmp_path: Path, test_fmus: dict) -> None:
    odd = tmp_path / "dir %#+ é"
    shutil.copytree(test_fmus["wmrtest_ramp"].parent, odd)
    fmus = {k: odd / v.name for k, v in test_fmus.items()}
    p = scenario_file(tmp_path, fmus, ramp_counter(0.1, 0.1), stop=0.5, output=0.1)
    cols, _ = run(p, tmp_path / "out")
    assert cols["ramp.y"][-1] == pytest.approx(0.5)


FAILING = """
connections = ["bad.y -> counter.u"]
[instances.counter]
fmu = "{counter}"
step = 0.1
[instances.bad]
fmu = "{failing}"
step = 0.1
parameters = {{ fail_at = 0.3, raise_exception = RAISE }}
"""


@pytest.mark.parametrize(("raise_exception", "status"), [("true", "Fatal"),
                                                         ("false", "Discard")])
def test_fmu_failure_stops_writes_partial_results_and_meta(
    tmp_path: Path, test_fmus: dict, caplog: pytest.LogCaptureFixture, raise_exception: str,
    status: str,
) -> None:
    # a Python exception in the slave (pythonfmu: Fatal, the instance is gone and must not be
    # called or freed again) or a logged error with a failed step (stock pythonfmu: Discard)
    p = scenario_file(tmp_path, test_fmus, FAILING.replace("RAISE", raise_exception),
                      stop=1.0, output=0.1)
    out = tmp_path / "out"
    with caplog.at_level(logging.DEBUG, logger="wmr_fmu.fmu"), pytest.raises(
        SimulationFailedError
    ) as info:
        run_scenario(load_scenario(p), out, progress=False)
    msg = str(info.value)
    assert "\n" not in msg
    assert "'bad'" in msg and "fmi2DoStep" in msg and "deliberate failure" in msg
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "failed"
    assert meta["failure"]["instance"] == "bad"
    assert meta["failure"]["time"] == pytest.approx(0.3)
    assert meta["failure"]["status"] == status
    assert "deliberate failure" in meta["failure"]["message"]
    assert meta["simulated_until"] == pytest.approx(0.3)
    _, data = read_result_csv(out / "result.csv")
    assert data[:, 0].tolist() == pytest.approx([0.0, 0.1, 0.2, 0.3])
    # logger route: the FMU's own messages arrive under its instance name
    mine = [r for r in caplog.records if r.name == "wmr_fmu.fmu.bad"]
    assert any("stepped to 0.1" in r.getMessage() for r in mine)
    assert any(r.levelno == logging.ERROR and "deliberate" in r.getMessage() for r in mine)
    if status == "Fatal":
        assert any("not freed" in r.getMessage() for r in mine)
    # the process is still healthy: another run works
    _, meta2 = run(scenario_file(tmp_path, test_fmus, CHAIN, stop=0.1, output=0.1),
                      tmp_path / "again")
    assert meta2["status"] == "ok"


def test_cli_run_fatal_failure_exits_nonzero_with_one_line(tmp_path: Path,
                                                           test_fmus: dict) -> None:
    p = scenario_file(tmp_path, test_fmus, FAILING.replace("RAISE", "true"), stop=1.0,
                      output=0.1)
    proc = subprocess.run(
        [sys.executable, "-m", "wmr_fmu.cli", "run", str(p), "--out", str(tmp_path / "o"),
         "--no-progress"],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
    )
    assert proc.returncode == 2
    err_lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("wmr-fmu run: error:")]
    assert len(err_lines) == 1 and "deliberate failure" in err_lines[0]
    assert "returned Fatal from fmi2DoStep at t = 0.3 s" in err_lines[0]
    meta = json.loads((tmp_path / "o/meta.json").read_text())
    assert meta["status"] == "failed" and meta["failure"]["status"] == "Fatal"
    _, data = read_result_csv(tmp_path / "o/result.csv")
    assert data[-1, 0] == pytest.approx(0.3)
    # the FMU's messages reach Python logging under the instance's name
    assert "wmr_fmu.fmu.bad" in proc.stderr and "RuntimeError" in proc.stderr


def test_cli_run_with_overrides(tmp_path: Path, test_fmus: dict) -> None:
    p = scenario_file(tmp_path, test_fmus, CHAIN, stop=1.0, output=0.1)
    proc = subprocess.run(
        [sys.executable, "-m", "wmr_fmu.cli", "run", str(p), "--out", str(tmp_path / "o"),
         "--stop-time", "0.5", "--set", "g1.k=10", "--set", "ramp.offset=1", "--no-progress"],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    names, data = read_result_csv(tmp_path / "o/result.csv")
    cols = {n: data[:, i] for i, n in enumerate(names)}
    assert cols["time"][-1] == 0.5
    assert cols["g1.y"][0] == 10.0
    meta = json.loads((tmp_path / "o/meta.json").read_text())
    assert meta["instances"]["g1"]["parameters"]["k"] == 10
