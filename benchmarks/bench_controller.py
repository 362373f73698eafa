"""The step API and the exported C controller: the cost of one camera frame's step.

Prints, after the load average (figures measured under load are pessimistic), for each preset:
- handeye_core.Controller.step in a Python loop, µs per call (input checks, the compiled law);
- the exported C controller (export --lang c, cc -O2), ns per handeye_controller_step, timed in
  C over the run's own measurements (a C compiler on PATH is needed; else it says so);
- whether both gave the run's commands exactly.

Usage: python benchmarks/bench_controller.py [PRESET ...] (default: paper-simulation,
ladrc-circle, square-arm)
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from handeye_core import presets
from handeye_core.controller import Controller
from handeye_core.export import SOURCE, export
from handeye_core.sim import Simulation
from handeye_core.trace import INDEX

TIMED = r"""
#include <time.h>
#include "handeye_controller.h"

/* steps every row `repeat` times; returns the ns per step, writes the last pass's commands */
double timed(long n, const double *in, double *u, int repeat)
{
    handeye_controller c;
    struct timespec t0, t1;
    long k;
    int r;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (r = 0; r < repeat; r++) {
        handeye_controller_reset(&c, in[0], in[1]);
        for (k = 0; k < n; k++) {
            handeye_controller_step(&c, in[4 * k], in[4 * k + 1], in[4 * k + 2], in[4 * k + 3],
                                    &u[2 * k], &u[2 * k + 1]);
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    return ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / ((double)n * repeat);
}
"""


def _c_step_ns(preset, given: np.ndarray, folder: Path) -> tuple[float, np.ndarray]:
    for name, text in export(preset, "c").items():
        (folder / name).write_text(text)
    (folder / "timed.c").write_text(TIMED)
    lib = folder / "bench.so"
    subprocess.run(["cc", "-std=c99", "-D_POSIX_C_SOURCE=199309L", "-O2", "-ffp-contract=off",
                    "-fPIC", "-shared", "-o", str(lib), str(folder / SOURCE),
                    str(folder / "timed.c"), "-lm"], check=True)
    dll = ctypes.CDLL(str(lib))
    dll.timed.restype = ctypes.c_double
    dll.timed.argtypes = [ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    u = np.zeros((len(given), 2))
    ns = min(dll.timed(len(given), given.ctypes.data, u.ctypes.data, 5) for _ in range(3))
    return ns, u


def main(names: list[str]) -> None:
    print(f"load average {os.getloadavg()[0]:.1f} (figures under load are pessimistic)")
    cc = shutil.which("cc")
    for name in names:
        preset = presets.load_builtin(name)
        rows = Simulation(preset).run().trace.data
        given = np.ascontiguousarray(rows[:, [INDEX[k] for k in ("pm_x", "pm_y", "p_ref_x",
                                                                 "p_ref_y")]])
        commanded = rows[:, [INDEX["u_x"], INDEX["u_y"]]]
        ctl = Controller(preset, name)
        pairs = given.tolist()
        best, u = float("inf"), None
        for _ in range(3):
            ctl.reset(pairs[0][:2])
            t0 = time.perf_counter()
            u = [ctl.step((a, b), (c, d)) for a, b, c, d in pairs]
            best = min(best, (time.perf_counter() - t0) / len(pairs))
        same = np.array_equal(np.array(u), commanded)
        line = (f"{name:<26} {len(rows):>6} frames, {preset.controller.substeps:>3} substeps: "
                f"Controller.step {best * 1e6:6.2f} us ({'exact' if same else 'DIFFERS'})")
        if cc is not None:
            with tempfile.TemporaryDirectory() as tmp:
                ns, uc = _c_step_ns(preset, given, Path(tmp))
            exact = np.array_equal(uc, commanded)
            line += f"; C step {ns:7.1f} ns ({'exact' if exact else 'DIFFERS'})"
        else:
            line += "; C step: no cc on PATH"
        print(line)


if __name__ == "__main__":
    main(sys.argv[1:] or ["paper-simulation", "ladrc-circle", "square-arm"])
