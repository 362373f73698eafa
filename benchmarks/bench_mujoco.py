"""The dynamic UR5 in MuJoCo against the kinematic arm, and MuJoCo's rendered camera.

One run on one core (a 20 ms camera, the paper's circle, --duration s of simulated time):

- the kinematic arm (robot.kinematics = "arm": the compiled kernel, sim.dt_s = 1 ms);
- the dynamic arm (robot.kinematics = "mujoco") at MuJoCo time steps of 1 and 2 ms, as times
  real time, and the split of a MuJoCo step into the compiled servo targets and mj_step;
- MuJoCo's offscreen rendering at the camera's resolution (frames per second) and a whole
  rendered-camera run (camera.measure = "mujoco"), when a renderer works (MUJOCO_GL names
  which: osmesa is software, egl a GPU).

Best of --repeat; the load average is printed first (figures under load are pessimistic).

Usage: MUJOCO_GL=osmesa python benchmarks/bench_mujoco.py [--duration 10] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time

from handeye_core.mujoco_plant import renderer_problem
from handeye_core.params import Preset
from handeye_core.sim import Simulation


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def preset(duration: float, **over) -> Preset:
    d = {"camera": {"frame_period_s": 0.02}, "scenario": {"duration_s": duration},
         "robot": {"kinematics": "arm"}, "mujoco": {}}
    for key, value in over.items():
        table, name = key.split("__")
        d[table][name] = value
    return Preset.model_validate(d)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; "
          f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '(unset)')}")
    T = args.duration
    runs = [("kinematic arm (kernel, dt 1 ms)", preset(T))]
    for h in (0.001, 0.002):
        runs.append((f"MuJoCo arm, timestep {h * 1e3:g} ms",
                     preset(T, robot__kinematics="mujoco", mujoco__timestep_s=h)))
    for name, p in runs:
        Simulation(p, record=False).run()  # compile / load the caches
        wall = best(lambda: Simulation(p, record=False).run(), args.repeat)
        print(f"{name:34s} {wall * 1e3:8.1f} ms for {T:g} s: {T / wall:7.0f}x real time")
    # the split of one MuJoCo step
    p = runs[-1][1]
    sim = Simulation(p, record=False)
    sim.advance(1)
    plant = sim._m.loops[0].plant
    import mujoco

    from handeye_core.mujoco_plant import servo_targets

    pf, pi = sim._m.pf[0], sim._m.pi[0]
    fr, jv, hand, W, qn = plant._scratch
    n = 20000
    d = plant.data
    t_servo = best(lambda: [servo_targets(pf, pi, d.qpos, plant.v, 0.0, plant.h, plant.lag, 0,
                                          fr, jv, hand, W, qn, plant.ring, 0, d.ctrl)
                            for _ in range(n)], args.repeat) / n
    t_step = best(lambda: [mujoco.mj_step(plant.model, d) for _ in range(n)], args.repeat) / n
    print(f"one MuJoCo step: servo targets {t_servo * 1e6:.2f} us + mj_step {t_step * 1e6:.2f} us")
    problem = renderer_problem()
    if problem is not None:
        print(problem)
        return
    from handeye_core.mujoco_plant import MujocoCamera

    cam = MujocoCamera(plant, p)
    try:
        cam.render()
        k = 30
        t_frame = best(lambda: [cam.render() for _ in range(k)], args.repeat) / k
        w, h = cam.size
        print(f"render {w} x {h}: {t_frame * 1e3:.1f} ms a frame, {1.0 / t_frame:.1f} fps")
    finally:
        cam.close()
    rp = preset(min(T, 2.0), robot__kinematics="mujoco", camera__measure="mujoco")
    wall = best(lambda: Simulation(rp, record=False).run(), 1)
    frames = round(rp.scenario.duration_s / rp.frame_dt_s)
    print(f"rendered-camera run: {frames / wall:.1f} frames/s, "
          f"{rp.scenario.duration_s / wall:.2f}x real time")


if __name__ == "__main__":
    main()
