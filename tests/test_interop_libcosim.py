"""libcosim (Open Simulation Platform's C++ engine, ``pip install libcosimpy``) runs the exported
paper scenarios from the ``.ssp`` archive and from ``OspSystemStructure.xml``, and its image-point
trajectory matches our master's when our master uses the same coupling scheme.

libcosim's fixed-step algorithm transfers an output to an input only at the communication points
the source and the target share, i.e. sample-and-hold Jacobi: every instance stepping at t sees the
outputs its sources had at their last communication point <= t. That is our master's
``coupling = "jacobi"``.

- pcc, upcc at their own multi-rate steps (plant 5 ms, camera/trajectory/controller 10 ms), 1 s.
- tlc, tcc at their own steps (plant 0.1 ms, AVSDC 0.2 ms, camera 10 ms): the AVSDC loop at the
  paper's gains diverges under sample-and-hold Jacobi — in libcosim and in our Jacobi master at
  the same communication point (t = 4.1 ms for tlc, 3.8 ms for tcc) with the same plant error;
  only Gauss–Seidel (their default) is stable at these rates. Their trajectories are compared
  with every instance at 0.1 ms for 0.05 s (AVSDC ``frame_period`` = the camera step).
- Tolerance on the image point (camera u, v): 1e-9 px; every other output: 1e-9 relative + 1e-9
  absolute. Measured: ≤ 1.2e-13 px (libcosim hands the FMUs communication points and step sizes
  a few ulp away from ours: it counts integer nanoseconds).
- Gauss–Seidel against libcosim differs by far more (asserted > 1e-3 px, so the comparison tells
  the schemes apart). Measured max |Δu|, |Δv|: pcc 1.30, 1.16 px; upcc 3.46, 2.41 px; tlc
  (0.1 ms) 5.9e-3, 5.4e-3 px; tcc (0.1 ms) 0.010, 0.0099 px.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from interop_support import (
    PAPER_SCENARIOS,
    equal_rates,
    load,
    max_difference,
    read_csv,
    resolver,
    run_libcosim,
    run_master,
    with_coupling,
)

from wmr_fmu import ssp
from wmr_fmu.scenario import Scenario

IMAGE_POINT = ("camera.u", "camera.v")
IMAGE_TOLERANCE_PX = 1e-9
#: Gauss–Seidel must differ from libcosim by more than this (px) on the image point.
SCHEME_DIFFERENCE_PX = 1e-3

#: scenario -> None (its own steps, 1 s) or (common step, stop time, output interval)
SYSTEMS: dict[str, tuple[str, str, str] | None] = {
    "pcc": None,
    "upcc": None,
    "tlc-phi-b-1e8": ("0.0001", "0.05", "0.001"),
    "tcc-phi-b-1e8": ("0.0001", "0.05", "0.001"),
}


def _system(name: str) -> Scenario:
    rates = SYSTEMS[name]
    if rates is None:
        return load(name, "1")
    step, stop, interval = rates
    return equal_rates(load(name, stop), step, output_interval=interval)


@pytest.fixture(scope="module")
def exported(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    """scenario -> (system, .ssp path, OspSystemStructure.xml path, our Jacobi and GS results)."""
    out = {}
    for name in PAPER_SCENARIOS:
        system = _system(name)
        folder = tmp_path_factory.mktemp(name)
        archive = ssp.export_ssp(system, folder / f"{name}.ssp", resolve_fmu=resolver(built_fmus))
        osp_xml = ssp.export_osp(system, folder / "osp", resolve_fmu=resolver(built_fmus))
        jacobi = run_master(with_coupling(system, "jacobi"), folder / "jacobi", built_fmus)
        gauss_seidel = run_master(with_coupling(system, "gauss-seidel"), folder / "gs",
                                  built_fmus)
        out[name] = (system, archive, osp_xml, jacobi, gauss_seidel)
    return out


@pytest.mark.parametrize("config", ["ssp", "osp"])
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_libcosim_matches_our_jacobi_master(name: str, config: str, exported: dict,
                                            tmp_path: Path) -> None:
    system, archive, osp_xml, jacobi, gauss_seidel = exported[name]
    # the .ssp says stop time and output interval itself; OspSystemStructure.xml has no interval
    if config == "ssp":
        completed = run_libcosim(archive, tmp_path, None)
    else:
        completed = run_libcosim(osp_xml, tmp_path, system)
    assert completed.returncode == 0, completed.stderr[-2000:]
    theirs = read_csv(tmp_path / "result.csv")
    rows = int((system.stop_time - system.start_time) / system.output_interval)
    assert len(theirs["time"]) == rows  # every output point after the start
    assert set(theirs) == set(jacobi), "libcosim observed the same outputs"

    image = max_difference(jacobi, theirs, IMAGE_POINT)
    assert max(image.values()) <= IMAGE_TOLERANCE_PX, image
    for column in theirs:
        if column != "time":
            ours = jacobi[column][1:]
            np.testing.assert_allclose(theirs[column], ours, rtol=1e-9, atol=1e-9,
                                       err_msg=column)
    moved = np.ptp(theirs["camera.u"]) + np.ptp(theirs["camera.v"])
    assert moved > 1.0, "the image point moves during the run"

    scheme = max_difference(gauss_seidel, theirs, IMAGE_POINT)
    assert max(scheme.values()) > SCHEME_DIFFERENCE_PX, scheme

    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["tool"] == "libcosim" and meta["status"] == "ok"
    versions = meta["tool_versions"]
    for key in ("libcosim", "libcosimc", "libcosimpy", "wmr_fmu", "fmpy", "pythonfmu"):
        assert versions.get(key), key
    assert meta["config_kind"] == config


def test_libcosim_reports_a_failing_fmu(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    """An FMU error (a bad parameter) ends the libcosim run with the FMU's message. libcosim
    lets an error during initialisation escape as an uncaught C++ exception (the process aborts):
    one more reason to run it in a subprocess."""
    from wmr_fmu.scenario import with_overrides

    system = with_overrides(_system("pcc"), ["plant.substeps=0"])
    archive = ssp.export_ssp(system, tmp_path / "bad.ssp", resolve_fmu=resolver(built_fmus))
    completed = run_libcosim(archive, tmp_path / "out", system)
    assert completed.returncode != 0, completed.stderr[-2000:]
    assert "substeps must be >= 1, got 0" in completed.stderr
    assert not (tmp_path / "out" / "result.csv").exists()


@pytest.mark.parametrize("name", ["tlc-phi-b-1e8", "tcc-phi-b-1e8"])
def test_at_their_own_rates_libcosim_and_our_jacobi_agree_on_tlc_tcc(
    name: str, built_fmus: dict[str, Path], tmp_path: Path
) -> None:
    """Same outcome at the scenario's own steps: either both run and match, or both stop at the
    same communication point with the same FMU error (the AVSDC loop diverging)."""
    from dataclasses import replace
    from fractions import Fraction

    from wmr_fmu.master import SimulationFailedError
    from wmr_fmu.scenario import with_overrides

    system = with_overrides(replace(load(name, "0.1"), output_interval=Fraction(1, 1000)))
    archive = ssp.export_ssp(system, tmp_path / f"{name}.ssp", resolve_fmu=resolver(built_fmus))
    completed = run_libcosim(archive, tmp_path / "libcosim", system)
    try:
        ours = run_master(with_coupling(system, "jacobi"), tmp_path / "ours", built_fmus)
    except SimulationFailedError as failure:
        where = failure.meta["failure"]
        assert completed.returncode != 0, "libcosim ran what our Jacobi master could not"
        assert where["instance"] in completed.stderr
        assert f"doStep at t={where['time']:g}:" in completed.stderr, (where, completed.stderr)
        assert where["message"].splitlines()[-1].split(": ", 1)[-1] in completed.stderr
        meta = json.loads((tmp_path / "libcosim" / "meta.json").read_text())
        assert meta["status"] == "failed" and where["instance"] in meta["failure"]
        rows = read_csv(tmp_path / "libcosim" / "result.csv")["time"]
        assert len(rows) > 0 and rows[-1] <= where["time"]  # the rows before the failure
        return
    assert completed.returncode == 0, completed.stderr[-2000:]
    theirs = read_csv(tmp_path / "libcosim" / "result.csv")
    image = max_difference(ours, theirs, IMAGE_POINT)
    assert max(image.values()) <= IMAGE_TOLERANCE_PX, image
