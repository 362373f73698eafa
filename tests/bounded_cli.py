"""Run many `handeye-dashboard` commands in one process under a memory bound (a test helper).

Reads a JSON list of argv lists on stdin; runs each through ``app.cli.main.main`` with a
deadline (SIGALRM) and writes one JSON line per command: its exit code, stderr, stdout, seconds
and the process's peak RSS so far (MB). The caller sets RLIMIT_AS on this process, so every
command runs under that address-space bound; one process keeps the suite fast (the imports and
the kernel's compilation are paid once).
"""

from __future__ import annotations

import contextlib
import io
import json
import resource
import signal
import sys
import time


class Deadline(BaseException):
    """The command ran past its deadline (a BaseException: no command's handler swallows it)."""


def _alarm(_signum, _frame) -> None:  # noqa: ANN001
    raise Deadline


def main() -> None:
    from app.cli.main import main as cli

    deadline_s = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    signal.signal(signal.SIGALRM, _alarm)
    for argv in json.load(sys.stdin):
        err, out = io.StringIO(), io.StringIO()
        start = time.monotonic()
        signal.alarm(deadline_s)
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                rc = cli(argv)
        except Deadline:
            rc = "deadline"
        except MemoryError:
            rc = "MemoryError"
        except BaseException as exc:  # noqa: BLE001  # reported to the test, which fails on it
            rc = f"{type(exc).__name__}: {exc}"[:300]
        finally:
            signal.alarm(0)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(json.dumps({"argv": argv, "rc": rc, "err": err.getvalue()[-4000:],
                          "out": out.getvalue()[-2000:], "s": time.monotonic() - start,
                          "peak_mb": peak}), flush=True)


if __name__ == "__main__":
    main()
