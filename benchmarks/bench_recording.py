"""Size and time of a 3D recording (.viser) and of a report, for 60 s of the paper circle.

Prints the .viser and .html sizes (the bound is 20 MB for 60 s at 25 Hz), the time to record, the
time to replay a session of the same length, and the time and sizes of `report` for two presets.
Usage: python benchmarks/bench_recording.py [--seconds S]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from app.gui.recording import FPS, record_rows
from handeye_core import session as ses
from handeye_core.presets import load_builtin


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds")
    args = parser.parse_args()
    preset = load_builtin("paper-simulation", {"scenario.duration_s": args.seconds})
    steps = round(args.seconds / preset.frame_dt_s)
    start = time.perf_counter()
    result = ses.replay(ses.Session(preset, (), steps))
    replay_s = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.viser"
        start = time.perf_counter()
        size = record_rows(result.rows, result.run, [(0, preset)], path)
        record_s = time.perf_counter() - start
        html = path.with_suffix(".html").stat().st_size
        print(f"{args.seconds:g} s of paper-simulation, {steps} steps, {FPS:g} Hz frames")
        print(f"replay (headless):    {replay_s:6.2f} s")
        print(f"3D recording:         {record_s:6.2f} s, .viser {size / 1e6:.2f} MB, "
              f".html {html / 1e6:.2f} MB (bound 20 MB)")
        from app.cli.main import main as cli

        out = Path(tmp) / "report"
        start = time.perf_counter()
        cli(["report", "paper-simulation", "ibvs-circle", "--out", str(out), "--duration",
             str(args.seconds)])
        report_s = time.perf_counter() - start
        svg = sum(p.stat().st_size for p in out.glob("*.svg"))
        png = sum(p.stat().st_size for p in out.glob("*.png"))
        print(f"report of 2 presets:  {report_s:6.2f} s, SVGs {svg / 1e3:.0f} kB, "
              f"PNGs {png / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
