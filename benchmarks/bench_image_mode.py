"""Image mode against the compiled projection: how much slower a run is when every camera frame
is rendered and detected (handeye_core.frame_loop + imaging) instead of projected in the kernel.

For each shipped preset (short runs of --duration s), prints the wall time per camera frame in
projection mode (the kernel) and in image mode, their ratio, and the split of an image frame
into render, detect and the rest of the loop (the compiled law, target, noise, hand). Also the
image frame with defocus blur and sensor noise on. Best of --repeat. The load average is printed
first: figures measured under load are pessimistic.

Usage: python benchmarks/bench_image_mode.py [--duration 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from handeye_core.camera import Camera
from handeye_core.imaging import Renderer, detect
from handeye_core.presets import builtin_names, load_builtin
from handeye_core.sim import Simulation


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def per_frame(preset, repeat: int) -> float:
    frames = Simulation(preset, record=False).run().metrics.steps  # also warms the caches
    return best(lambda: Simulation(preset, record=False).run(), repeat) / max(frames, 1)


def parts(preset, repeat: int, n: int = 300) -> tuple[float, float]:
    cam = Camera.from_params(preset.camera)
    r = Renderer(cam, preset.marker)
    w = cam.back_project((20.0, -15.0), 1500.0)
    render = best(lambda: [r.render(w) for _ in range(n)], repeat) / n
    img = r.render(w)[0]
    det = best(lambda: [detect(img, preset.marker) for _ in range(n)], repeat) / n
    return render, det


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'preset':28s} {'frames':>7s} {'kernel us/frame':>16s} {'image us/frame':>15s} "
          f"{'ratio':>7s} {'render us':>10s} {'detect us':>10s}")
    for name in builtin_names():
        base = load_builtin(name, {"scenario.duration_s": args.duration})
        image = load_builtin(name, {"scenario.duration_s": args.duration,
                                    "camera.measure": "image"})
        k = per_frame(base, args.repeat)
        i = per_frame(image, args.repeat)
        render, det = parts(image, args.repeat)
        frames = round(args.duration / base.frame_dt_s)
        print(f"{name:28s} {frames:7d} {1e6 * k:16.3f} {1e6 * i:15.1f} {i / k:7.0f} "
              f"{1e6 * render:10.1f} {1e6 * det:10.1f}")
    noisy = load_builtin("paper-simulation", {"marker.blur_px": 1.0, "marker.sensor_noise_dn": 4.0})
    render, det = parts(noisy, args.repeat)
    print(f"paper-simulation with blur 1 px and sensor noise 4 DN: render {1e6 * render:.0f} us, "
          f"detect {1e6 * det:.0f} us per frame")


if __name__ == "__main__":
    main()
