"""The robustness study panel (app.gui.panels.study) through its GUI handles, against the core's
study of the same presets and grid."""

from __future__ import annotations

import csv
import io

import numpy as np

from app.gui.dashboard import Dashboard
from helpers import RecordingClient, press, wait_for
from handeye_core.presets import load_builtin
from handeye_core.study import COLUMNS, run_study, spec_from


def _small(dash: Dashboard, names: str) -> None:
    """A small study of 11 s runs: just past the presets' metrics.settle_s of 10 s, where the
    steady window starts (a shorter run has no steady RMS, which the panel refuses)."""
    s = dash.study
    s.names.value = names
    s.yaw.value = "-20:20:3"
    s.pitch.value = "0:10:2"
    s.run_length.value = 11.0


def test_study_runs_in_the_background_and_shows_its_map(dash: Dashboard,
                                                         client: RecordingClient) -> None:
    _small(dash, "live, ladrc-circle")
    s = dash.study
    # nothing to download before a study has ended
    assert s.download_button.disabled and not s.download(client)
    assert client.notes[-1][0] == "Download refused" and not client.downloads
    press(s.run_button, client)
    assert s.download_button.disabled  # while it runs
    wait_for(lambda: s.outcome is not None, 120, "the study")
    out = s.outcome
    assert [m.name for m in out.maps] == ["paper-simulation", "ladrc-circle"]
    assert s.image.visible and s.show_preset.options == ("paper-simulation", "ladrc-circle")
    assert "ladrc-circle: caught in" in s.status.content
    # the same numbers as the core's study of the live preset and the built-in
    spec = spec_from([("paper-simulation", dash.editor.preset),
                      ("ladrc-circle", load_builtin("ladrc-circle"))], "-20:20:3", "0:10:2",
                     None, 1, 11.0)
    expected, _ = run_study(spec)
    for got, want in zip(out.maps, expected.maps()):
        assert np.array_equal(got.rms, want.rms, equal_nan=True)
        assert (got.state == want.state).all()
    # Download CSV: robustness.csv with one row per run, the core study's rows
    assert not s.download_button.disabled
    press(s.download_button, client)
    name, content = client.downloads[-1]
    assert name == "robustness.csv"
    rows = list(csv.DictReader(io.StringIO(content.decode())))
    assert list(rows[0]) == list(COLUMNS) and len(rows) == spec.runs == 12
    for row, want in zip(rows, expected.rows):
        assert row == {k: "" if v is None else str(v) for k, v in want.as_dict().items()}
    assert content.decode() == expected.csv_text()  # the CLI's robustness.csv, byte for byte
    # another preset's map on the dropdown
    s.show_preset.value = "ladrc-circle"
    s._show_selected()
    assert "yaw deg" in s.axes_text.content


def test_bad_study_input_is_refused_with_the_field(dash: Dashboard,
                                                   client: RecordingClient) -> None:
    s = dash.study
    s.yaw.value = "1:2"
    press(s.run_button, client)
    assert client.notes and "Yaw offsets deg 1:2" in client.notes[-1][1]  # its control, no flag
    assert "--yaw" not in client.notes[-1][1]
    s.yaw.value, s.run_length.value = "-20:20:3", 5.0  # shorter than the 10 s settle time
    press(s.run_button, client)
    assert "Study run length s: runs of 5 s end before metrics.settle_s = 10 s" in \
        client.notes[-1][1]
    assert "--" not in client.notes[-1][1]  # the panel's control, not the CLI's --duration
    assert not s.job.running
    s.run_length.value = 20.0
    s.yaw.value = "-20:20:3"
    s.names.value = "live, ../../etc/passwd"
    press(s.run_button, client)
    assert client.notes[-1][0] == "Study refused"
    assert not s.job.running


def test_the_panels_run_on_the_executor_serve_was_given(dash: Dashboard,
                                                        client: RecordingClient) -> None:
    from test_execution import ReversedExecutor

    ex = ReversedExecutor()
    dash.study.executor = ex
    _small(dash, "live")
    press(dash.study.run_button, client)
    wait_for(lambda: dash.study.outcome is not None, 120, "the study")
    assert ex.submitted >= 1 and len(dash.study.outcome.result.rows) == 6


def test_a_study_that_fails_is_shown_and_leaves_the_panel_ready(dash: Dashboard,
                                                                client: RecordingClient,
                                                                monkeypatch) -> None:
    """An exception in the study's work reaches the panel (JobControls, app/gui/widgets/job_controls.py): the error in
    the status, Run enabled again, Stop disabled, no progress bar."""
    import app.gui.panels.study as study_panel

    def fails(*args, **kwargs):
        raise RuntimeError("the cluster went away")

    monkeypatch.setattr(study_panel, "run_study", fails)
    _small(dash, "live")
    s = dash.study
    press(s.run_button, client)
    wait_for(lambda: "Study failed" in s.status.content, 60, "the failure shown")
    assert "the cluster went away" in s.status.content
    assert not s.run_button.disabled and s.stop_button.disabled and not s.progress.visible
    assert s.outcome is None
