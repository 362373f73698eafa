"""Record the golden traces the compiled kernel is held to (tests/test_golden.py).

They were recorded ONCE with the engines as they were before the kernel (commit 77ce987: the
scalar ``Simulation`` of sim.py for single runs, the numpy ``AdrcBatch`` of batch.py for batch
members) and are committed under tests/data/golden/. Re-running this script with the kernel in
place would only record the kernel against itself, so it refuses to overwrite existing files
unless ``--force`` is given (do that only for a new case, and say why in the commit).

Each case is a preset (a shipped one, shortened, or the paper default with a few overrides); the
file holds every trace column (handeye_core.trace.COLUMNS, float64, every step), the run's
status, event time and metrics as JSON. ``batch.npz`` holds the metrics the numpy batch engine
gave for a small group of ADRC point members (different gains, seeds, lag, speed limit).

    python devtools/make_goldens.py [--force]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from handeye_core import laws, presets
from handeye_core.sweep import with_values
from handeye_core.params import Preset
from handeye_core.trace import COLUMNS

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "golden"

#: Shipped presets are shortened to keep the files small (every step is stored).
SHORT_S = {"default": 0.8, "paper-experiment": 4.0, "square-arm": 3.0}


def cases() -> dict[str, Preset]:
    """Name -> preset of every golden case (shared with tests/test_golden.py)."""
    out: dict[str, Preset] = {}
    for name in presets.builtin_names():
        base = presets.load_builtin(name)
        if base.disturbance:  # disturbance events came after the engines the goldens record:
            continue  # tests/test_events.py checks them against their own definitions
        if laws.MODULES[base.controller.kind].FACTS.law_id < 0:  # so did the laws after the
            continue  # built-in four (their ids -1): each checked against its own reference
        dur = SHORT_S.get(name, SHORT_S["default"])
        out[f"preset-{name}"] = with_values(base, {"scenario.duration_s": dur})
    base = Preset()
    short = {"scenario.duration_s": 0.8}
    variants = {
        "delay3": {"camera.delay_frames": 3},
        "lag0.2": {"robot.lag_tau_s": 0.2},
        "speedlimit": {"robot.speed_limit_mm_s": 150.0, "robot.lag_tau_s": 0.05},
        "frame0.1-substeps": {"camera.frame_period_s": 0.1, "controller.substeps": 50,
                              "scenario.duration_s": 6.0},
        "arm-circle": {"robot.kinematics": "arm"},
        "ibvs-ff": {"controller.kind": "ibvs", "controller.ibvs.feedforward": True},
        "broyden-rls": {"controller.kind": "broyden", "controller.broyden.forgetting": 0.95,
                        "controller.broyden.min_step_mm": 1.0},
        "ladrc-ff-substeps": {"controller.kind": "ladrc", "controller.ladrc.feedforward": True,
                              "controller.substeps": 3},
        "diverging": {"controller.x.k0": 2000.0, "controller.y.k0": 2000.0,
                      "controller.x.j_hat": -0.9, "sim.diverge_px": 1000.0},
        "steps-reached-ladrc": {"scenario.kind": "steps", "scenario.duration_s": 5.0,
                                "noise.sigma_px": 0.5, "controller.kind": "ladrc"},
        "steps-reached-ibvs": {"scenario.kind": "steps", "scenario.duration_s": 5.0,
                               "noise.sigma_px": 0.5, "controller.kind": "ibvs"},
        "adrc-steps-clip": {"scenario.kind": "steps", "noise.clip_px": 1.0,
                            "scenario.duration_s": 1.2},
        "figure8-seed7": {"scenario.kind": "figure8", "noise.seed": 7},
    }
    for name, over in variants.items():
        out[name] = with_values(base, {**short, **over})
    return out


def batch_members() -> list[Preset]:
    """A small group of ADRC point members the numpy batch engine ran together."""
    base = with_values(Preset(), {"scenario.duration_s": 12.0})
    overs = [{}, {"controller.x.k0": 90.0}, {"noise.seed": 3}, {"robot.lag_tau_s": 0.1},
             {"robot.speed_limit_mm_s": 120.0}, {"controller.y.b2": 40.0, "noise.sigma_px": 0.5},
             {"controller.x.k0": 2000.0, "controller.x.j_hat": -0.9}]
    return [with_values(base, o) for o in overs]


#: A live session: (frames to step, overrides applied with set_params before them).
LIVE_CHANGES: list[tuple[int, dict]] = [
    (300, {}),
    (300, {"controller.x.k0": 90.0, "camera.delay_frames": 2, "robot.lag_tau_s": 0.05,
           "noise.sigma_px": 1.0}),
    (200, {"controller.x.k0": 90.0, "camera.delay_frames": 2, "robot.lag_tau_s": 0.05,
           "noise.sigma_px": 1.0, "controller.kind": "ladrc"}),
    (200, {"controller.kind": "adrc", "sim.dt_s": 0.002}),
]


def live_base() -> Preset:
    """The preset the live-change golden starts from."""
    return with_values(Preset(), {"scenario.duration_s": 10.0})


def play_live_changes():
    """The live-change session: LIVE_CHANGES applied with set_params between frames, stepped;
    returns the Simulation (of whichever engine sim.py holds when this is called)."""
    from handeye_core.sim import Simulation

    sim = Simulation(live_base())
    for frames, over in LIVE_CHANGES:
        if over:
            sim.set_params(with_values(live_base(), over))
        for _ in range(frames):
            sim.step()
    return sim


def main() -> int:
    from handeye_core.batch import run_batch
    from handeye_core.sim import Simulation

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="overwrite existing golden files")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    for name, preset in cases().items():
        path = OUT / f"{name}.npz"
        if path.exists() and not args.force:
            print(f"keep {path.name}")
            continue
        sim = Simulation(preset)
        res = sim.run()
        meta = {"status": sim.status, "event_t": sim.event_t, "reason": sim.reason,
                "metrics": res.metrics.to_dict(), "preset": preset.model_dump(mode="json")}
        np.savez_compressed(path, data=res.trace.data, columns=np.array(COLUMNS),
                            meta=np.array(json.dumps(meta)))
        print(f"{path.name}: {len(res.trace)} rows, {sim.status}")
    path = OUT / "live-change.npz"
    if not path.exists() or args.force:
        sim = play_live_changes()
        meta = {"status": sim.status, "changes": LIVE_CHANGES}
        np.savez_compressed(path, data=sim.trace().data, columns=np.array(COLUMNS),
                            meta=np.array(json.dumps(meta)))
        print(f"{path.name}: {len(sim.trace())} rows, {sim.status}")
    path = OUT / "batch.npz"
    if not path.exists() or args.force:
        members = batch_members()
        res = run_batch(members)
        meta = {"metrics": [m.to_dict() for m in res.metrics],
                "presets": [p.model_dump(mode="json") for p in members]}
        np.savez_compressed(path, meta=np.array(json.dumps(meta)))
        print(f"{path.name}: {len(members)} members ({res.vectorised} vectorised)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
