"""The runner's response analysis: recorded changes, the full-run history, pin / re-run, "since".

Every expectation comes from an independent run: a plain :class:`Simulation` stepped by hand with
``set_params`` at the recorded frame, or the batch metrics of :mod:`handeye_core.metrics`.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.runtime.runner import HISTORY_ROWS, AppliedChange, DecimatedHistory, Runner, preset_changes
from handeye_core.metrics import compute_metrics
from handeye_core.params import Preset
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.trace import Trace


@pytest.fixture
def preset() -> Preset:
    return load_builtin("paper-simulation", {"scenario.duration_s": 4.0})


def with_k0(p: Preset, value: float) -> Preset:
    x = p.controller.x.model_copy(update={"k0": value})
    return p.model_copy(update={"controller": p.controller.model_copy(update={"x": x})})


def run_for(r: Runner, seconds: float) -> None:
    r.play()
    for _ in range(int(round(seconds / 0.25))):
        r.tick(0.25)


def common(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of two histories at the times both kept."""
    _, i, j = np.intersect1d(a[:, 0], b[:, 0], return_indices=True)
    return a[i], b[j]


def test_a_live_change_is_recorded_and_replaying_it_reproduces_the_run(preset: Preset) -> None:
    r = Runner(preset)
    run_for(r, 1.0)
    r.publish(with_k0(preset, 150.0))
    run_for(r, 1.0)
    view = r.view()
    (change,) = view.changes
    assert isinstance(change, AppliedChange)
    assert (change.key, change.old, change.new) == ("controller.x.k0", 60.0, 150.0)
    assert change.t_s == pytest.approx(1.0)
    # Independent replay: the start preset, set_params right before the recorded frame.
    sim = Simulation(preset)
    while sim.frame < view.frame:
        if sim.frame == change.frame:
            sim.set_params(with_k0(preset, 150.0))
        sim.step()
    trace = sim.trace()
    hist = view.history
    idx = np.searchsorted(trace["t"], hist[:, 0])
    assert np.array_equal(np.asarray(trace.data)[idx], hist)


def test_preset_changes_name_every_differing_leaf(preset: Preset) -> None:
    new = with_k0(preset, 99.0).model_copy(update={"noise": preset.noise.model_copy(
        update={"sigma_px": 2.5})})
    assert sorted(preset_changes(preset, new)) == sorted([
        ("controller.x.k0", 60.0, 99.0), ("noise.sigma_px", preset.noise.sigma_px, 2.5)])
    assert preset_changes(preset, preset) == []


def test_pin_then_restart_reruns_the_pinned_run_exactly(preset: Preset) -> None:
    r = Runner(preset)
    run_for(r, 1.0)
    r.publish(with_k0(preset, 150.0))  # the pinned run has a change in it
    run_for(r, 1.0)
    r.pin()
    r.tick(0.0)
    pinned = r.view().reference
    assert pinned is not None and not pinned.rerun
    assert pinned.t_pinned == pytest.approx(2.0, abs=0.01)
    earlier = pinned.history
    r.publish(with_k0(preset, 20.0))
    r.apply_and_restart()
    run_for(r, 3.0)
    view = r.view()
    ref = view.reference
    assert ref.rerun and view.t == pytest.approx(3.0, abs=0.01)
    a, b = common(ref.history, earlier)
    assert len(a) > 100 and a[-1, 0] > 1.9
    assert np.array_equal(a, b)  # the re-run equals the pinned run, sample for sample
    live, again = common(view.history, ref.history)
    assert not np.array_equal(live[:, 7], again[:, 7])  # the live run has the new k0
    assert ref.history[-1, 0] > earlier[-1, 0]  # the reference goes on past the pin


def test_pin_and_restart_with_the_same_gains_gives_the_same_response(preset: Preset) -> None:
    r = Runner(preset)
    run_for(r, 1.5)
    r.pause()
    r.apply_and_restart()  # pins first: nothing was pinned; and plays
    for _ in range(4):
        r.tick(0.25)
    view = r.view()
    assert view.reference is not None and view.reference.rerun
    a, b = common(view.history, view.reference.history)
    assert len(a) > 100 and np.array_equal(a, b)
    assert view.metrics == view.reference.metrics


def test_unpin_drops_the_reference(preset: Preset) -> None:
    r = Runner(preset)
    run_for(r, 0.5)
    r.pin()
    r.tick(0.0)
    assert r.view().reference is not None
    r.unpin()
    r.reset()
    run_for(r, 0.5)
    assert r.view().reference is None and r.ref is None


def test_since_metrics_cover_the_rows_after_the_last_change(preset: Preset) -> None:
    p = preset.model_copy(update={"metrics": preset.metrics.model_copy(update={"settle_s": 0.5})})
    r = Runner(p, capacity=1 << 16)
    run_for(r, 1.0)
    assert r.view().since is None
    r.publish(with_k0(p, 150.0))
    run_for(r, 1.5)
    view = r.view()
    t0 = view.changes[-1].t_s
    rows = r.buffer.latest()
    after = rows[rows[:, 0] >= t0 - 1e-12]
    batch = compute_metrics(Trace.from_rows([tuple(x) for x in after]), p.metrics, "running",
                            None, "")
    assert view.since.steps == len(after)
    assert view.since.steady_rms_px == pytest.approx(batch.steady_rms_px)
    assert view.since.effort_rms_mm_s == pytest.approx(batch.effort_rms_mm_s)
    assert view.metrics.steps > view.since.steps
    r.reset()
    r.tick(0.0)
    assert r.view().since is None and r.view().changes == ()


def test_the_full_run_history_is_bounded_and_keeps_aligned_frames() -> None:
    h = DecimatedHistory(8, columns=1)
    for k in range(1000):
        h.append((float(k),))
    kept = h.rows()[:, 0].astype(int)
    assert 4 <= len(kept) <= 8
    assert np.all(kept % h.stride == 0) and kept[0] == 0
    assert np.all(np.diff(kept) == h.stride)
    assert 1000 - kept[-1] <= h.stride  # it reaches the end of the run
    assert HISTORY_ROWS <= 4096


def test_a_paused_runner_at_t0_waits(preset: Preset) -> None:
    r = Runner(preset)
    for _ in range(10):
        r.tick(1.0)
    view = r.view()
    assert (view.t, view.state) == (0.0, "paused")


def test_a_stored_snapshot_shares_what_did_not_change(preset: Preset) -> None:
    from app.runtime.runner import share_unchanged

    new = Preset.model_validate(with_k0(preset, 70.0).model_dump())  # all-new objects
    shared = share_unchanged(new, preset)
    assert shared == new
    assert shared.camera is preset.camera and shared.controller.y is preset.controller.y
    assert shared.controller.x.k0 == 70.0


def test_the_history_takes_chunks_like_single_rows() -> None:
    rng = np.random.default_rng(1)
    one, bulk = DecimatedHistory(16, columns=2), DecimatedHistory(16, columns=2)
    rows = np.column_stack([np.arange(3000.0), rng.normal(size=3000)])
    for r in rows:
        one.append(tuple(r))
    start = 0
    while start < len(rows):  # chunks of irregular sizes, as a kernel's advance would give
        n = int(rng.integers(1, 300))
        bulk.extend(rows[start:start + n])
        start += n
    assert np.array_equal(one.rows(), bulk.rows())
    assert (one.frames, one.stride) == (bulk.frames, bulk.stride)


def test_a_meta_only_edit_is_not_a_change_of_the_run(preset: Preset) -> None:
    r = Runner(preset)
    run_for(r, 0.25)
    r.publish(preset.model_copy(update={"meta": preset.meta.model_copy(
        update={"description": "renamed"})}))
    run_for(r, 0.25)
    assert r.view().changes == () and r.view().since is None


def test_an_expect_only_edit_is_not_a_change_of_the_run(preset: Preset) -> None:
    r = Runner(preset)
    run_for(r, 0.25)
    r.publish(preset.model_copy(update={"expect": preset.expect.model_copy(
        update={"max_steady_rms_px": 3.0})}))
    run_for(r, 0.25)
    assert r.view().changes == ()


def test_since_keeps_its_meaning_after_the_ring_buffer_wraps(preset: Preset) -> None:
    """A small ring buffer wraps long after the change; "since" still covers every row after it,
    as a headless run with the same change, measured from its whole trace, says."""
    p = preset.model_copy(update={"metrics": preset.metrics.model_copy(update={"settle_s": 1.0})})
    r = Runner(p, capacity=500)  # 0.5 s of rows: wraps six times in the 3 s after the change
    run_for(r, 0.5)
    r.publish(with_k0(p, 150.0))
    run_for(r, 3.0)
    view = r.view()
    change = view.changes[-1]
    assert view.since is not None
    assert r.buffer.latest()[0, 0] > change.t_s + 1.0  # the buffer no longer holds the change
    sim = Simulation(p, record=True)
    sim.advance(change.frame)
    sim.set_params(with_k0(p, 150.0))
    rows = sim.advance(view.frame - change.frame)
    oracle = compute_metrics(Trace.from_rows([tuple(x) for x in rows]), p.metrics, "running")
    assert view.since.steps == len(rows) == oracle.steps
    assert view.since.steady_rms_px == pytest.approx(oracle.steady_rms_px, rel=1e-9)
    assert view.since.steady_max_px == pytest.approx(oracle.steady_max_px, rel=1e-12)
    assert view.since.effort_rms_mm_s == pytest.approx(oracle.effort_rms_mm_s, rel=1e-9)
    assert view.since.chatter_mm_s2 == pytest.approx(oracle.chatter_mm_s2, rel=1e-9)
    assert view.since.catch_up_s == oracle.catch_up_s


def test_load_drops_the_pinned_reference(preset: Preset) -> None:
    """A pinned run of one preset is no reference for another: Load drops it."""
    r = Runner(preset)
    run_for(r, 0.5)
    r.pin()
    r.tick(0.0)
    assert r.view().reference is not None
    r.load(load_builtin("square-arm", {"scenario.duration_s": 2.0}), "square-arm")
    run_for(r, 0.5)
    assert r.view().reference is None and r.ref is None
