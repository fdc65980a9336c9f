"""A sweep worker's warm instances (wmr_fmu.master.pool): every run gives exactly what a run on
fresh instances gives — rows and metrics bit for bit — also after failed and diverged runs on
the same instances; a failed instance is never reused. In process, no cluster."""

from __future__ import annotations

import zlib
from dataclasses import replace
from pathlib import Path

import pytest
from sweep_support import upcc_scenario_text

from wmr_fmu.master.pool import has_our_runtime
from wmr_fmu.sweep import load_sweep
from wmr_fmu.sweep.worker import FmuBundle, RunOutcome, execute_run, fmu_key

SWEEP = '''
base = "base.toml"
samples = 2
seed = 5
[grid]
# 10: fine; 1e304: the controller's output overflows at t = 0.108 s (fmi2Error from
# fmi2GetReal, mid-run); 1e306: it overflows in fmi2ExitInitializationMode
"controller.alpha" = [10.0, 1e304, 1e306]
[random]
"estimates.factors_a" = { distribution = "uniform", low = 0.7, high = 1.25, size = 8 }
"estimates.factors_b" = { distribution = "uniform", low = 0.7, high = 1.25, size = 5 }
"camera.noise_seed" = { distribution = "integer", low = 0, high = 100000 }
'''


@pytest.fixture()
def sweep_and_bundles(tmp_path: Path, built_fmus: dict[str, Path]):
    # camera noise and latency on (its generator and frame buffer are renewed by a reset too)
    text = upcc_scenario_text(built_fmus, stop_time=0.5).replace(
        'preset = "upcc"', 'preset = "upcc"\nnoise_std = 0.5\nlatency_frames = 2')
    (tmp_path / "base.toml").write_text(text, encoding="utf-8")
    (tmp_path / "s.toml").write_text(SWEEP, encoding="utf-8")
    sweep = load_sweep(tmp_path / "s.toml")
    data = {str(p): p.read_bytes() for p in built_fmus.values()}
    keys = {path: fmu_key(Path(path).stem, d) for path, d in data.items()}
    fmus = {keys[path]: d for path, d in data.items()}
    fresh, warm = FmuBundle(fmus, reuse_instances=False), FmuBundle(fmus)
    fresh.setup()
    warm.setup()

    def run(index: int):
        spec = sweep.run(index)
        inst = {n: replace(s, fmu=keys[s.fmu]) for n, s in spec.scenario.instances.items()}
        return replace(spec, scenario=replace(spec.scenario, instances=inst))

    try:
        yield sweep, run, fresh, warm
    finally:
        fresh.teardown()
        warm.teardown()


def same(a: RunOutcome, b: RunOutcome) -> None:
    """Bit for bit: status, message, every metric (repr: NaN and -0.0 included), the series."""
    assert (a.status, a.message) == (b.status, b.message)
    assert {k: repr(v) for k, v in a.metrics.items()} == {k: repr(v) for k, v in b.metrics.items()}
    assert (a.series_csv is None) == (b.series_csv is None)
    if a.series_csv is not None:
        assert zlib.decompress(a.series_csv) == zlib.decompress(b.series_csv)


def test_reused_instances_give_a_fresh_run_bit_for_bit(sweep_and_bundles) -> None:
    sweep, run, fresh, warm = sweep_and_bundles
    for index in (0, 1, 0, 1):
        want = execute_run(run(index), sweep.limits, fresh, True)
        got = execute_run(run(index), sweep.limits, warm, True)
        assert want.status == "ok", want.message
        same(got, want)
    # a run's instances count as released in its meta (freed, or reset and kept)
    from wmr_fmu.master import Master, load_system

    spec = run(1).scenario
    system = load_system(spec, warm.resolve, warm.loaded)
    warm.share_extractions(system)
    meta = Master(system, None, progress=False, instance_pool=warm.pool).run().meta
    assert all(i["freed"] for i in meta["instances"].values())
    # really reused: 4 instances instantiated once, then taken from the pool 4 × 4 times
    assert (warm.pool.instantiated, warm.pool.reused, len(warm.pool)) == (4, 16, 4)
    assert (fresh.pool.instantiated, fresh.pool.reused, len(fresh.pool)) == (0, 0, 0)
    assert all(has_our_runtime(inst) for inst in warm.pool._idle.values())


def test_failed_and_diverged_runs_do_not_poison_the_next_run(sweep_and_bundles) -> None:
    sweep, run, fresh, warm = sweep_and_bundles
    diverging = replace(sweep.limits, divergence_bound=40.0)  # 57.7 px at t = 0: stops at once
    ok, mid_run, at_init = "ok", "fmi2GetReal at t = 0.", "fmi2ExitInitializationMode at t = 0 s"
    sequence = [(0, sweep.limits, ok), (2, sweep.limits, mid_run), (1, sweep.limits, ok),
                (4, sweep.limits, at_init), (1, diverging, "diverged"), (0, sweep.limits, ok),
                (2, sweep.limits, mid_run), (5, sweep.limits, at_init), (1, sweep.limits, ok)]
    for index, limits, expected in sequence:
        status = "failed" if "fmi2" in expected else expected
        want = execute_run(run(index), limits, fresh, True)
        idle, made = len(warm.pool), warm.pool.instantiated
        got = execute_run(run(index), limits, warm, True)
        assert want.status == status, (index, want.message)
        if status == "failed":
            assert f"instance 'controller' returned Error from {expected}" in want.message
        same(got, want)
        # what the pool did not hold was instantiated afresh, the rest was reused
        assert warm.pool.instantiated == made + 4 - idle
        if status == "failed":  # the controller returned Error: released, never kept
            assert "controller" not in {name for name, _, _ in warm.pool._idle}
        else:  # stopped by the guard or finished: every instance healthy, reset and kept
            assert len(warm.pool) == 4


def test_sweep_runs_take_the_step_loop_in_c(sweep_and_bundles, monkeypatch) -> None:
    # a sweep run's observers (the run guard: per-point divergence check as a watched value,
    # wall-clock checks every few points; the in-memory recorder: rows taken late) keep the
    # step loop in C; ok, diverged mid-run (t = 0.003 s) and failed runs give what the Python
    # loop gives, bit for bit
    from wmr_fmu.master import cloop

    sweep, run, fresh, warm = sweep_and_bundles
    used = []
    original = cloop.CompiledLoop.run

    def counted(self, append):
        used.append(1)
        return original(self, append)

    monkeypatch.setattr(cloop.CompiledLoop, "run", counted)
    cases = []
    for index, alpha in ((0, 10.0), (1, 150.0), (1, 400.0), (0, 1e304)):
        spec = run(index)
        ctrl = spec.scenario.instances["controller"]
        params = {**ctrl.parameters, "alpha": alpha}
        inst = {**spec.scenario.instances, "controller": replace(ctrl, parameters=params)}
        cases.append(replace(spec, scenario=replace(spec.scenario, instances=inst)))
    limits = replace(sweep.limits, divergence_bound=70.0)
    statuses = []
    for spec in cases:
        monkeypatch.delenv(cloop.ENV_SWITCH, raising=False)
        used.clear()
        got = execute_run(spec, limits, warm, True)
        assert used, "the step loop in C was not used"
        monkeypatch.setenv(cloop.ENV_SWITCH, "python")
        used.clear()
        want = execute_run(spec, limits, fresh, True)
        assert not used
        same(got, want)
        statuses.append((got.status, got.message.split(" at ")[-1]))
    assert statuses[0] == ("ok", "")
    assert ("diverged", "t = 0.003 s") in statuses
    assert statuses[-1][0] == "failed"
