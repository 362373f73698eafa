"""Headless tests of the dashboard's simulation runner (app.runtime.runner) and live metrics.

The runner is driven by explicit ticks (no thread, no timing assertions) and checked against an
independent Simulation stepped by hand, and against handeye_core.metrics computed from the rows.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from app.runtime.runner import MAX_SPEED, MIN_SPEED, RingBuffer, Runner
from handeye_core.metrics import compute_metrics
from handeye_core.params import Preset
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.trace import INDEX, Trace


@pytest.fixture()
def preset() -> Preset:
    return load_builtin("paper-simulation")


def with_gain(preset: Preset, axis: str, name: str, value: float) -> Preset:
    data = preset.model_dump()
    data["controller"][axis][name] = value
    return Preset.model_validate(data)


def test_paused_runner_does_not_advance(preset: Preset) -> None:
    r = Runner(preset)
    assert r.tick(1.0 / 8) == 0
    assert r.view().t == 0.0 and r.view().frame == 0


def test_play_advances_simulated_time_at_speed(preset: Preset) -> None:
    r = Runner(preset)
    r.set_speed(2.0)
    r.play()
    for _ in range(10):
        r.tick(0.01)  # 0.1 s of wall time at x2 -> 0.2 s of simulated time
    dt = preset.sim.dt_s
    assert abs(r.view().t - 0.2) <= dt + 1e-9


def test_runner_matches_a_hand_stepped_simulation(preset: Preset) -> None:
    r = Runner(preset)
    r.play()
    for _ in range(5):
        r.tick(0.02)
    v = r.view(window_s=1.0, max_rows=10_000)
    ref = Simulation(preset, record=True)
    for _ in range(v.frame):
        ref.step()
    np.testing.assert_array_equal(v.rows, np.array(ref.rows))


def test_single_step_advances_exactly_one_frame_and_pauses(preset: Preset) -> None:
    r = Runner(preset)
    r.play()
    r.tick(0.01)
    before = r.view().frame
    r.step_once()
    r.tick(0.5)
    v = r.view()
    assert v.frame == before + 1
    assert not v.playing


def test_speed_is_clamped(preset: Preset) -> None:
    r = Runner(preset)
    r.set_speed(1e6)
    assert r.speed == MAX_SPEED
    r.set_speed(0.0)
    assert r.speed == MIN_SPEED
    with pytest.raises(ValueError):
        r.set_speed(float("nan"))


def test_published_gain_applies_at_next_step_without_restart(preset: Preset) -> None:
    r = Runner(preset)
    r.play()
    r.tick(0.05)
    before = r.view().frame
    changed = with_gain(preset, "x", "k0", 5.0)
    r.publish(changed)
    r.tick(0.01)
    v = r.view(window_s=1.0, max_rows=10_000)
    assert v.frame > before  # continued, not restarted
    assert v.preset.controller.x.k0 == 5.0
    # The same as a simulation given the new gains by hand after `before` frames.
    ref = Simulation(preset, record=True)
    for _ in range(before):
        ref.step()
    ref.set_params(changed)
    for _ in range(v.frame - before):
        ref.step()
    np.testing.assert_array_equal(v.rows, np.array(ref.rows))


def test_reset_restarts_from_zero(preset: Preset) -> None:
    r = Runner(preset)
    r.play()
    r.tick(0.05)
    gen = r.view().generation
    r.reset()
    r.tick(0.0)
    v = r.view()
    assert v.t == 0.0 and v.frame == 0 and len(v.rows) == 0
    assert v.generation == gen + 1
    assert v.metrics.steps == 0


def test_publish_with_reset_restarts_with_the_new_preset(preset: Preset) -> None:
    r = Runner(preset)
    r.play()
    r.tick(0.05)
    steps = load_builtin("paper-experiment")
    r.publish(steps, reset=True)
    r.tick(0.0)
    v = r.view()
    assert v.t == 0.0 and v.preset.scenario.kind == "steps"


def diverging(preset: Preset) -> Preset:
    # A wrong-sign Jacobian estimate makes the loop positive feedback: it must diverge.
    data = preset.model_dump()
    for axis in ("x", "y"):
        data["controller"][axis]["j_hat"] = -0.9
    data["noise"]["sigma_px"] = 0.0
    return Preset.model_validate(data)


def test_divergence_pauses_and_is_reported_and_reset_recovers(preset: Preset) -> None:
    r = Runner(diverging(preset))
    r.set_speed(20.0)
    r.play()
    for _ in range(400):
        r.tick(0.05)
        if r.view().status == "diverged":
            break
    v = r.view()
    assert v.status == "diverged" and not v.playing and v.reason
    events = r.pop_events()
    assert [e.kind for e in events] == ["diverged"]
    assert "Diverged" in events[0].message
    r.play()  # playing a diverged run does not step it
    r.tick(0.1)
    assert r.view().frame == v.frame
    r.publish(preset)
    r.reset()
    r.tick(0.0)
    r.play()
    r.tick(0.05)
    assert r.view().status == "running" and r.view().t > 0


def test_exception_in_the_sim_thread_is_surfaced(preset: Preset, monkeypatch: pytest.MonkeyPatch) -> None:
    r = Runner(preset)
    r.play()

    def boom(*args) -> None:
        raise RuntimeError("broken plant")

    monkeypatch.setattr(r.sim, "advance", boom)
    assert r.tick(0.05) == 0
    v = r.view()
    assert "broken plant" in v.error and not v.playing
    assert any(e.kind == "error" and "broken plant" in e.message for e in r.pop_events())
    # Reset then Play: the run goes on and the error is gone from the view (the status line)
    monkeypatch.undo()
    r.reset()
    r.play()
    r.tick(0.05)
    v = r.view()
    assert v.error == "" and v.playing and v.frame > 0 and v.status == "running"


def test_background_thread_runs_and_stops(preset: Preset) -> None:
    r = Runner(preset)
    r.start()
    r.set_speed(20.0)
    r.play()
    done = threading.Event()
    for _ in range(200):  # wait for progress, not for a time
        if r.view().frame > 10:
            done.set()
            break
        threading.Event().wait(0.01)
    r.stop()
    assert done.is_set()
    frame = r.view().frame
    threading.Event().wait(0.05)
    assert r.view().frame == frame  # stopped means stopped


def test_concurrent_publishers_never_corrupt_the_snapshot(preset: Preset) -> None:
    r = Runner(preset)
    r.play()
    variants = [with_gain(preset, "x", "k0", float(k)) for k in range(1, 9)]

    def spam(p: Preset) -> None:
        for _ in range(50):
            r.publish(p)

    threads = [threading.Thread(target=spam, args=(p,)) for p in variants]
    for th in threads:
        th.start()
    while any(th.is_alive() for th in threads):
        r.tick(0.001)
    for th in threads:
        th.join()
    r.tick(0.001)
    assert r.view().preset in variants
    assert r.view().error == ""


# -- ring buffer -----------------------------------------------------------------------------------

def test_ring_buffer_keeps_the_newest_rows_in_order() -> None:
    buf = RingBuffer(5, columns=1)
    for i in range(12):
        buf.append((float(i),))
    assert len(buf) == 5
    assert buf.latest()[:, 0].tolist() == [7, 8, 9, 10, 11]
    assert buf.latest(2)[:, 0].tolist() == [10, 11]


def test_ring_buffer_decimation_is_bounded_stable_and_ends_on_newest() -> None:
    buf = RingBuffer(1000, columns=1)
    for i in range(900):
        buf.append((float(i),))
    a = buf.latest(max_rows=100)[:, 0]
    assert len(a) <= 101 and a[-1] == 899
    assert np.all(np.diff(a) > 0)
    buf.append((900.0,))
    b = buf.latest(max_rows=100)[:, 0]
    # The samples picked before are still picked (apart from the oldest / newest edge).
    assert set(a[1:-1]).issubset(set(b))


def test_memory_is_flat_over_a_long_run(preset: Preset) -> None:
    r = Runner(preset, capacity=512)
    r.set_speed(100.0)
    r.play()
    for _ in range(20):
        r.tick(0.25)
    assert r.view().frame > 2 * 512
    assert r.buffer.data.shape[0] == 512


# -- live metrics against the batch metrics of handeye_core ----------------------------------------

@pytest.mark.parametrize("name", ["paper-simulation", "paper-experiment"])
def test_live_metrics_equal_the_batch_metrics(name: str) -> None:
    p = load_builtin(name)
    data = p.model_dump()
    data["scenario"]["duration_s"] = 12.0
    data["metrics"]["settle_s"] = 4.0
    p = Preset.model_validate(data)
    sim = Simulation(p, record=True)
    while sim.step() is not None:  # frame by frame, as a slow live run would
        pass
    # The oracle: the whole trace, with the run's own end (a step task stops on reaching, and
    # its catch-up is then the reach time: the task's rule, handeye_core.metrics).
    batch = compute_metrics(sim.trace(), p.metrics, sim.status, sim.event_t, scenario=p.scenario)
    s = sim.summary()
    assert s.steps == batch.steps
    assert s.catch_up_s == batch.catch_up_s
    for field in ("steady_rms_px", "steady_max_px", "effort_rms_mm_s", "effort_max_mm_s",
                  "chatter_mm_s2"):
        got, want = getattr(s, field), getattr(batch, field)
        for g, w in zip(got, want):
            assert (g is None) == (w is None), field
            if w is not None:
                assert g == pytest.approx(w, rel=1e-9, abs=1e-12), field
    assert s.final_error_px == pytest.approx(batch.final_error_px)


def test_catch_up_time_survives_the_buffer_wrapping(preset: Preset) -> None:
    r = Runner(preset, capacity=256)
    r.set_speed(100.0)
    r.play()
    for _ in range(60):
        r.tick(0.25)
    v = r.view()
    e = np.abs(v.rows[:, INDEX["p_x"]] - v.rows[:, INDEX["p_ref_x"]])
    assert v.frame > 10 * 256
    assert v.metrics.catch_up_s is not None and v.metrics.catch_up_s < v.rows[0, INDEX["t"]]
    assert e.size > 0
