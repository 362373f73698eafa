"""The live Bode view (app.gui.panels.bode) through its GUI handles: the on-screen preset's curve
is the one `bode` measures apart, a change re-measures it, a pinned run's curve is drawn beside it,
the LADRC's analytic loop with both observers, the disturbance input in px per mm/s, and off
computes nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.gui.dashboard import Dashboard
from app.gui.panels.bode import LIVE_FREQS, chart_data, live_freqs
from handeye_core import frequency as F
from handeye_core import presets as store
from helpers import wait_for


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    base = store.load_builtin("ladrc-circle")
    d = Dashboard(server, base, "ladrc-circle", tmp_path_factory.mktemp("live"), live_bode=True)
    d.start()
    yield d
    d.stop()
    server.stop()


def _up_to_date(d: Dashboard) -> bool:
    b = d.bode
    return b.live.up_to_date and b.result is not None and "up to date" in b.state.content


def _same(shown: F.Curve, apart: F.Curve) -> None:
    np.testing.assert_allclose(shown.gain_db, apart.gain_db, rtol=0, atol=1e-9)
    np.testing.assert_allclose(shown.phase_deg, apart.phase_deg, rtol=0, atol=1e-9)


def test_a_change_re_measures_the_curve_of_that_preset(live: Dashboard) -> None:
    b = live.bode
    b.request()
    wait_for(lambda: _up_to_date(live), timeout_s=180, what="the first Bode view")
    first = b.result
    assert live.editor.change({"controller.ladrc.x.omega_c": 14.0}) == []
    assert "updating" in b.state.content
    wait_for(lambda: _up_to_date(live) and b.result.id > first.id, timeout_s=120,
             what="the view of the change")
    req = b.bode_request()
    assert req.freqs_hz == live_freqs(live.editor.preset) and len(req.freqs_hz) == LIVE_FREQS
    (apart,) = F.measure(live.editor.preset, req)
    _same(b.result.measured, apart)
    assert set(b.result.analytic) == {"euler", "zoh"}
    # at the live view's small amplitude the measured curve is the analytic (euler) one
    ana = F.analytic_curve(live.editor.preset, "x", req.freqs_hz)
    gain, phase = F.gaps(b.result.measured, ana)
    assert gain < 0.2 and phase < 2.0
    labels, gains, phases = chart_data(b.result, "euler")
    assert labels[0] == "on screen, measured" and "analytic euler (on screen)" in labels
    assert len(gains) == len(labels) + 1 and np.all(np.diff(gains[0]) > 0)
    assert b.gain_plot is not None and b.gain_plot.data[0].shape == gains[0].shape
    assert "gives the same" in b.state.content


def test_a_pinned_run_is_measured_beside_it(live: Dashboard) -> None:
    b = live.bode
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the view")
    pinned_gains = live.editor.preset
    live.runner.pin()
    wait_for(lambda: live.runner.pinned is not None, timeout_s=30, what="the pin")
    wait_for(lambda: _up_to_date(live) and b.result.pinned is not None, timeout_s=120,
             what="the pinned curve")
    assert live.editor.change({"controller.ladrc.x.omega_o": 25.0}) == []
    wait_for(lambda: _up_to_date(live) and b.result.pinned is not None
             and b.result.measured.gain_db != b.result.pinned.gain_db, timeout_s=120,
             what="the changed curve beside the pinned one")
    (apart,) = F.measure(pinned_gains, b.bode_request(pinned_gains))
    _same(b.result.pinned, apart)
    assert "pinned, measured" in b.shown_labels and "pinned run beside it" in b.state.content
    live.runner.unpin()
    wait_for(lambda: _up_to_date(live) and b.result.pinned is None, timeout_s=120,
             what="the view after unpin")


def test_the_disturbance_input_and_off(live: Dashboard) -> None:
    b = live.bode
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the view")
    b.input.value = "disturbance"
    wait_for(lambda: _up_to_date(live) and b.result.measured.unit == "mm_s", timeout_s=120,
             what="the disturbance view")
    assert b.amplitude.value == 5.0 and "px/(mm/s)" in b.gain_plot.title
    ana = F.analytic_curve(live.editor.preset, "x", b.result.measured.freqs_hz, "disturbance")
    gain, phase = F.gaps(b.result.measured, ana)
    assert gain < 0.2 and phase < 2.0 and math.isfinite(gain)
    b.enabled.value = False
    sent = b.live.counts.sent
    assert live.editor.change({"controller.ladrc.x.omega_c": 11.0}) == []
    assert b.request() is None and b.live.counts.sent == sent and "off" in b.state.content
    b.input.value = "reference"
    b.enabled.value = True


def test_an_amplitude_that_cannot_be_measured_is_refused_with_nothing_sent(live) -> None:
    b = live.bode
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the view")
    sent = b.live.counts.sent
    b.amplitude.value = 1e9  # px: past sim.diverge_px
    assert "not computed" in b.state.content and "Bode amplitude 1e+09" in b.state.content
    assert b.live.counts.sent == sent
    b.amplitude.value = 2.0
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the view again")
