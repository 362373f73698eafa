"""The compiled kernel against the golden traces of the engines it replaced.

The goldens (tests/data/golden, made by devtools/make_goldens.py with the scalar sim.py and the
numpy batch as they were before the kernel) are an independent record: every trace column must
agree to 1e-9, relative to the column's scale (its largest magnitude in the golden; a column of
zeros is compared exactly), with the same length, status and event time.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from handeye_core import laws
from handeye_core.batch import run_batch
from handeye_core.params import Preset, RigParams
from handeye_core.sim import Simulation
from handeye_core.sweep import with_values
from handeye_core.trace import COLUMNS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "golden"
sys.path.insert(0, str(ROOT))
from devtools.make_goldens import batch_members, cases, play_live_changes  # noqa: E402

RTOL = 1e-9
CASES = cases()


def assert_trace_close(got: np.ndarray, want: np.ndarray) -> None:
    assert got.shape == want.shape, f"{got.shape} rows x columns, golden {want.shape}"
    scale = np.max(np.abs(want), axis=0)
    for k, name in enumerate(COLUMNS):
        err = np.max(np.abs(got[:, k] - want[:, k])) if len(want) else 0.0
        assert err <= RTOL * scale[k], f"column {name}: max |diff| {err:.3g} > 1e-9 x {scale[k]:.3g}"


def load(name: str) -> tuple[np.ndarray, dict]:
    with np.load(DATA / f"{name}.npz") as f:
        assert tuple(f["columns"]) == COLUMNS
        return f["data"], json.loads(str(f["meta"]))


def paper_loop(p: Preset) -> Preset:
    """The preset without the anti-windup (controller.feed_applied, added after the recording):
    the loop the goldens recorded, where a speed limit cuts the hand's speed unknown to the law."""
    return p.model_copy(update={"controller": p.controller.model_copy(
        update={"feed_applied": False})})


def limited(p: Preset) -> bool:
    return p.robot.speed_limit_mm_s > 0.0


def test_every_recorded_trace_is_a_case() -> None:
    """A case dropped from cases() (a rule that skips a law) would pass by not running: every
    recorded single-run trace must be one (batch and live-change are the other two tests')."""
    recorded = {p.stem for p in DATA.glob("*.npz")} - {"batch", "live-change"}
    assert recorded == set(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("feed", [False, True], ids=["paper-loop", "anti-windup"])
def test_single_run_reproduces_its_golden_trace(name, feed):
    """Every golden without the anti-windup; with it (the default) every golden whose run has
    no speed limit, where the anti-windup has nothing to act on and must change no bit."""
    want, meta = load(name)
    if feed and limited(CASES[name]):
        pytest.skip("a speed limit acts in this run: the anti-windup changes it "
                    "(tests/test_command.py measures how)")
    # The [rig] table (rig mode's safety box and limits) is not read by the simulation, and
    # was added after the recording: the golden is of this preset with any [rig] it has.
    assert Preset.model_validate(meta["preset"]) == CASES[name].model_copy(
        update={"rig": RigParams()})
    sim = Simulation(CASES[name] if feed else paper_loop(CASES[name]))
    res = sim.run()
    assert_trace_close(res.trace.data, want)
    assert sim.status == meta["status"]
    assert sim.reason == meta["reason"]
    if meta["event_t"] is None:
        assert sim.event_t is None
    else:
        assert sim.event_t == pytest.approx(meta["event_t"], rel=1e-12)


def test_live_changes_reproduce_the_golden_session():
    """set_params between frames: the same changes at the same frames give the same trace."""
    want, meta = load("live-change")
    sim = play_live_changes()  # the same driver that recorded it, now on the kernel
    assert_trace_close(sim.trace().data, want)
    assert sim.status == meta["status"]


def test_batch_reproduces_the_golden_batch_metrics():
    with np.load(DATA / "batch.npz") as f:
        meta = json.loads(str(f["meta"]))
    members = batch_members()
    def dumped(p):
        d = p.model_dump(mode="json")
        # added after the recording; unset, it changes nothing the kernel does
        if d["controller"]["ibvs"].get("calibration") is None:
            d["controller"]["ibvs"].pop("calibration", None)
        # added after the recording: image mode, its marker and the rig's safety;
        # at their defaults (camera.measure = "projection") they change nothing the kernel does
        if d["camera"]["measure"] == "projection":
            for key in ("measure", "max_lost_frames"):
                d["camera"].pop(key)
            d.pop("marker")
        d["camera"].pop("max_image_mpx")  # added after the recording: a bound, read by no run
        d.pop("rig")
        d["controller"].pop("feed_applied")  # added after the recording: run as paper_loop
        d["expect"].pop("max_command_peak_mm_s")  # added after the recording, unset
        assert d.pop("disturbance") == []  # added after the recording (no events: no change)
        d["metrics"].pop("band_px")  # added after the recording, read only by events
        d.pop("mujoco")  # added after the recording, read only by robot.kinematics = "mujoco"
        for kind, law in laws.MODULES.items():  # the tables of the laws after the built-in four
            if law.FACTS.law_id < 0:  # (their ids -1): added after the recording, read only by
                d["controller"].pop(kind)  # their own kind
        # added after the recording: the LADRC's observer, at the recorded Euler one, and the
        # sine target, which only scenario.kind = "sine" reads
        if d["controller"]["ladrc"]["discretisation"] == "euler":
            d["controller"]["ladrc"].pop("discretisation")
        if d["scenario"]["kind"] != "sine":
            d["scenario"].pop("sine")
        return d

    assert [dumped(p) for p in members] == meta["presets"]
    got = run_batch([paper_loop(p) for p in members]).metrics
    for g, w, p in zip(got, meta["metrics"], members):
        g = g.to_dict()
        assert g["status"] == w["status"] and g["steps"] == w["steps"]
        # duration_s was the t of the last row when the goldens were recorded; it is now the
        # time covered (the clock when the run stopped): one frame more for a finished run, the
        # event time for a reached or diverged one (metrics.compute_metrics).
        covered = {"reached": w["reach_s"], "diverged": w["diverged_at_s"]}.get(
            w["status"], w["duration_s"] + p.frame_dt_s)
        assert g["duration_s"] == pytest.approx(covered, rel=1e-9, abs=1e-12)
        for key, value in w.items():
            if key == "duration_s":
                continue
            if isinstance(value, float):
                assert g[key] == pytest.approx(value, rel=1e-9), key
            elif isinstance(value, list) and value and isinstance(value[0], float):
                assert g[key] == pytest.approx(value, rel=1e-9), key
