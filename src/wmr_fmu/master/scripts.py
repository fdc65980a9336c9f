"""Scenario-local FMUs: a pythonfmu slave script (``.py``) named in a scenario is built on demand.

``fmu = "fmus/my_source.py"`` in a scenario builds the script with pythonfmu into
``<script dir>/build/<stem>-<hash>.fmu`` (rebuilt when the script changes) and uses that FMU.
pythonfmu 0.7 cannot declare units or output dependencies, so the script may define two literal
module-level dicts, read without executing the script (:func:`ast.literal_eval`):

* ``PORT_UNITS = {"force": "N", ...}`` — units of Real variables (added with ``UnitDefinitions``);
* ``OUTPUT_DEPENDENCIES = {"force": [], ...}`` — the inputs each output depends on directly
  (``[]`` = no direct feed-through; without an entry FMI 2.0 means "all inputs").

The script's module name must be unique in the process (pythonfmu FMUs share ``sys.modules``).
"""

from __future__ import annotations

import ast
import hashlib
from pathlib import Path

from ..atomic import commit
from ..errors import WmrFmuError
from ..model_description import post_process_fmu, units_and_dependencies


def _literal(tree: ast.Module, name: str) -> dict:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == name for t in node.targets
        ):
            value = ast.literal_eval(node.value)
            if not isinstance(value, dict):
                raise ValueError(f"{name} must be a dict literal")
            return value
    return {}


def build_script_fmu(script: Path, where: str) -> Path:
    """The FMU built from a pythonfmu slave script (cached by content hash)."""
    if not script.is_file():
        raise WmrFmuError(f"{where}: slave script not found: {script}")
    source = script.read_bytes()
    digest = hashlib.sha256(source).hexdigest()[:12]
    out_dir = script.parent / "build"
    fmu = out_dir / f"{script.stem}-{digest}.fmu"
    if fmu.is_file():
        return fmu
    try:
        tree = ast.parse(source, filename=str(script))
        units = _literal(tree, "PORT_UNITS")
        deps = _literal(tree, "OUTPUT_DEPENDENCIES")
    except (SyntaxError, ValueError) as exc:
        raise WmrFmuError(f"{where}: {script}: {exc}") from None
    from pythonfmu.builder import FmuBuilder

    out_dir.mkdir(parents=True, exist_ok=True)
    staging = out_dir / f".staging-{digest}"
    staging.mkdir(exist_ok=True)
    try:
        built = Path(FmuBuilder.build_FMU(script, dest=staging))
        post_process_fmu(built, units_and_dependencies(units, deps))
        commit(built, fmu)
    except WmrFmuError:
        raise
    except Exception as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise WmrFmuError(f"{where}: cannot build an FMU from {script}: {first}") from None
    finally:
        for p in staging.glob("*"):
            p.unlink(missing_ok=True)
        staging.rmdir()
    return fmu
