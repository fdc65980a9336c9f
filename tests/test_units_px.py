"""px is not an SI unit: px ↔ m and px/s ↔ 1/s connections are refused (issue 13, item 6)."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from fmpy import read_model_description
from master_support import build_test_fmu

from wmr_fmu.units import pixel_exponent, units_compatible

S_INV = (0, 0, -1, 0, 0, 0, 0, 0, 1.0, 0.0)  # a BaseUnit signature: s^-1
M = (0, 1, 0, 0, 0, 0, 0, 0, 1.0, 0.0)


@pytest.mark.parametrize(("unit", "power"), [
    ("px", 1), ("px/s", 1), ("px/s2", 1), ("px.m", 1), ("px/m", 1), ("1/px", -1),
    ("px2", 2), ("m", 0), ("1/s", 0), ("1", 0), ("N.m.s", 0), ("kg.m2", 0),
])
def test_pixel_exponent(unit: str, power: int) -> None:
    assert pixel_exponent(unit) == power


def test_rule() -> None:
    assert units_compatible("px/s", None, "px/s", None)  # same name
    assert units_compatible(None, None, "m", M)  # unit unknown
    assert not units_compatible("px/s", None, "1/s", S_INV)  # px without a BaseUnit
    assert not units_compatible("px/s", S_INV, "1/s", S_INV)  # a px unit with an SI base unit
    assert not units_compatible("px.m", M, "m", M)
    assert units_compatible("1/s", S_INV, "Hz", S_INV)  # same SI signature, no px
    assert not units_compatible("m", M, "1/s", S_INV)


def test_our_px_units_have_no_base_unit(built_fmus: dict[str, Path]) -> None:
    seen = set()
    for fmu in built_fmus.values():
        for unit in read_model_description(str(fmu)).unitDefinitions:
            if "px" in unit.name:
                seen.add(unit.name)
                assert unit.baseUnit is None, f"{fmu.name}: {unit.name} has a BaseUnit"
    assert {"px", "px/s", "px/s2", "px.m", "px/m"} <= seen


def _patch_units(src: Path, dst: Path, units: dict[str, dict[str, str]],
                 ports: dict[str, str] | None = None) -> Path:
    """A copy of ``src`` whose unit definitions (and some ports' units) are rewritten."""
    with zipfile.ZipFile(src) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    root = ET.fromstring(members["modelDescription.xml"])
    defs = root.find("UnitDefinitions")
    assert defs is not None
    for name, base in units.items():
        unit = next((u for u in defs if u.get("name") == name), None)
        if unit is None:
            unit = ET.SubElement(defs, "Unit", name=name)
        for old in unit.findall("BaseUnit"):
            unit.remove(old)
        ET.SubElement(unit, "BaseUnit", base)
    for sv in root.iter("ScalarVariable"):
        if ports and sv.get("name") in ports:
            sv[0].set("unit", ports[sv.get("name")])
    members["modelDescription.xml"] = ET.tostring(root, xml_declaration=True, encoding="UTF-8")
    with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return dst


def _run(tmp_path: Path, instances: dict[str, str], connection: str) -> subprocess.CompletedProcess:
    text = f'stop_time = 0.1\noutput_interval = 0.01\nconnections = ["{connection}"]\n'
    for name, fmu in instances.items():
        text += f'[instances.{name}]\nfmu = "{fmu}"\nstep = 0.01\n'
    p = tmp_path / "units.toml"
    p.write_text(text, encoding="utf-8")
    return subprocess.run([sys.executable, "-m", "wmr_fmu.cli", "run", str(p), "--out",
                           str(tmp_path / "out"), "--no-plots"],
                          capture_output=True, text=True, timeout=300)


def _refused(proc: subprocess.CompletedProcess, tmp_path: Path, what: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"unit mismatch: {what}" in proc.stderr, proc.stderr
    assert not (tmp_path / "out").exists()


def test_px_m_to_m_is_refused(tmp_path: Path, built_fmus: dict[str, Path]) -> None:
    proc = _run(tmp_path, {"controller": str(built_fmus["AvskcController"]),
                           "camera": str(built_fmus["CameraSensor"])},
                "controller.phi_a_3 -> camera.x_p")
    _refused(proc, tmp_path, "'controller.phi_a_3' is [px.m], 'camera.x_p' is [m]")


def test_px_per_s_to_1_per_s_is_refused(tmp_path: Path, built_fmus: dict[str, Path]) -> None:
    """An input in 1/s with its SI base unit (as any tool writes it) and our px/s output; and
    the same with a px/s that carries the base unit of 1/s (an FMU of another tool or an older
    build): both refused."""
    gain = build_test_fmu("wmrtest_gain", tmp_path / "g")
    rate = _patch_units(gain, tmp_path / "rate.fmu", {"1/s": {"s": "-1"}}, {"u": "1/s"})
    trajectory = built_fmus["ImageTrajectory"]
    proc = _run(tmp_path, {"trajectory": str(trajectory), "rate": str(rate)},
                "trajectory.u_d_dot -> rate.u")
    _refused(proc, tmp_path, "'trajectory.u_d_dot' is [px/s], 'rate.u' is [1/s]")
    old = _patch_units(trajectory, tmp_path / "old_trajectory.fmu", {"px/s": {"s": "-1"}})
    proc = _run(tmp_path, {"trajectory": str(old), "rate": str(rate)},
                "trajectory.u_d_dot -> rate.u")
    _refused(proc, tmp_path, "'trajectory.u_d_dot' is [px/s], 'rate.u' is [1/s]")
