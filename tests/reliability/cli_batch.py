"""Run many ``wmr-fmu`` command lines in one process (used by the scenario fuzzer).

``python cli_batch.py CASES.json`` reads ``[[argv...], ...]`` and calls :func:`wmr_fmu.cli.main`
for each, exactly as the ``wmr-fmu`` entry point does, capturing what it prints on stderr and any
exception that escapes it (which a user would see as a traceback). One JSON line per case on
stdout: ``{"case": i, "rc": ..., "stderr": ..., "traceback": ... or null, "wall_s": ...}``. A
``START i`` line on stderr before each case says which case a crash or hang belongs to.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import sys
import time
import traceback
from pathlib import Path


def main() -> int:
    cases = json.loads(Path(sys.argv[1]).read_text(encoding="utf-8"))
    # FMU log lines go to the real stderr; the CLI's own error line is captured per case
    logging.basicConfig(level=logging.WARNING, stream=sys.__stderr__,
                        format="%(levelname)s %(name)s: %(message)s")
    from wmr_fmu.cli import main as cli_main

    for i, argv in enumerate(cases):
        print(f"START {i}", file=sys.__stderr__, flush=True)
        err, out = io.StringIO(), io.StringIO()
        tb = None
        rc = None
        t0 = time.perf_counter()
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                rc = cli_main(argv)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 1
        except BaseException:
            tb = traceback.format_exc()
        record = {"case": i, "rc": rc, "stderr": err.getvalue(), "stdout": out.getvalue(),
                  "traceback": tb, "wall_s": time.perf_counter() - t0}
        print(json.dumps(record), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
