"""Image mode's camera frame, compiled (kernel + raster.py), against projection mode, the C
reference loop (benchmarks/ref_circle.c) and OpenCV's Python frame loop (frame_loop.py).

Per camera frame of paper-simulation (1 ms frames, point hand, ADRC), as the marginal cost of a
longer run (the time of a --long s run minus a --short s one, over the frames between, best of
--repeat), so start-up and compilation are not counted:

- projection mode (the kernel), image mode compiled (sharp; blur 1 px; sensor noise 4 DN; both),
  OpenCV's frame loop (sharp), and the C loop's step, with each one's ratio to the C step;
- image mode compiled as the marker's image grows: 10, 40 and 100 px across (marker.size_mm at
  the start depth), sharp, blurred and noisy, beside what the core's job-size rule
  (handeye_core.limits.image_frame_steps) charges for it, in kernel steps and in microseconds.

The load average is printed first: the machine is shared, figures under load are pessimistic.

Usage: python benchmarks/bench_image_mode.py [--short 1] [--long 4] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench_kernel import c_reference_us  # noqa: E402

from handeye_core.frame_loop import FrameLoop  # noqa: E402
from handeye_core.limits import KERNEL_STEP_US, image_frame_steps  # noqa: E402
from handeye_core.presets import load_builtin  # noqa: E402
from handeye_core.sim import Simulation  # noqa: E402

BLUR = {"marker.blur_px": 1.0}
NOISE = {"marker.sensor_noise_dn": 4.0}


def _run(preset, reference: bool) -> float:
    sim = Simulation(preset, record=False)
    if reference:
        sim._m.loops[0] = FrameLoop(preset)
    t = time.perf_counter()
    sim.run()
    return time.perf_counter() - t


def per_frame_us(over: dict, short: float, long: float, repeat: int,
                 reference: bool = False) -> float:
    """Marginal wall time per camera frame of paper-simulation with these overrides, us."""
    times = {}
    for d in (short, long):
        p = load_builtin("paper-simulation", {**over, "scenario.duration_s": d})
        _run(p, reference)  # warm: compiled kernel loaded, caches filled
        times[d] = min(_run(p, reference) for _ in range(repeat))
    frames = (long - short) / load_builtin("paper-simulation").frame_dt_s
    return 1e6 * (times[long] - times[short]) / frames


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--short", type=float, default=1.0)
    ap.add_argument("--long", type=float, default=4.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    c = c_reference_us()
    print(f"C reference loop step: {c:.3f} us" if c else "C reference loop: no C compiler")
    image = {"camera.measure": "image"}
    rows = [("projection (kernel)", {}, False), ("image, compiled, sharp", image, False),
            ("image, compiled, blur 1 px", {**image, **BLUR}, False),
            ("image, compiled, noise 4 DN", {**image, **NOISE}, False),
            ("image, compiled, blur + noise", {**image, **BLUR, **NOISE}, False),
            ("image, OpenCV frame loop, sharp", image, True)]
    print(f"\npaper-simulation, 40 mm marker (about 22 px across), per camera frame:")
    print(f"{'mode':34s} {'us/frame':>10s} {'x C step':>9s}")
    for name, over, ref in rows:
        us = per_frame_us(over, a.short, a.long if not ref else a.short + 1.0, a.repeat, ref)
        ratio = f"{us / c:9.0f}" if c else f"{'-':>9s}"
        print(f"{name:34s} {us:10.2f} {ratio}")
    base = load_builtin("paper-simulation")
    fx, depth = base.camera.fx, base.robot.start_depth_mm
    print("\nimage mode compiled by the marker's image size (us per frame; the job-size rule's "
          "charge in kernel steps, and in us at its KERNEL_STEP_US):")
    print(f"{'marker':>8s} {'case':>14s} {'us/frame':>10s} {'x C step':>9s} {'rule steps':>11s} "
          f"{'rule us':>8s}")
    for px in (10, 40, 100):
        size = px * depth / fx
        for case, over in (("sharp", {}), ("blur 1 px", BLUR), ("noise 4 DN", NOISE),
                           ("blur + noise", {**BLUR, **NOISE})):
            over = {**image, "marker.size_mm": size, **over}
            us = per_frame_us(over, a.short, a.long, a.repeat)
            rule = image_frame_steps(load_builtin("paper-simulation", over))
            ratio = f"{us / c:9.0f}" if c else f"{'-':>9s}"
            print(f"{px:6d}px {case:>14s} {us:10.2f} {ratio} {rule:11d} "
                  f"{rule * KERNEL_STEP_US:8.1f}")
    proj = per_frame_us({}, a.short, a.long, a.repeat)
    print(f"\nthe rule's KERNEL_STEP_US is {KERNEL_STEP_US} us; this run's projection frame "
          f"{proj:.3f} us (scale the rule's us by {proj / KERNEL_STEP_US:.2f} to compare)")


if __name__ == "__main__":
    main()
