"""The detection error of image mode, pm - p, against the Gaussian noise the presets assume.

For each distinct camera of the shipped presets (presets with equal [camera] and [marker] are one
row group), the marker is put at random sub-pixel positions at several depths (mm along the
optical axis) and off-axis viewing angles (deg between the line of sight and the optical axis),
rendered and detected (handeye_core.imaging), without the preset's Gaussian noise. Prints, per
(depth, angle) cell, the marker's size in the image, the bias (mean of pm - p, x / y) and the
standard deviation σ (x / y) in px, beside the preset's noise.sigma_px, and the mean radial
error (along the direction from the image centre: perspective moves the centroid of a disc seen
off axis outwards, which the σ over random azimuths mostly is). Twice: the ideal camera
(the [marker] defaults: sharp, noiseless) and a realistic one (defocus blur 1 px, sensor noise
4 DN). The load average is printed first (it does not change these figures, only the time).

Usage: python benchmarks/bench_detection_error.py [--samples 200]
"""

from __future__ import annotations

import argparse
import math
import os

import numpy as np

from handeye_core.camera import Camera
from handeye_core.imaging import Renderer, measure
from handeye_core.presets import builtin_names, load_builtin

DEPTH_FACTORS = (0.5, 1.0, 2.0)  # x the preset's start depth
ANGLES_DEG = (0.0, 8.0, 15.0)


def cell(cam: Camera, renderer: Renderer, depth: float, angle: float, n: int,
         rng: np.random.Generator) -> tuple[float, np.ndarray, np.ndarray, int]:
    errs, radial = [], []
    lost = 0
    for _ in range(n):
        az = rng.uniform(0.0, 2.0 * math.pi)
        a = math.radians(angle + rng.uniform(-0.5, 0.5))
        x, y = math.tan(a) * math.cos(az), math.tan(a) * math.sin(az)
        w = cam.back_project((cam.fx * x, cam.fy * y), depth)
        det, _ = measure(renderer, w)
        if not det.found:
            lost += 1
            continue
        p = cam.project(w)
        errs.append(np.array([det.x_px, det.y_px]) - p)
        if np.hypot(*p) > 1.0:
            radial.append(errs[-1] @ (p / np.hypot(*p)))
    e = np.array(errs) if errs else np.full((1, 2), np.nan)
    across = cam.fx * renderer.marker.size_mm / depth
    return across, e.mean(axis=0), e.std(axis=0), lost, float(np.mean(radial)) if radial else 0.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=200)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    groups: dict[str, list[str]] = {}
    presets = {}
    for name in builtin_names():
        p = load_builtin(name)
        key = (p.camera.model_dump_json(exclude={"measure", "max_lost_frames", "frame_period_s",
                                                 "delay_frames"})
               + p.marker.model_dump_json() + str(p.robot.start_depth_mm))
        groups.setdefault(key, []).append(name)
        presets[key] = p
    for key, names in groups.items():
        p = presets[key]
        cam = Camera.from_params(p.camera)
        print(f"\n{', '.join(names)}: {cam.width}x{cam.height} px, fx {cam.fx:.0f} px, marker "
              f"{p.marker.size_mm:g} mm; Gaussian noise sigma {p.noise.sigma_px:.2f} px "
              f"(clip {p.noise.clip_px:g})")
        for label, marker in (("ideal", p.marker),
                              ("blur 1 px + noise 4 DN",
                               p.marker.model_copy(update={"blur_px": 1.0,
                                                           "sensor_noise_dn": 4.0}))):
            r = Renderer(cam, marker, seed=1)
            rng = np.random.default_rng(7)
            print(f"  {label}:")
            print(f"  {'depth mm':>9s} {'angle':>6s} {'size px':>8s} {'bias x / y px':>18s} "
                  f"{'sigma x / y px':>18s} {'sigma/Gauss':>12s} {'radial px':>10s} {'lost':>5s}")
            for f in DEPTH_FACTORS:
                depth = f * p.robot.start_depth_mm
                for angle in ANGLES_DEG:
                    size, bias, sd, lost, rad = cell(cam, r, depth, angle, args.samples, rng)
                    ratio = max(sd) / p.noise.sigma_px if p.noise.sigma_px > 0 else math.nan
                    print(f"  {depth:9.0f} {angle:6.1f} {size:8.1f} {bias[0]:+8.4f} / "
                          f"{bias[1]:+7.4f} {sd[0]:8.4f} / {sd[1]:7.4f} {ratio:12.4f} "
                          f"{rad:+10.4f} {lost:5d}")


if __name__ == "__main__":
    main()
