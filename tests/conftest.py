"""Shared fixtures: the FMUs built once per session, and FMU instances that are always freed.

``built_fmus`` builds every FMU of :data:`wmr_fmu.fmubuild.FMU_NAMES` into a session temporary
directory and returns ``{name: path}``. ``fmu_instance`` is a factory for :class:`FmuInstance`
(a thin layer over ``fmpy.fmi2.FMU2Slave`` that records log messages and returns raw FMI
statuses); every instance it creates is terminated and freed at the end of the test (a process
that exits while holding a numpy-importing pythonfmu instance can abort).
"""

from __future__ import annotations

import itertools
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from ctypes import byref, c_void_p
from pathlib import Path
from typing import Any

import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

from wmr_fmu import fmubuild

FMI_OK, FMI_WARNING, FMI_DISCARD, FMI_ERROR, FMI_FATAL = range(5)

#: the tests' cache of extracted FMUs (wmr_fmu.master.fmu_cache): a temporary folder of the
#: session (inherited by the processes the tests start), not the user's ~/.cache
_FMU_CACHE = tempfile.TemporaryDirectory(prefix="wmr_fmu_test_cache_")
os.environ.setdefault("WMR_FMU_CACHE", _FMU_CACHE.name)

_counter = itertools.count()


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every FMU, built from the current sources into a session temporary directory."""
    out = tmp_path_factory.mktemp("fmus")
    return fmubuild.build_all(out)


@pytest.fixture(scope="session")
def built_fmus3(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The FMI 3.0 variants of every FMU (``build_all(fmi=3)``), built like :func:`built_fmus`."""
    out = tmp_path_factory.mktemp("fmus3")
    return fmubuild.build_all(out, fmi=3)


@pytest.fixture
def built_by_version(request: pytest.FixtureRequest) -> Callable[[int], dict[str, Path]]:
    """``fmus(2)`` / ``fmus(3)``: the built FMUs of one FMI version (each built only if used)."""
    return lambda fmi: request.getfixturevalue("built_fmus" if fmi == 2 else "built_fmus3")


@pytest.fixture(scope="session")
def native_controller_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The native C controller FMU of ``tests/native_fmus/`` (not ours, not Python), compiled
    with ``cc`` and zipped once per session (:mod:`native_fmu_support`)."""
    from native_fmu_support import build_native_controller

    return build_native_controller(tmp_path_factory.mktemp("native_fmus"))


class FmuInstance:
    """One FMI 2.0 co-simulation instance with captured log messages and raw statuses."""

    def __init__(self, fmu: Path, unzip_dir: Path, instance_name: str, logging_on: bool = True):
        self.path = Path(fmu)
        self.md = read_model_description(str(fmu))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []

        def logger(_env: c_void_p, _name: bytes, status: int, _cat: bytes, message: bytes) -> None:
            self.messages.append((status, message.decode("utf-8", "replace")))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(callbacks))
        self._callbacks = callbacks  # keep the ctypes callbacks alive
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=str(unzip_dir),
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self.fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
        self.freed = False
        self.time = 0.0

    # ----------------------------------------------------------------- raw status calls
    def status(self, function: str, *args: Any) -> int:
        """Call ``fmi2<function>`` and return its status (FMPy raises above warning)."""
        try:
            result = getattr(self.fmu, f"fmi2{function}")(self.fmu.component, *args)
        except FMICallException as exc:
            return exc.status
        return int(result)

    def vr(self, name: str) -> int:
        return self.variables[name].valueReference

    def set(self, **values: Any) -> None:
        for name, value in values.items():
            var = self.variables[name]
            setter = {
                "Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                "Boolean": self.fmu.setBoolean, "String": self.fmu.setString,
            }[var.type]
            setter([var.valueReference], [value])

    def get(self, name: str) -> Any:
        var = self.variables[name]
        getter = {
            "Real": self.fmu.getReal, "Integer": self.fmu.getInteger,
            "Boolean": self.fmu.getBoolean, "String": self.fmu.getString,
        }[var.type]
        value = getter([var.valueReference])[0]
        if var.type == "Boolean":
            return bool(value)
        if var.type == "String":
            return value.decode() if isinstance(value, bytes) else value
        return value

    def outputs(self) -> dict[str, Any]:
        return {n: self.get(n) for n, v in self.variables.items() if v.causality == "output"}

    # ----------------------------------------------------------------- lifecycle
    def initialize(self, start_time: float = 0.0, **parameters: Any) -> int:
        """setupExperiment, set parameters/inputs, enter and exit initialisation; the status."""
        self.fmu.setupExperiment(startTime=start_time)
        self.time = start_time
        self.set(**parameters)
        status = self.status("EnterInitializationMode")
        if status > FMI_WARNING:
            return status
        return self.status("ExitInitializationMode")

    def step(self, h: float) -> int:
        status = self.status("DoStep", self.time, h, 1)
        if status <= FMI_WARNING:
            self.time += h
        return status

    def errors(self, at_least: int = FMI_ERROR) -> list[str]:
        return [m for s, m in self.messages if s >= at_least]

    def free(self) -> None:
        if not self.freed:
            self.freed = True
            self.status("Terminate")
            self.fmu.freeInstance()


@pytest.fixture
def fmu_instance(tmp_path: Path) -> Iterator[Callable[..., FmuInstance]]:
    """Factory ``fmu_instance(path, unzip_dir=None, name=None)``; frees every instance after."""
    created: list[FmuInstance] = []
    unzipped: dict[Path, Path] = {}

    def make(fmu: Path, unzip_dir: Path | None = None, name: str | None = None,
             logging_on: bool = True) -> FmuInstance:
        fmu = Path(fmu)
        if unzip_dir is None:
            if fmu not in unzipped:
                unzipped[fmu] = Path(extract(str(fmu), str(tmp_path / f"unzip{next(_counter)}")))
            unzip_dir = unzipped[fmu]
        instance = FmuInstance(fmu, unzip_dir, name or f"inst{next(_counter)}", logging_on)
        created.append(instance)
        return instance

    yield make
    for instance in reversed(created):
        instance.free()
    for directory in unzipped.values():
        shutil.rmtree(directory, ignore_errors=True)


def run_steps(instance: FmuInstance, h: float, n: int, names: Sequence[str]) -> list[tuple]:
    """Step n times, returning the named outputs after each step (asserting OK/warning)."""
    rows = []
    for _ in range(n):
        status = instance.step(h)
        assert status <= FMI_WARNING, instance.messages
        rows.append(tuple(instance.get(name) for name in names))
    return rows
