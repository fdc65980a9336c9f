"""The distribution: every package is listed, and a wheel carries what building FMUs needs."""

from __future__ import annotations

import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

from wmr_fmu import fmubuild
from wmr_fmu.fmubuild import FMU_NAMES

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_is_listed_in_pyproject() -> None:
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT / "src").parts)
             for p in (ROOT / "src").rglob("__init__.py") if "__pycache__" not in p.parts}
    assert found | {"wmr_fmu._fmu_scripts"} == listed


def test_wheel_ships_slave_scripts_and_runtime(tmp_path: Path) -> None:
    """A regular (non-editable) install can build the FMUs: the wheel holds fmus/*.py and the
    native runtime's C source."""
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
         "-w", str(tmp_path), str(ROOT)],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    (wheel,) = tmp_path.glob("wmr_fmu-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in FMU_NAMES:
        assert f"wmr_fmu/_fmu_scripts/{name}.py" in names
    assert "wmr_fmu/fmi_runtime/wmr_fmi_runtime.c" in names
    for source in {*fmubuild.RUNTIME_SOURCES[2], *fmubuild.RUNTIME_SOURCES[3],
                   *fmubuild.RUNTIME_HEADERS[3]}:  # both runtimes, their shared core, FMI 3 headers
        assert f"wmr_fmu/fmi_runtime/{source.name}" in names
    assert "wmr_fmu/model/avskc.py" in names
