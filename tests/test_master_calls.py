"""The master's FMI calls (issue 14): only used outputs read, inputs set only after a source was
read, an instance's calls of a point batched into one ``wmrFmi2Batch`` call with our runtime —
and the same ``result.csv`` bytes as the old call pattern (``Master(..., lean=False)``) under
every coupling scheme, with every output recorded and with only a few."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from interop_support import load, resolver

from wmr_fmu.master import Master, Observer, load_system
from wmr_fmu.scenario import PortRef, Scenario

FEW = ("camera.u", "camera.v", "plant.theta")


class Calls(Observer):
    """Counts the foreign calls into the FMUs, by function (a batch counts once)."""

    wraps_batches = True

    def __init__(self) -> None:
        self.by_function: dict[str, int] = {}

    def wrap_call(self, instance: str, function: str, call: Any) -> Any:
        def counted(*args: Any) -> int:
            self.by_function[function] = self.by_function.get(function, 0) + 1
            return call(*args)

        return counted


class Watch(Observer):
    """Wraps the separate functions (as the watchdog does): no batching then."""

    def wrap_call(self, instance: str, function: str, call: Any) -> Any:
        assert function != "wmrFmi2Batch"
        return call


def scenario(coupling: str, record: tuple[str, ...] | None) -> Scenario:
    sc = load("upcc", "1")
    sc = {"jacobi": replace(sc, coupling="jacobi"), "derived": sc,
          "ordered": replace(sc, order=tuple(reversed(tuple(sc.instances))))}[coupling]
    if record is not None:
        sc = replace(sc, record=tuple(PortRef(*r.split(".")) for r in record))
    return sc


def run(sc: Scenario, built: dict[str, Path], out: Path, *observers: Observer,
        lean: bool = True) -> bytes:
    Master(load_system(sc, resolver(built)), out, progress=False, observers=observers,
           lean=lean).run()
    return (out / "result.csv").read_bytes()


@pytest.mark.parametrize("record", [None, FEW], ids=["all", "few"])
@pytest.mark.parametrize("coupling", ["derived", "jacobi", "ordered"])
def test_lean_calls_give_the_same_bytes(coupling: str, record: tuple[str, ...] | None,
                                        built_fmus: dict[str, Path], tmp_path: Path) -> None:
    sc = scenario(coupling, record)
    lean, old = Calls(), Calls()
    new_bytes = run(sc, built_fmus, tmp_path / "lean", lean)
    old_bytes = run(sc, built_fmus, tmp_path / "old", old, lean=False)
    assert new_bytes == old_bytes
    assert "wmrFmi2Batch" in lean.by_function and "wmrFmi2Batch" not in old.by_function
    # Jacobi reads every output before any input is set: only [set, step] are batched there
    fewer = 0.6 if coupling == "derived" else 0.8
    assert sum(lean.by_function.values()) < sum(old.by_function.values()) * fewer, (
        lean.by_function, old.by_function)
    # a watching observer sees the separate functions, and the same bytes come out
    assert run(sc, built_fmus, tmp_path / "watched", Watch()) == old_bytes


def test_unused_outputs_are_not_read(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    sc = scenario("derived", FEW)
    system = load_system(sc, resolver(built_fmus))
    master = Master(system, None, progress=False)
    master.run()
    assert master.table is not None
    used = {(e.source_instance, e.source_var) for e in system.edges} | {
        tuple(r.split(".")) for r in FEW}
    kept = set(master.table.real_pos) | set(master.table.int_pos)
    assert kept == used
    controller_outputs = {v.name for v in system.instance_fmu["controller"].outputs()}
    assert "image_error_norm" in controller_outputs
    assert ("controller", "image_error_norm") not in kept


def test_an_observer_can_ask_for_an_unused_output(built_fmus: dict[str, Path]) -> None:
    class Norm(Observer):
        def __init__(self) -> None:
            self.seen: list[float] = []
            self.run: Master | None = None

        def watched_outputs(self) -> tuple[tuple[str, str], ...]:
            return (("controller", "image_error_norm"),)

        def initialized(self, run: Master) -> None:
            self.run = run

        def step_finished(self, t: float) -> None:
            assert self.run is not None and self.run.table is not None
            pos = self.run.table.position("controller", "image_error_norm")
            assert pos is not None
            self.seen.append(self.run.table.real_c[pos])

    norm = Norm()
    Master(load_system(scenario("derived", FEW), resolver(built_fmus)), None, progress=False,
           observers=[norm]).run()
    assert len(norm.seen) > 100 and len(set(norm.seen)) > 10  # read as the run goes


class Gets(Observer):
    """Wraps the separate functions (no batching) and keeps the sizes of the controller's
    fmi2GetReal and the count of its fmi2SetBoolean/fmi2SetReal calls."""

    def __init__(self, reads_table: bool = False) -> None:
        self.reads_table = reads_table
        self.sizes: list[int] = []
        self.sets: dict[str, int] = {}

    def wrap_call(self, instance: str, function: str, call: Any) -> Any:
        if instance != "controller":
            return call

        def counted(*args: Any) -> int:
            if function == "fmi2GetReal":
                self.sizes.append(args[2])
            elif function.startswith("fmi2Set"):
                self.sets[function] = self.sets.get(function, 0) + 1
            return call(*args)

        return counted

    def step_finished(self, t: float) -> None:  # (reads nothing; says so with reads_table)
        pass


def test_recorded_only_outputs_are_read_before_a_keep(built_fmus: dict[str, Path],
                                                      tmp_path: Path) -> None:
    """tcc's controller hands over 26 Reals, 2 of them connected; every output is recorded (at
    every 50th controller step): the other reads get the connected ones alone, and the bytes
    are those of the old call pattern; an observer that reads the table gets every read full."""
    sc = load("tcc", "0.1")
    lean, full = Gets(), Gets(reads_table=True)
    old = run(sc, built_fmus, tmp_path / "old", lean=False)
    assert run(sc, built_fmus, tmp_path / "lean", lean) == old
    assert run(sc, built_fmus, tmp_path / "full", full) == old
    n = len(load_system(sc, resolver(built_fmus)).instance_fmu["controller"].outputs())
    everything = max(full.sizes)
    assert set(full.sizes) == {everything} and everything > 20, (n, set(full.sizes))
    assert set(lean.sizes) == {2, everything}
    assert lean.sizes.count(everything) <= len(lean.sizes) // 40 + 3  # ≈ one in 50, at keeps
    # camera.visible (100 Hz) is set when the camera was read, the Reals at every step
    assert lean.sets["fmi2SetReal"] > 400 and lean.sets["fmi2SetBoolean"] <= 15, lean.sets


@pytest.mark.parametrize("coupling", ["jacobi", "ordered"])
def test_multi_rate_reads_and_stages_under_every_scheme(coupling: str, built_fmus: dict[str, Path],
                                                         tmp_path: Path) -> None:
    """tcc (four rates; the controller's recorded-only outputs read before its keeps only,
    stages straight into the table where nothing looks in between) under the other schemes:
    the bytes of the old call pattern."""
    sc = load("tcc", "0.05")
    sc = (replace(sc, coupling="jacobi") if coupling == "jacobi"
          else replace(sc, order=tuple(reversed(tuple(sc.instances)))))
    assert run(sc, built_fmus, tmp_path / "lean") == run(sc, built_fmus, tmp_path / "old",
                                                          lean=False)
