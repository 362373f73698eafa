"""The session panel (app/gui/panels/session.py): a played-back session leaves the controls where
it ended, whether or not a frame was drawn while its last changes applied."""

from __future__ import annotations

from app.gui.dashboard import Dashboard
from helpers import RecordingClient, press


def k0_shown(dash: Dashboard) -> float:
    return dash.gains.controls["controller.x.k0"].handles[0].value


def record(dash: Dashboard, client: RecordingClient) -> bytes:
    """A short session of two gain edits and a pause, made through the editor and the runner."""
    runner = dash.runner
    runner.play()
    runner.tick(0.3)
    assert dash.editor.change({"controller.x.k0": 90.0}) == []
    runner.tick(0.3)
    runner.set_speed(2.0)
    assert dash.editor.change({"controller.x.k0": 70.0}) == []
    runner.tick(0.05)
    runner.pause()
    runner.tick(0.0)
    return dash.session.download(client)


def play_back_unseen(dash: Dashboard, client: RecordingClient, content: bytes) -> None:
    """Upload ``content`` and step the runner to the playback's end without drawing a frame."""
    runner = dash.runner
    assert dash.session.upload("s-session.toml", content, client)
    for _ in range(200):
        runner.tick(0.1)
        if not runner.playing_back and not runner.playing:
            break
    assert not runner.playing_back and not runner.playing
    assert runner.view().preset.controller.x.k0 == 70.0  # the runner ended on the last edit


def test_the_controls_show_where_an_unseen_playback_ended(dash: Dashboard,
                                                          client: RecordingClient) -> None:
    start = dash.editor.preset.controller.x.k0
    content = record(dash, client)
    dash.render_once()
    assert dash.editor.change({"controller.x.k0": start}) == []  # the controls back at the start
    dash.runner.tick(0.0)
    play_back_unseen(dash, client, content)
    assert dash.editor.preset.controller.x.k0 == start  # the upload showed the session's start
    dash.render_once()  # the first frame drawn after the playback ended
    assert dash.editor.preset.controller.x.k0 == 70.0
    assert k0_shown(dash) == 70.0
    assert dash.run.speed.value == "x2"  # the speed it was recorded at, too


def test_the_speed_shown_is_not_published_but_a_tab_choosing_one_is(
        dash: Dashboard, client: RecordingClient) -> None:
    content = record(dash, client)
    dash.runner.set_speed(1.0)
    dash.runner.tick(0.0)
    play_back_unseen(dash, client, content)
    dash.runner.tick(0.0)  # records the playback's closing pause
    changes = dash.runner.session_snapshot().changes
    assert changes[-1].kind == "pause" and changes[-2].kind == "speed"
    dash.render_once()
    assert dash.run.speed.value == "x2" and dash.runner.speed == 2.0
    dash.runner.tick(0.0)
    assert dash.runner.session_snapshot().changes == changes  # nothing new was recorded
    dash.run.speed._impl.value = "x5"  # as viser stores a tab's choice, then runs the callback
    press(dash.run.speed, client)
    assert dash.runner.speed == 5.0


def test_after_the_playback_the_controls_are_the_users_again(dash: Dashboard,
                                                             client: RecordingClient) -> None:
    play_back_unseen(dash, client, record(dash, client))
    dash.render_once()
    assert dash.editor.change({"controller.x.k0": 50.0}) == []
    dash.render_once()  # drawn before the runner took the edit: the view still says 70
    assert dash.editor.preset.controller.x.k0 == 50.0 and k0_shown(dash) == 50.0
    dash.runner.tick(0.0)
    dash.render_once()
    assert dash.runner.view().preset.controller.x.k0 == 50.0
    assert dash.editor.preset.controller.x.k0 == 50.0
