"""Shared helpers of the reliability suite: counts for the test report, scenario files on
fault-injection builds, and running the real command line in a subprocess."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "scenarios"

#: Figures printed in the terminal summary (see conftest.py): name -> count or text.
COUNTS: dict[str, object] = {}
TALLIES: dict[str, Counter[str]] = {}


def count(name: str, value: object) -> None:
    COUNTS[name] = value


def tally(name: str, key: str, n: int = 1) -> None:
    TALLIES.setdefault(name, Counter())[key] += n


#: For each FMU: a shipped scenario that uses it, and its instance name there.
HOST_SCENARIO: dict[str, tuple[str, str]] = {
    "WmrPlant": ("upcc", "plant"),
    "CameraSensor": ("upcc", "camera"),
    "ImageTrajectory": ("upcc", "trajectory"),
    "AvskcController": ("upcc", "controller"),
    "BaselineController": ("upcc-baseline", "controller"),
    "AvsdcController": ("avsdc-100hz", "controller"),
}

_FMU_LINE = re.compile(r'^fmu = "([A-Za-z]+)"', re.MULTILINE)


def scenario_on(name: str, fmus: dict[str, Path], directory: Path) -> Path:
    """The shipped scenario ``name`` with every instance on the given FMU files."""
    text = (SCENARIOS / f"{name}.toml").read_text(encoding="utf-8")
    text, n = _FMU_LINE.subn(lambda m: f'fmu = "{fmus[m.group(1)]}"', text)
    assert n >= 4, name
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


@dataclass
class CliRun:
    returncode: int
    stdout: str
    stderr: str

    @property
    def signalled(self) -> bool:
        return self.returncode < 0 or self.returncode >= 128

    def error_lines(self, command: str = "run") -> list[str]:
        return [line for line in self.stderr.splitlines()
                if line.startswith(f"wmr-fmu {command}: error:")]


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONFAULTHANDLER"] = "1"  # a crash would print a C-level traceback: visible in stderr
    env.pop("PYTHONWARNINGS", None)
    return env


def run_cli(*args: str, timeout: float = 120.0, cwd: Path | None = None,
            env: dict[str, str] | None = None) -> CliRun:
    """``python -m wmr_fmu.cli ARGS`` in a fresh process (``env``: extra variables)."""
    proc = subprocess.run([sys.executable, "-m", "wmr_fmu.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd, env={**child_env(), **(env or {})},
                          check=False)
    return CliRun(proc.returncode, proc.stdout, proc.stderr)


def run_cli_measured(*args: str, timeout: float = 120.0, cwd: Path | None = None,
                     env: dict[str, str] | None = None) -> tuple[CliRun, int]:
    """:func:`run_cli`, and the child's peak resident memory in kB (``wait4``'s ``ru_maxrss``)."""
    return _spawn_measured([sys.executable, "-m", "wmr_fmu.cli", *args], timeout, cwd, env)


def _spawn_measured(cmd: list[str], timeout: float, cwd: Path | None,
                    env: dict[str, str] | None) -> tuple[CliRun, int]:
    import tempfile
    import time

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, cwd=cwd,
                                env={**child_env(), **(env or {})})
        deadline = time.monotonic() + timeout
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid == proc.pid:
                break
            if time.monotonic() > deadline:
                proc.kill()
                _, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.02)
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return CliRun(proc.returncode, out.read(), err.read()), int(usage.ru_maxrss)


def run_batch(argvs: list[list[str]], spec: Path, *, timeout: float = 400.0,
              env: dict[str, str] | None = None) -> tuple[list[dict], int, CliRun]:
    """Many ``wmr-fmu`` command lines in one subprocess (``cli_batch.py``).

    Returns one record per command line (rc, stderr, traceback, wall_s), the batch process's
    peak resident memory in kB and the batch process's own outcome."""
    import json

    spec.write_text(json.dumps(argvs), encoding="utf-8")
    batch = Path(__file__).with_name("cli_batch.py")
    run, peak = _spawn_measured([sys.executable, str(batch), str(spec)], timeout, None, env)
    records = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    return records, peak, run


def signal_name(returncode: int) -> str:
    if returncode < 0:
        try:
            return signal.Signals(-returncode).name
        except ValueError:
            return f"signal {-returncode}"
    return f"exit {returncode}"
