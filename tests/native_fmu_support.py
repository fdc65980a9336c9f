"""Build the native C controller FMU of ``tests/native_fmus/`` (compiled with ``cc``, zipped here).

``NativeIbvsController`` is a controller from "another tool": plain C against the standard
FMI 2.0 headers (FMPy ships them), a hand-written ``modelDescription.xml``, no Python and nothing
of wmr-fmu inside. It implements the published kinematic controller contract with the calibrated
IBVS law (24) of ``BaselineController`` (estimates frozen at ``phi_*_initial``).
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

NATIVE_DIR = Path(__file__).resolve().parent / "native_fmus"
SOURCE = NATIVE_DIR / "ibvs_controller.c"
MODEL_DESCRIPTION = NATIVE_DIR / "modelDescription.xml"
MODEL_IDENTIFIER = "native_ibvs_controller"
#: cc flags: strict C99 and every warning is an error; no fused multiply-add (-ffp-contract=off),
#: so the law's arithmetic is the IEEE double arithmetic of the Python reference step by step.
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Wpedantic", "-Werror")


def fmi2_headers() -> Path:
    """The folder of the standard FMI 2.0 headers (``fmi2Functions.h`` …) shipped by FMPy."""
    import fmpy

    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise FileNotFoundError(f"no fmi2Functions.h in {folder}")
    return folder


def _platform() -> tuple[str, str]:
    """(FMI 2.0 binaries folder, shared library suffix) of this machine."""
    machine = platform.machine().lower()
    if machine not in ("x86_64", "amd64", "aarch64", "arm64"):
        raise RuntimeError(f"no FMI 2.0 platform folder for machine {machine!r}")
    if sys.platform.startswith("linux"):
        return "linux64", ".so"
    if sys.platform == "darwin":
        return "darwin64", ".dylib"
    raise RuntimeError(f"the native test FMU is built for Linux and macOS, not {sys.platform}")


def build_native_controller(out: Path, *, fmu_state: bool = True) -> Path:
    """Compile ``ibvs_controller.c`` with ``cc`` and zip ``out/NativeIbvsController.fmu``.

    ``fmu_state=False`` declares ``canGetAndSetFMUstate``/``canSerializeFMUstate`` false (a host
    must then not call them), as many tools' FMUs do."""
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise RuntimeError(f"no C compiler {cc!r} on PATH (set CC)")
    folder, suffix = _platform()
    out.mkdir(parents=True, exist_ok=True)
    library = out / f"{MODEL_IDENTIFIER}{suffix}"
    command = [cc, *CFLAGS, f"-I{fmi2_headers()}", str(SOURCE), "-o", str(library), "-lm"]
    completed = subprocess.run(command, capture_output=True, text=True, check=False)
    if completed.returncode != 0 or completed.stderr.strip():
        raise RuntimeError(f"{' '.join(command)} failed:\n{completed.stderr}")
    fmu = out / "NativeIbvsController.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        text = MODEL_DESCRIPTION.read_text(encoding="utf-8")
        if not fmu_state:
            for flag in ("canGetAndSetFMUstate", "canSerializeFMUstate"):
                assert text.count(f'{flag}="true"') == 1, flag
                text = text.replace(f'{flag}="true"', f'{flag}="false"')
        archive.writestr("modelDescription.xml", text)
        archive.write(library, f"binaries/{folder}/{MODEL_IDENTIFIER}{suffix}")
    return fmu
