"""Bad input caught before any FMU runs: one line naming the file, the item and the fault."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from master_support import build_all_test_fmus

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.master import run_scenario
from wmr_fmu.scenario import load_scenario


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    built = build_all_test_fmus(tmp_path_factory.mktemp("check_fmus"))
    return {k.removeprefix("wmrtest_"): v for k, v in built.items()}


BASE = """stop_time = 1.0
output_interval = 0.1
connections = [{conns}]
{record}
[instances.ramp]
fmu = "{ramp}"
step = 0.1
parameters = {{ {ramp_params} }}
[instances.gain]
fmu = "{gain}"
step = 0.1
[instances.counter]
fmu = "{counter}"
step = 0.1
"""


def make(tmp_path: Path, fmus: dict[str, Path], conns: str = '"ramp.y -> gain.u"',
         ramp_params: str = "slope = 1.0", record: str = "", **paths: str) -> Path:
    values = {k: str(v) for k, v in fmus.items()} | paths
    p = tmp_path / "bad.toml"
    p.write_text(BASE.format(conns=conns, ramp_params=ramp_params, record=record, **values),
                 encoding="utf-8")
    return p


def rejected(p: Path, out: Path) -> str:
    with pytest.raises(WmrFmuError) as info:
        run_scenario(load_scenario(p), out, progress=False)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(p)), msg
    assert not out.exists(), "a bad scenario must run nothing"
    return msg


@pytest.mark.parametrize(
    ("kwargs", "item", "what"),
    [
        ({"conns": '"ramp.nope -> gain.u"'}, "connections[0] 'ramp.nope -> gain.u'",
         "has no variable 'nope'"),
        ({"conns": '"ramp.y -> gain.nope"'}, "connections[0]", "has no variable 'nope'"),
        ({"conns": '"gain.u -> counter.u"'}, "connections[0]", "is an input, not an output"),
        ({"conns": '"ramp.y -> gain.y"'}, "connections[0]", "is an output, not an input"),
        ({"conns": '"ramp.y -> gain.k"'}, "connections[0]", "is a parameter, not an input"),
        ({"conns": '"counter.steps -> gain.u"'}, "connections[0]",
         "type mismatch: 'counter.steps' is Integer, 'gain.u' is Real"),
        ({"conns": '"counter.odd -> counter.count"'}, "connections[0]",
         "type mismatch: 'counter.odd' is Boolean"),
        ({"conns": '"counter.last_time -> gain.u"'}, "connections[0]",
         "unit mismatch: 'counter.last_time' is [s], 'gain.u' is [m]"),
        ({"ramp_params": "slop = 1.0"}, "instances.ramp.parameters.slop",
         "unknown parameter: ramp (WmrTestRamp) has no variable 'slop'"),
        ({"ramp_params": 'slope = "steep"'}, "instances.ramp.parameters.slope",
         "Real parameter needs a number"),
        ({"ramp_params": "slope = true"}, "instances.ramp.parameters.slope",
         "Real parameter needs a number"),
        ({"ramp_params": "y = 1.0"}, "instances.ramp.parameters.y", "is an output, not a parameter"),
        ({"record": 'record = ["gain.nothing"]'}, "record[0]", "has no variable 'nothing'"),
        ({"record": 'record = ["gain.u"]'}, "record[0]", "only outputs can be recorded"),
    ],
)
def test_rejected_before_running(tmp_path: Path, fmus: dict[str, Path], kwargs: dict,
                                 item: str, what: str) -> None:
    msg = rejected(make(tmp_path, fmus, **kwargs), tmp_path / "out")
    assert f": {item}" in msg, msg
    assert what in msg, msg


def test_missing_and_unreadable_fmus(tmp_path: Path, fmus: dict[str, Path]) -> None:
    msg = rejected(make(tmp_path, fmus, gain=str(tmp_path / "absent.fmu")), tmp_path / "out")
    assert ": instances.gain.fmu: FMU file not found" in msg
    junk = tmp_path / "junk.fmu"
    junk.write_text("this is not a zip archive")
    msg = rejected(make(tmp_path, fmus, gain=str(junk)), tmp_path / "out")
    assert ": instances.gain.fmu: unreadable FMU" in msg
    msg = rejected(make(tmp_path, fmus, gain="NoSuchFmu"), tmp_path / "out")
    assert ": instances.gain.fmu:" in msg and "NoSuchFmu" in msg
    msg = rejected(make(tmp_path, fmus, gain="missing_slave.py"), tmp_path / "out")
    assert ": instances.gain.fmu: slave script not found" in msg


def test_fmu_path_relative_to_the_scenario_file(tmp_path: Path, fmus: dict[str, Path]) -> None:
    sub = tmp_path / "fmus"
    sub.mkdir()
    for f in fmus.values():
        (sub / f.name).write_bytes(f.read_bytes())
    p = make(tmp_path, fmus, **{k: f"fmus/{v.name}" for k, v in fmus.items()})
    result = run_scenario(load_scenario(p), tmp_path / "out", progress=False)
    assert result.meta["status"] == "ok"


def test_cli_bad_input_is_one_line_exit_2(tmp_path: Path, fmus: dict[str, Path]) -> None:
    p = make(tmp_path, fmus, conns='"counter.last_time -> gain.u"')
    proc = subprocess.run([sys.executable, "-m", "wmr_fmu.cli", "run", str(p), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "unit mismatch" in proc.stderr
    assert not (tmp_path / "o").exists()
    proc = subprocess.run([sys.executable, "-m", "wmr_fmu.cli", "run", "no-such-scenario"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "no shipped scenario" in proc.stderr
