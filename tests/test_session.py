"""Tuning sessions (handeye_core.session): recorded by the runner, replayed headless, bit for bit.

Oracles: a Simulation stepped by hand with set_params / reset at chosen frames (the rule of a
session: a change applies before the step of the frame it was recorded at), and the rows the live
runner itself produced (kept by the recorder for the test).
"""

from __future__ import annotations

import numpy as np
import pytest

from app.runtime.runner import Runner
from handeye_core import session as ses
from handeye_core.presets import load_builtin, preset_from_dict, to_dict
from handeye_core.sim import Simulation


@pytest.fixture()
def paper():
    return preset_from_dict(to_dict(load_builtin("paper-simulation")), "t",
                            {"scenario.duration_s": 2.0})


def edit(preset, **updates):
    return preset_from_dict(to_dict(preset), "t", {k.replace("__", "."): v
                                                    for k, v in updates.items()})


def step_frames(runner: Runner, n: int) -> None:
    runner.step_once()
    runner.tick(0.0)
    for _ in range(n - 1):
        runner.step_once()
    runner.tick(0.0)


def live_rows(runner: Runner) -> np.ndarray:
    return np.concatenate(runner.session.keep_rows)


def test_replay_of_a_runner_session_equals_a_hand_stepped_simulation(paper) -> None:
    r = Runner(paper)
    r.session.keep_rows = []
    step_frames(r, 50)
    k0 = edit(paper, controller__x__k0=90.0)
    r.publish(k0)
    step_frames(r, 30)
    s = r.session.session()
    # Independent oracle: step 50 frames, set the gain by hand, step 30 more.
    sim = Simulation(paper, record=True)
    for _ in range(50):
        sim.step()
    sim.set_params(k0)
    for _ in range(30):
        sim.step()
    result = ses.replay(s)
    np.testing.assert_array_equal(result.rows, np.array(sim.rows))
    assert result.matches is True
    assert [c.kind for c in s.changes] == ["set"]
    assert s.changes[0].step == 50 and s.changes[0].frame == 50
    assert s.changes[0].updates == {"controller.x.k0": 90.0}


def test_session_with_gains_noise_camera_reset_load_and_an_ended_run_replays_exactly(paper):
    r = Runner(paper, name="paper-simulation")
    r.session.keep_rows = []
    r.play()
    r.tick(0.2)
    p = edit(paper, controller__x__k0=80.0, controller__y__b2=12.0)
    r.publish(p)
    r.tick(0.13)
    p = edit(p, noise__sigma_px=0.5)
    r.publish(p)
    r.set_speed(5.0)
    r.tick(0.1)
    p = edit(p, camera__euler_deg=[81.0, -70.0, -160.0], camera__translation_mm=[45.0, 10.0, 1490.0])
    r.publish(p)
    r.tick(0.1)
    r.reset()
    r.tick(0.05)
    other = load_builtin("paper-experiment")
    r.publish(other, reset=True, note="load paper-experiment")
    r.tick(0.25)
    for _ in range(20):  # runs to its reach, pauses; Play then restarts it
        r.tick(0.25)
    r.play()
    r.tick(0.1)
    s = r.session.session()
    kinds = [c.kind for c in s.changes]
    assert kinds.count("set") == 3 and kinds.count("reset") >= 3
    assert "speed" in kinds and "pause" in kinds
    assert any(c.preset is not None for c in s.changes)  # the Load keeps the whole preset
    text = ses.dumps(s)
    back = ses.loads(text, "s.toml")
    assert back == s
    result = ses.replay(back)
    live = live_rows(r)
    assert result.rows.shape == live.shape == (s.steps, live.shape[1])
    np.testing.assert_array_equal(result.rows, live)
    assert result.matches is True
    assert result.run[-1] == kinds.count("reset")


def test_a_played_back_session_records_the_same_rows(paper) -> None:
    r = Runner(paper)
    r.play()
    r.tick(0.1)
    r.publish(edit(paper, controller__x__k0=75.0))
    r.tick(0.1)
    r.reset()
    r.tick(0.07)
    s = r.session.session()
    r2 = Runner(load_builtin("ibvs-circle"))
    r2.play_session(s)
    r2.play()
    r2.set_speed(50.0)
    for _ in range(40):
        r2.tick(0.1)
    s2 = r2.session.session()
    assert not r2.playing  # paused where the recording ended
    assert s2.steps == s.steps and s2.digest == s.digest

    def applied(sess):
        return [(c.step, c.frame, c.kind, dict(c.updates)) for c in sess.changes
                if c.kind in ("set", "reset")]

    assert applied(s2) == applied(s)


def test_past_the_cap_the_session_ends_and_still_replays(paper) -> None:
    r = Runner(paper)
    r.session.max_changes = 3
    p = paper
    for i in range(6):
        step_frames(r, 10)
        p = edit(p, controller__x__k0=61.0 + i)
        r.publish(p)
        r.tick(0.0)
    step_frames(r, 10)
    s = r.session.session()
    assert s.truncated and len(s.changes) == 3
    assert s.steps == 40  # stopped at the first change it could not keep
    assert ses.replay(s).matches is True


@pytest.mark.parametrize(("edit_text", "expected"), [
    ("steps = ", "session.steps: must be >= 0"),
    ('kind = "set"', "change[0].kind: must be one of"),
    ("[start.controller.x]", "start: controller.x"),
])
def test_a_broken_session_file_names_the_field(paper, edit_text, expected) -> None:
    r = Runner(paper)
    step_frames(r, 5)
    r.publish(edit(paper, controller__x__k0=70.0))
    step_frames(r, 5)
    text = ses.dumps(r.session.session())
    if edit_text == "steps = ":
        text = text.replace("steps = 10", "steps = -1")
    elif edit_text.startswith("kind"):
        text = text.replace(edit_text, 'kind = "jump"', 1)
    else:
        text = text.replace("k0 = 60.0", "k0 = -1.0", 1)
    with pytest.raises(ses.SessionError) as exc:
        ses.loads(text, "bad.toml")
    assert any(expected in line and "bad.toml" in line for line in exc.value.problems), \
        exc.value.problems


def test_replay_refuses_a_session_over_the_step_limit(paper) -> None:
    s = ses.Session(paper, (), 5000)
    with pytest.raises(ses.SessionError) as exc:
        ses.replay(s, max_steps=1000)
    line, = exc.value.problems  # the core's words: the size and the limit, no flag
    assert "5000 steps" in line and "limit of 1000" in line and "--" not in line
    from app.cli.problems import cli_lines  # the command line names the flag that allows it

    assert cli_lines(exc.value)[0].endswith("raise it with --max-steps 5000 if you mean it")


# -- one record: the session file, the chart markers, "since" and the pin all come from it -------
def test_the_runs_markers_and_the_session_file_come_from_one_record(paper) -> None:
    r = Runner(paper)
    step_frames(r, 20)
    r.publish(edit(paper, controller__x__k0=80.0, meta__description="tried 80"))
    step_frames(r, 10)
    r.publish(edit(paper, controller__x__k0=95.0, meta__description="tried 80"))
    step_frames(r, 10)
    assert r.changes is r.session.run_changes  # the runner keeps no list of its own
    markers = [(c.frame, c.key, c.old, c.new) for c in r.view().changes]
    # [meta] is in the file (a replay ends on the same preset) but is no change of the run.
    assert markers == [(20, "controller.x.k0", 60.0, 80.0), (30, "controller.x.k0", 80.0, 95.0)]
    text = ses.dumps(r.session_snapshot())
    filed = [c for c in ses.loads(text).changes if c.kind == "set"]
    assert [(c.frame, c.updates.get("controller.x.k0")) for c in filed] == [(20, 80.0), (30, 95.0)]
    assert filed[0].updates["meta.description"] == "tried 80"
    # A restart clears the run's views, not the session.
    r.reset()
    step_frames(r, 5)
    assert r.view().changes == () and r.run_start.controller.x.k0 == 95.0
    assert [c.kind for c in r.session_snapshot().changes] == ["set", "set", "reset"]


def test_past_the_session_cap_the_runs_markers_go_on(paper) -> None:
    rec = ses.SessionRecorder(paper, max_changes=3)
    preset = paper
    for i in range(5):
        preset = edit(preset, controller__x__k0=70.0 + i)
        rec.record("set", 10 * (i + 1), 0.01 * (i + 1), preset)
    assert rec.truncated and len(rec.session().changes) == 3  # the file ends at its cap
    assert [c.new for c in rec.run_changes] == [70.0, 71.0, 72.0, 73.0, 74.0]
    assert [f for f, _ in rec.run_snapshots] == [10, 20, 30, 40, 50]
    assert rec.run_snapshots[-1][1] == preset  # the pin re-runs with the presets in force
    rec.record("reset", 50, 0.05)
    assert rec.run_changes == [] and rec.run_start == preset
