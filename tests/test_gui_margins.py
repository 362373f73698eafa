"""The live Margins view (app.gui.panels.margins) through its GUI handles: a change recomputes the
margins (equal to a search of that preset computed apart), a preset that does not hold the rule
is said in one line, off computes nothing, a search too large is refused with nothing started."""

from __future__ import annotations

import pytest

from app.gui.dashboard import Dashboard
from handeye_core import margins as M
from handeye_core import presets as store
from handeye_core.sweep import with_values
from helpers import RecordingClient, wait_for


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """One dashboard on a quick LADRC preset (catch-up 0.3 s, so a short steady window) with the
    live margins on, for the module (one worker process)."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    base = store.load_builtin("ladrc-circle", overrides={"metrics.settle_s": 1.5})
    d = Dashboard(server, base, "ladrc-circle", tmp_path_factory.mktemp("live"),
                  live_margins=True)
    d.margins.steady.value = 1.5  # runs of 3 s
    d.start()
    yield d
    d.stop()
    server.stop()


def _up_to_date(d: Dashboard) -> bool:
    m = d.margins
    return m.live.up_to_date and m.result is not None and "up to date" in m.state.content


def test_a_change_recomputes_the_margins_of_that_preset(live: Dashboard) -> None:
    m = live.margins
    m.request()
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the first margins")
    first = m.result
    assert live.editor.change({"controller.ladrc.x.omega_c": 12.0}) == []
    assert "updating" in m.state.content
    wait_for(lambda: _up_to_date(live) and m.result.id > first.id, timeout_s=60,
             what="the margins of the change")
    apart = M.search(with_values(live.editor.preset, {"scenario.duration_s": 3.0})).to_dict()
    shown = dict(m.result.margins)
    for d in (apart, shown):
        d.pop("elapsed_s")
    assert shown == apart
    assert m.table.visible and "pose cone" in m.table.content
    assert "scenario.duration_s=3" in m.table.content


def test_an_unchanged_request_shows_the_margins_on_screen_at_once(live: Dashboard) -> None:
    """Asking again for the margins already shown (an echo of a control, a Load of the same
    preset) computes nothing and says they are up to date, with the table."""
    m = live.margins
    m.request()
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the margins")
    shown = m.result
    assert m.request() == shown.id
    assert "up to date" in m.state.content and m.result is shown and m.table.visible
    m._on_load("ladrc-circle")  # a Load hides the margins of the preset before it
    assert "updating" in m.state.content and not m.table.visible
    assert m.request() == shown.id  # the loaded preset is the same: its margins are those
    assert "up to date" in m.state.content and m.result is shown and m.table.visible


def test_a_preset_that_does_not_hold_is_said_and_nothing_shown(live: Dashboard) -> None:
    m = live.margins
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the margins")
    m.band.value = 0.5  # the preset's own steady RMS is above it
    wait_for(lambda: _up_to_date(live) and bool(m.result.problem), timeout_s=60,
             what="the refusal")
    assert "does not hold the rule itself" in m.state.content and not m.table.visible
    m.band.value = M.DEFAULT_BAND_PX
    wait_for(lambda: _up_to_date(live) and not m.result.problem, timeout_s=60,
             what="the margins again")
    assert m.table.visible


def test_off_computes_nothing_and_a_search_too_large_is_refused(live: Dashboard) -> None:
    m = live.margins
    client = RecordingClient(live.server.gui)
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the margins")
    m.enabled.value = False
    sent = m.live.counts.sent
    assert live.editor.change({"controller.ladrc.x.omega_c": 11.0}) == []
    assert m.request() is None and m.live.counts.sent == sent and "off" in m.state.content
    m.enabled.value = True
    wait_for(lambda: _up_to_date(live), timeout_s=60, what="the margins after on")
    sent = m.live.counts.sent
    with live.editor.syncing():
        m.steady.value = 5000.0  # runs of 5001.5 s: far over the live bound
    m._control_changed(client)
    assert "Margins refused" in client.notes[-1][0] and "over the live limit" in client.notes[-1][1]
    assert "not computed" in m.state.content and m.live.counts.sent == sent
    m.steady.value = 1.5
    wait_for(lambda: _up_to_date(live), timeout_s=60, what="the margins of the good window")


def test_the_certificate_and_both_ladrc_observers_are_shown_beside_the_margins(
        live: Dashboard) -> None:
    """Below the margins: the LADRC's exact certificate beside the measured Ĵ factor range, and
    the margins with the zoh observer, equal to a search of that preset computed apart."""
    from handeye_core.certificate import certify

    m = live.margins
    wait_for(lambda: _up_to_date(live) and m.live_cert.up_to_date and m.cert_result is not None
             and "computing" not in m.cert.content, timeout_s=180, what="the certificate")
    assert m.cert.visible and "Certificate** (exact)" in m.cert.content
    lo, hi = certify(live.editor.preset, M.DEFAULT_BAND_PX).jhat_factor
    assert f"{lo:.4g} – {hi:.4g}" in m.cert.content
    assert "zoh" in m.cert.content and "euler (preset)" in m.cert.content
    apart = M.search(with_values(live.editor.preset, {
        "scenario.duration_s": 3.0, "controller.ladrc.discretisation": "zoh"})).to_dict()
    assert m.cert_result.other["zoh"]["delay_frames_max"] == apart["delay_frames_max"]
    assert m.cert_result.other["zoh"]["jhat_factor"] == apart["jhat_factor"]
