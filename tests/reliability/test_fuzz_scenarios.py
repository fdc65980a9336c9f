"""Fuzzed scenario files (hypothesis): mutations of every shipped scenario — wrong types, unknown
keys, missing keys, dangling and ill-typed connections, extreme and non-finite numbers, huge, tiny,
zero and malformed steps, broken TOML, missing or bogus FMU files. Each one must either run or be
rejected with a one-line error: no traceback, no hang.

Two levels, so that most cases stay cheap:

1. every case is checked in this process exactly as ``wmr-fmu run`` checks it before anything is
   instantiated (:func:`load_scenario`, :func:`with_overrides`, :func:`load_system`): any
   exception other than a one-line :class:`WmrFmuError` fails the test (hypothesis shrinks it);
2. every accepted case (up to :data:`MAX_RUNS`) and a sample of the rejected ones then go
   through the real command line (``wmr_fmu.cli.main``) in two batch subprocesses with a step
   watchdog; accepted cases run for a short stop time. Each must end with exit code 0 (result
   and meta written) or 2 with exactly one ``wmr-fmu run: error:`` line, with no exception
   escaping and within the time limit.
"""

from __future__ import annotations

import copy
import datetime as dt
import hashlib
import json
import math
import subprocess
import sys
import time
import tomllib
import zipfile
from concurrent.futures import ThreadPoolExecutor
from fractions import Fraction
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wmr_fmu.errors import WmrFmuError
from wmr_fmu.fmubuild import FMU_NAMES
from wmr_fmu.master import load_system
from wmr_fmu.scenario import load_scenario, with_overrides

from .support import SCENARIOS, child_env, count, tally

CASES = 1100
MAX_RUNS = 60
REJECTED_VIA_CLI = 80
BASE_STOP = Fraction(4, 100)  # every shipped step divides 0.04 s
RUN_STOP_LIMIT = Fraction(1, 2)

# ------------------------------------------------------------------------------------- TOML out


def _key(k: str) -> str:
    return json.dumps(k, ensure_ascii=False)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, dt.datetime | dt.date | dt.time):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dump_toml(doc: dict[str, Any], path: tuple[str, ...] = ()) -> str:
    lines = [f"{_key(k)} = {_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    text = "\n".join(lines) + ("\n" if lines else "")
    for k, v in doc.items():
        if isinstance(v, dict):
            sub = (*path, k)
            text += "\n[" + ".".join(_key(p) for p in sub) + "]\n" + dump_toml(v, sub)
    return text


# ------------------------------------------------------------------------------------- bases


def _bases() -> dict[str, dict[str, Any]]:
    bases = {}
    for path in sorted(SCENARIOS.glob("*.toml")):
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
        doc["stop_time"] = float(BASE_STOP)
        doc.pop("description", None)
        for spec in doc["instances"].values():
            fmu = spec["fmu"]
            if "/" in fmu or fmu.endswith((".py", ".fmu")):
                spec["fmu"] = str((path.parent / fmu).resolve())
        bases[path.stem] = doc
    return bases


BASES = _bases()
BASE_TEXT = {name: dump_toml(doc) for name, doc in BASES.items()}

# ------------------------------------------------------------------------------------- mutations

EXTREMES = [math.nan, math.inf, -math.inf, 0, 0.0, -0.0, -1, -1e-3, 1e300, -1e300, 5e-324,
            1e-9, 1e-12, 2**63 - 1, -(2**63), 1.7976931348623157e308, 3, 0.5, 1e6, 1e-300]
ODD_VALUES = ["text", "", " ", "WmrPlant", "1/0", "1/3", "nan", 7, -1, 0, 3.5, True, False, [],
              [1, "a"], ["camera.u"], {}, {"x": 1}, dt.datetime(1979, 5, 27, 7, 32), dt.date(2020, 1, 1),
              "ünïcödé", "a" * 500, "../../etc/passwd"]
STEPS = [0, 0.0, -0.01, 1e9, 1e-10, 1e-9, 1e-7, "1/300", "1/7", "1/0", "abc", " 0.01 ", 0.0123,
         3, 1e300, math.nan, math.inf, "0.04", 0.04, 0.02, "2e-4", True]
KEYS = ["colour", "stop", "Step", "fmu ", "parameters2", "x" * 300, "ünï", "", "instances",
        "record", "1", "a.b", "step"]


def _leaf_paths(doc: Any, path: tuple = ()) -> list[tuple]:
    out = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append((*path, k))
            out += _leaf_paths(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.append((*path, i))
            out += _leaf_paths(v, (*path, i))
    return out


def _get_parent(doc: Any, path: tuple) -> Any:
    for p in path[:-1]:
        doc = doc[p]
    return doc


def _numeric_paths(doc: dict) -> list[tuple]:
    return [p for p in _leaf_paths(doc)
            if isinstance(_get_parent(doc, p)[p[-1]], int | float)
            and not isinstance(_get_parent(doc, p)[p[-1]], bool)]


def _instances(doc: dict) -> dict:
    """The ``instances`` table, or {} when an earlier mutation replaced it by a non-table."""
    inst = doc.get("instances")
    return inst if isinstance(inst, dict) else {}


def _instance_names(doc: dict) -> list[str]:
    inst = doc.get("instances")
    return list(inst) if isinstance(inst, dict) and inst else ["plant"]


def _ports(doc: dict) -> list[str]:
    """Some real and some bogus port references for this document."""
    names = _instance_names(doc)
    variables = ["u", "v", "visible", "v_cmd", "x_p", "theta", "x0", "force_cmd", "depth",
                 "nothing", "u_d", "image_error_norm", "mode", "fault_kind"]
    return [f"{n}.{v}" for n in [*names, "ghost"] for v in variables]


def mutate(data: st.DataObject, doc: dict, op: str, fixtures: dict[str, Path]) -> None:
    draw = data.draw
    if op == "wrong_type":
        paths = _leaf_paths(doc)
        if paths:
            path = draw(st.sampled_from(paths))
            _get_parent(doc, path)[path[-1]] = copy.deepcopy(draw(st.sampled_from(ODD_VALUES)))
    elif op == "unknown_key":
        names = _instance_names(doc)
        where = draw(st.sampled_from([(), *[("instances", n) for n in names],
                                      *[("instances", n, "parameters") for n in names]]))
        target = doc
        for p in where:
            target = target.setdefault(p, {}) if isinstance(target, dict) else {}
        if isinstance(target, dict):
            key = draw(st.one_of(st.sampled_from(KEYS), st.text(max_size=12)))
            target[key] = copy.deepcopy(draw(st.sampled_from([*ODD_VALUES, *EXTREMES])))
    elif op == "delete_key":
        paths = [p for p in _leaf_paths(doc) if isinstance(p[-1], str)]
        if paths:
            path = draw(st.sampled_from(paths))
            del _get_parent(doc, path)[path[-1]]
    elif op == "connection":
        conns = doc.setdefault("connections", [])
        if not isinstance(conns, list):
            return
        ports = _ports(doc)
        variant = draw(st.sampled_from(["replace_end", "swap", "no_arrow", "two_arrows", "dup",
                                        "random_pair", "not_a_string", "spaces", "drop"]))
        i = draw(st.integers(0, max(0, len(conns) - 1)))
        conn = conns[i] if conns and isinstance(conns[i], str) else "plant.x_p -> camera.x_p"
        a, _, b = conn.partition("->")
        if variant == "replace_end":
            new = draw(st.sampled_from(ports))
            conn = f"{new} -> {b.strip()}" if draw(st.booleans()) else f"{a.strip()} -> {new}"
        elif variant == "swap":
            conn = f"{b.strip()} -> {a.strip()}"
        elif variant == "no_arrow":
            conn = conn.replace("->", "=>")
        elif variant == "two_arrows":
            conn = f"{conn} -> {draw(st.sampled_from(ports))}"
        elif variant == "dup":
            conns.append(conn)
        elif variant == "random_pair":
            conn = f"{draw(st.sampled_from(ports))} -> {draw(st.sampled_from(ports))}"
        elif variant == "spaces":
            conn = "  " + conn.replace(".", " . ", 1)
        elif variant == "drop" and conns:
            conns.pop(i)
            return
        if variant == "not_a_string":
            conns.append(draw(st.sampled_from([1, True, [], {}, 2.5])))
        elif conns:
            conns[i] = conn
        else:
            conns.append(conn)
    elif op == "extreme_number":
        paths = _numeric_paths(doc)
        if paths:
            path = draw(st.sampled_from(paths))
            _get_parent(doc, path)[path[-1]] = draw(st.sampled_from(EXTREMES))
    elif op == "parameter_value":
        names = _instance_names(doc)
        inst = _instances(doc).get(draw(st.sampled_from(names)))
        if isinstance(inst, dict):
            params = inst.setdefault("parameters", {})
            if isinstance(params, dict) and params:
                key = draw(st.sampled_from(sorted(params)))
                params[key] = draw(st.sampled_from([*EXTREMES, *ODD_VALUES]))
    elif op == "step":
        names = _instance_names(doc)
        inst = _instances(doc).get(draw(st.sampled_from(names)))
        if isinstance(inst, dict):
            inst["step"] = draw(st.sampled_from(STEPS))
    elif op == "times":
        key = draw(st.sampled_from(["start_time", "stop_time", "output_interval"]))
        doc[key] = draw(st.sampled_from([*STEPS, *EXTREMES, 0.04, 20.0, 3600.0, -5.0]))
    elif op == "instance":
        names = _instance_names(doc)
        variant = draw(st.sampled_from(["remove", "rename", "bad_fmu", "add"]))
        instances = doc.get("instances")
        if not isinstance(instances, dict):
            return
        name = draw(st.sampled_from(names))
        if variant == "remove":
            instances.pop(name, None)
        elif variant == "rename":
            new = draw(st.sampled_from(["plant2", "9lives", "has space", "ünï", "", "a.b"]))
            if name in instances:
                instances[new] = instances.pop(name)
        else:
            fmu = draw(st.sampled_from(["Nope", "wmrplant", "missing.fmu", "./", "missing.py",
                                        str(fixtures["text.fmu"]), str(fixtures["empty.fmu"]),
                                        str(fixtures["no_md.fmu"]), str(fixtures["broken.py"]),
                                        str(fixtures["dir.fmu"]), *FMU_NAMES]))
            if variant == "bad_fmu" and isinstance(instances.get(name), dict):
                instances[name]["fmu"] = fmu
            else:
                instances["extra"] = {"fmu": fmu, "step": 0.01}
    elif op == "record":
        doc["record"] = draw(st.lists(st.one_of(st.sampled_from(_ports(doc)),
                                                st.sampled_from(["plant", 3, "", "a.b.c"])),
                                      max_size=4))
    elif op == "order":
        names = _instance_names(doc)
        doc["order"] = draw(st.one_of(st.permutations(names).map(list),
                                      st.lists(st.sampled_from([*names, "ghost", 1]), max_size=6)))
        if draw(st.booleans()):
            doc["coupling"] = draw(st.sampled_from(["jacobi", "gauss-seidel"]))
    elif op == "coupling":
        doc["coupling"] = draw(st.sampled_from(["jacobi", "gauss-seidel", "gauss_seidel", "", 1,
                                                "JACOBI"]))


def text_mutation(data: st.DataObject, text: str) -> str:
    variant = data.draw(st.sampled_from(["truncate", "insert", "duplicate_line", "bytes"]))
    i = data.draw(st.integers(0, max(0, len(text) - 1)))
    if variant == "truncate":
        return text[:i]
    if variant == "insert":
        return text[:i] + data.draw(st.sampled_from(["[", "]", "=", '"', "\n[x]\n", "\x00", "\\",
                                                     "\n\n[instances]\n", "ü", "#"])) + text[i:]
    if variant == "duplicate_line":
        lines = text.splitlines(keepends=True)
        j = i % max(1, len(lines))
        return "".join(lines[: j + 1] + lines[j:])
    return text[:i] + "\udcff"  # not encodable: written with surrogateescape -> invalid UTF-8


OPS = ["wrong_type", "unknown_key", "delete_key", "connection", "extreme_number",
       "parameter_value", "step", "times", "instance", "record", "order", "coupling", "text"]


def _fixtures(directory: Path) -> dict[str, Path]:
    directory.mkdir(parents=True, exist_ok=True)
    f = {"text.fmu": directory / "text.fmu", "empty.fmu": directory / "empty.fmu",
         "no_md.fmu": directory / "no_md.fmu", "broken.py": directory / "broken.py",
         "dir.fmu": directory / "dir.fmu"}
    f["text.fmu"].write_text("not a zip archive\n", encoding="utf-8")
    f["empty.fmu"].write_bytes(b"")
    with zipfile.ZipFile(f["no_md.fmu"], "w") as zf:
        zf.writestr("resources/readme.txt", "no modelDescription.xml here")
    f["broken.py"].write_text("class Broken(:\n", encoding="utf-8")
    f["dir.fmu"].mkdir(exist_ok=True)
    return f


def _lcm(values: list[Fraction]) -> Fraction:
    num, den = 1, 0
    for v in values:
        num = math.lcm(num, v.numerator)
        den = math.gcd(den, v.denominator)
    return Fraction(num, den)


def _run_stop(scenario: Any) -> Fraction | None:
    """None: run as written; else the stop time to run to (a short, valid one), or raise."""
    if scenario.stop_time - scenario.start_time <= RUN_STOP_LIMIT:
        return None
    period = _lcm([s.step for s in scenario.instances.values()] + [scenario.output_interval])
    n = max(1, math.ceil(BASE_STOP / period))
    return scenario.start_time + n * period


def test_fuzzed_scenarios_run_or_are_rejected_in_one_line(built_fmus: dict[str, Path],
                                                          tmp_path: Path) -> None:
    fixtures = _fixtures(tmp_path / "fixtures")
    cases_dir = tmp_path / "cases"
    cases_dir.mkdir()

    def resolve(name: str) -> Path:
        if name not in built_fmus:
            raise WmrFmuError(f"unknown FMU name '{name}' (ours: {', '.join(FMU_NAMES)})")
        return built_fmus[name]

    seen: dict[str, dict[str, Any]] = {}
    generated = [0]
    slowest = [0.0]

    @settings(max_examples=CASES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(data=st.data(), base=st.sampled_from(sorted(BASES)),
           ops=st.lists(st.sampled_from(OPS), min_size=1, max_size=3))
    def one_case(data: st.DataObject, base: str, ops: list[str]) -> None:
        generated[0] += 1
        doc = copy.deepcopy(BASES[base])
        text = None
        for op in ops:
            if op == "text":
                text = text_mutation(data, text if text is not None else dump_toml(doc))
            elif text is None:
                mutate(data, doc, op, fixtures)
        if text is None:
            text = dump_toml(doc)
        digest = hashlib.sha256(text.encode("utf-8", "surrogateescape")).hexdigest()[:16]
        path = cases_dir / f"{base}-{digest}.toml"
        path.write_bytes(text.encode("utf-8", "surrogateescape"))
        kind = "+".join(sorted(set(ops)))
        t0 = time.perf_counter()
        outcome: dict[str, Any] = {"path": path, "kind": kind, "base": base}
        try:
            scenario = load_scenario(path)
            stop = _run_stop(scenario)
            if stop is not None:
                scenario = with_overrides(scenario, stop_time=str(stop))
            system = load_system(scenario, resolve)
            system.cleanup()
            outcome.update(result="accepted", stop=stop)
        except WmrFmuError as exc:
            message = str(exc)
            assert message.strip() and "\n" not in message, (path, text, message)
            outcome.update(result="rejected", message=message)
        elapsed = time.perf_counter() - t0
        slowest[0] = max(slowest[0], elapsed)
        assert elapsed < 10.0, (path, elapsed)  # a check that takes this long would be a hang
        seen.setdefault(digest, outcome)

    one_case()
    accepted = [o for o in seen.values() if o["result"] == "accepted"]
    rejected = [o for o in seen.values() if o["result"] == "rejected"]
    assert generated[0] >= 1000 and len(seen) >= 900, (generated[0], len(seen))

    # level 2: the real command line, in two batch processes
    to_run = accepted[:MAX_RUNS]
    step = max(1, len(rejected) // REJECTED_VIA_CLI)
    cli_rejected = rejected[::step][:REJECTED_VIA_CLI]
    argvs = []
    for k, o in enumerate([*to_run, *cli_rejected]):
        argv = ["run", str(o["path"]), "--out", str(tmp_path / "runs" / f"case{k}"),
                "--no-progress", "--no-plots", "--step-timeout", "30"]
        if o.get("stop") is not None:
            argv += [f"--stop-time={o['stop']}"]  # "=": a value like -1e-3 is no option
        argvs.append((o, argv))
    batches = [argvs[0::2], argvs[1::2]]
    results: list[tuple[dict, list[str], dict]] = []

    def run_batch(k: int, batch: list[tuple[dict, list[str]]]) -> list[tuple[dict, list[str], dict]]:
        spec = tmp_path / f"batch{k}.json"
        spec.write_text(json.dumps([a for _, a in batch]), encoding="utf-8")
        proc = subprocess.run([sys.executable, str(Path(__file__).with_name("cli_batch.py")),
                               str(spec)], capture_output=True, text=True, timeout=400,
                              env=child_env(), check=False)
        lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
        assert proc.returncode == 0 and len(lines) == len(batch), (
            f"batch {k} ended with {proc.returncode} after {len(lines)} of {len(batch)} cases "
            f"(next: {batch[len(lines)][1] if len(lines) < len(batch) else None})\n"
            f"{proc.stderr[-3000:]}")
        return [(o, a, r) for (o, a), r in zip(batch, lines, strict=True)]

    with ThreadPoolExecutor(max_workers=2) as pool:
        for part in pool.map(run_batch, range(2), batches):
            results += part
    problems = []
    ran = failed_cleanly = 0
    for o, argv, r in results:
        errors = [line for line in r["stderr"].splitlines() if line.startswith("wmr-fmu run: error:")]
        where = f"{o['kind']} {o['path'].name}: rc={r['rc']} {r['stderr'][-500:]!r}"
        if r["traceback"] is not None:
            problems.append(f"traceback: {where}\n{r['traceback'][-1500:]}")
        elif r["rc"] == 0:
            if o["result"] != "accepted":
                problems.append(f"ran although the check rejected it: {where}")
            meta = json.loads((Path(argv[3]) / "meta.json").read_text(encoding="utf-8"))
            if meta["status"] != "ok" or not (Path(argv[3]) / "result.csv").is_file():
                problems.append(f"rc 0 without results: {where}")
            ran += 1
            tally("fuzzed scenarios through the CLI", "ran (exit 0)")
        elif r["rc"] == 2 and len(errors) == 1 and r["stderr"].strip() == errors[0]:
            if o["result"] == "accepted":
                failed_cleanly += 1
                tally("fuzzed scenarios through the CLI", "accepted, FMU refused (exit 2, one line)")
            else:
                tally("fuzzed scenarios through the CLI", "rejected (exit 2, one line)")
        else:
            problems.append(f"not a clean one-line error: {where}")
        if r["wall_s"] > 60:
            problems.append(f"slow ({r['wall_s']:.0f} s): {where}")
    for o in seen.values():
        tally("fuzzed scenario files (checked in-process)", o["result"])
    count("fuzzed scenario files", f"{generated[0]} generated, {len(seen)} distinct: "
          f"{len(rejected)} rejected with a one-line error, {len(accepted)} accepted; through the CLI "
          f"{len(to_run)} accepted ones ({ran} ran to the end, {failed_cleanly} stopped by an FMU "
          f"error in one line) and {len(cli_rejected)} rejected ones; slowest check "
          f"{slowest[0] * 1e3:.0f} ms")
    assert not problems, "\n".join(problems[:20])
    assert ran >= 5 and len(rejected) >= 500
