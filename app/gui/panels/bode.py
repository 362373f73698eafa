"""The live "Bode" view: the on-screen preset's measured frequency response (the closed nonlinear
loop through the kernel, handeye_core.frequency) beside the pinned reference's, kept up to date
while the gains change.

After every accepted change of the on-screen preset (the editor's listener), and when a run is
pinned or unpinned (:meth:`BodePanel.tick`, from the render loop), the view asks
:class:`~app.runtime.live_bode.LiveBode` for new curves, measured in a worker process after a
short quiet time; the live run never waits for them. The sweep is a short one (LIVE_FREQS
frequencies from LOW_HZ to a quarter of the frame rate, LIVE_SETTLE_S to settle, LIVE_PERIODS
periods), so what it shows is ``bode PRESET --freqs F0:F1:N --settle-s S --periods P`` at those
values, and the line under it says so. For the LADRC the analytic loop is drawn with both
observers (euler and zoh), the on-screen one solid. The charts are uPlot's (as the live charts),
on a logarithmic frequency axis.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from handeye_core.frequency import GAIN_UNITS, INPUTS, UNITS, BodeRequest, Curve, check_request
from handeye_core.params import Preset
from handeye_core.presets import PresetError

from app.gui.problems import gui_lines
from app.gui.widgets.notify import notify
from app.runtime.editor import PresetEditor
from app.runtime.live_bode import BodeLiveResult, LiveBode

LIVE_FREQS = 10
LOW_HZ = 0.3  # or a twentieth of the top, for a slow camera
LIVE_SETTLE_S = 2.0
LIVE_PERIODS = 2
DEFAULT_AMPLITUDE = {"reference": 2.0, "disturbance": 5.0}  # px, mm/s
MAX_LIVE_STEPS = 5_000_000
NOW_COLOR, PIN_COLOR = "#1f77b4", "#6b0f0f"
ANALYTIC_COLORS = {"euler": "#2ca02c", "zoh": "#ff7f0e"}


def live_freqs(preset: Preset) -> tuple[float, ...]:
    """The live view's frequencies (Hz): LIVE_FREQS from LOW_HZ (or top / 20) to top = a quarter
    of the frame rate, geometric."""
    top = 0.25 / preset.frame_dt_s
    return tuple(float(v) for v in np.geomspace(min(LOW_HZ, top / 20.0), top, LIVE_FREQS))


def pinned_preset(runner: Any) -> Preset | None:
    """The pinned reference's preset as it last ran (its latest change), None if none."""
    pin = getattr(runner, "pinned", None)
    if pin is None:
        return None
    return pin.snapshots[-1][1] if pin.snapshots else pin.start


def _unwrap(phase: list[float]) -> np.ndarray:
    p = np.asarray(phase, dtype=float)
    ok = np.isfinite(p)
    if ok.any():
        p[ok] = np.degrees(np.unwrap(np.radians(p[ok])))
    return p


def chart_data(result: BodeLiveResult, discretisation: str | None
               ) -> tuple[list[str], tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """(series labels, gain data, phase data) for uPlot: one x (Hz, the union of every curve's
    frequencies) and one column per curve, NaN where a curve has no point."""
    curves: list[tuple[str, Curve]] = []
    if result.measured is not None:
        curves.append(("on screen, measured", result.measured))
    if result.pinned is not None:
        curves.append(("pinned, measured", result.pinned))
    for disc, c in result.analytic.items():
        mark = " (on screen)" if disc == discretisation else ""
        curves.append((f"analytic {disc}{mark}", c))
    x = np.unique(np.concatenate([np.asarray(c.freqs_hz, dtype=float) for _, c in curves]))
    gains, phases = [x], [x]
    for _, c in curves:
        at = np.searchsorted(x, np.asarray(c.freqs_hz, dtype=float))
        g = np.full(len(x), np.nan)
        p = np.full(len(x), np.nan)
        g[at] = c.gain_db
        p[at] = _unwrap(c.phase_deg)
        gains.append(g)
        phases.append(p)
    return [name for name, _ in curves], tuple(gains), tuple(phases)


def _series(labels: list[str]) -> tuple[dict, ...]:
    """The on-screen curve solid with points, the pinned one dashed, the analytic ones thin
    (the on-screen observer's solid, the other dotted)."""
    out: list[dict] = [{"label": "f [Hz]"}]
    for name in labels:
        s: dict[str, Any] = {"label": name, "spanGaps": True, "width": 1.6}
        if name.startswith("on screen"):
            s.update(stroke=NOW_COLOR, points={"show": True, "size": 5})
        elif name.startswith("pinned"):
            s.update(stroke=PIN_COLOR, dash=[6.0, 4.0], points={"show": True, "size": 4})
        else:
            s.update(stroke=ANALYTIC_COLORS[name.split()[1]], points={"show": False})
            if "on screen" not in name:
                s.update(width=1.1, dash=[2.0, 3.0])
        out.append(s)
    return tuple(out)


def _axes(ylabel: str) -> tuple[dict, ...]:
    return ({"label": "frequency (Hz)", "scale": "x"}, {"label": ylabel})


_SCALES = {"x": {"time": False, "distr": 3, "log": 10}}


class BodePanel:
    """The folder's controls, the gain and phase charts and the state line."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, runner: Any,
                 enabled: bool = True):
        self.gui, self.editor, self.runner = gui, editor, runner
        self.enabled = gui.add_checkbox(
            "Live Bode", enabled,
            hint="re-measure the frequency response below in the background after every change "
                 "(a worker process: the live run does not wait for it)")
        self.input = gui.add_dropdown(
            "Bode input", INPUTS, initial_value="reference",
            hint="reference: the target on a sine (gain px/px); disturbance: a velocity sine on "
                 "the hand (gain px per mm/s)")
        self.amplitude = gui.add_number(
            "Bode amplitude", DEFAULT_AMPLITUDE["reference"], min=1e-3,
            hint="the sine's amplitude: px for the reference, mm/s for the disturbance")
        self.axis = gui.add_dropdown("Bode axis", ("x", "y"), initial_value="x",
                                     hint="the image axis driven and measured")
        self.gain_plot: viser.GuiUplotHandle | None = None
        self.phase_plot: viser.GuiUplotHandle | None = None
        self._folder = gui.add_folder("Bode charts", expand_by_default=True)
        self.state = gui.add_markdown("Bode: off" if not enabled else "Bode: **updating…**")
        self.result: BodeLiveResult | None = None
        self.shown_labels: list[str] = []
        self._signature: tuple = ()
        self.problem = ""
        self._pinned: Preset | None = None
        self._pin_seen: Any = None
        self.live = LiveBode(self._show, self._error)
        editor.add_listener(lambda p: self.request(p))
        self.input.on_update(self._input_changed)
        for handle in (self.amplitude, self.axis, self.enabled):
            handle.on_update(lambda e: self._control_changed(e.client))

    # -- requests ---------------------------------------------------------------------------------
    def bode_request(self, preset: Preset | None = None) -> BodeRequest:
        """The live sweep of ``preset`` (default: on screen) under the controls."""
        preset = preset or self.editor.preset
        return BodeRequest(str(self.input.value), str(self.axis.value),
                           (float(self.amplitude.value),), live_freqs(preset), LIVE_SETTLE_S,
                           LIVE_PERIODS)

    def request(self, preset: Preset | None = None) -> int | None:
        """Ask for the curves of ``preset`` (default: on screen) beside the pinned run's; the
        request id, None when off or refused (the state line says why)."""
        if not self.enabled.value:
            return None
        preset = preset or self.editor.preset
        req = self.bode_request(preset)
        self._pinned = pinned_preset(self.runner)
        try:
            check_request(preset, req, "Bode", MAX_LIVE_STEPS)
        except PresetError as exc:
            self.live.cancel()
            self.problem = "; ".join(gui_lines(exc, {"amplitude_px": "Bode amplitude",
                                                     "amplitude_mm_s": "Bode amplitude"},
                                               "`handeye-dashboard bode` runs a larger one"))
            self.state.content = f"Bode: **not computed**: {self.problem}"
            return None
        self.problem = ""
        rid = self.live.submit_bode(preset, self._pinned, req, MAX_LIVE_STEPS)
        shown = self.live.shown_id == rid  # the same request as the one shown: nothing new
        self.state.content = self._line("**up to date**" if shown else "**updating…**")
        return rid

    def tick(self) -> None:
        """(render loop) A pin or unpin since the last look asks for the curves again."""
        pin = getattr(self.runner, "pinned", None)
        if pin is not self._pin_seen:
            self._pin_seen = pin
            self.request()

    def _input_changed(self, event: viser.GuiEvent) -> None:
        with self.editor.syncing():  # the amplitude's own callback would ask a second time
            self.amplitude.value = DEFAULT_AMPLITUDE[str(self.input.value)]
        self._control_changed(event.client)

    def _control_changed(self, client: Any) -> None:
        if self.editor.is_syncing():
            return
        if not self.enabled.value:
            self.live.cancel()
            self.state.content = "Bode: off"
            return
        if self.request() is None and self.problem:
            notify(client, "Bode refused", self.problem, ok=False)

    # -- results ----------------------------------------------------------------------------------
    def _line(self, state: str) -> str:
        r = self.result
        if r is None:
            return f"Bode: {state}"
        if r.problem:
            return f"Bode: {state} · {r.problem}"
        req = self.bode_request()
        f = req.freqs_hz
        unit = UNITS[req.input].replace("_", "/")
        pinned = " · pinned run beside it" if r.pinned is not None else ""
        return (f"Bode: {state} · {req.input} → image {req.axis}, {req.amplitudes[0]:g} {unit}, "
                f"{r.compute_s:.2f} s{pinned} · `bode PRESET --input {req.input} --axis "
                f"{req.axis} --freqs {f[0]:.3g}:{f[-1]:.3g}:{len(f)} --settle-s "
                f"{req.settle_s:g} --periods {req.periods}` gives the same")

    def _show(self, r: BodeLiveResult) -> None:
        if not self.enabled.value:
            return
        self.result = r
        if not r.problem:
            self._draw(r)
        self.state.content = self._line("**up to date**" if self.live.up_to_date
                                        else "**updating…**")

    def _draw(self, r: BodeLiveResult) -> None:
        c = self.editor.preset.controller
        labels, gains, phases = chart_data(r, c.ladrc.discretisation if c.kind == "ladrc"
                                           else None)
        req_input, axis = str(self.input.value), str(self.axis.value)
        unit = GAIN_UNITS[req_input]
        gain_label = "gain (dB)"  # re 1 px/px or 1 px/(mm/s): the title says which
        signature = (tuple(labels), req_input, axis)
        if self.gain_plot is not None and signature == self._signature:
            self.gain_plot.data, self.phase_plot.data = gains, phases
            return
        old = (self.gain_plot, self.phase_plot)
        with self._folder:
            self.gain_plot = self.gui.add_uplot(
                gains, _series(labels), scales=_SCALES, axes=_axes(gain_label), aspect=1.6,
                title=f"Gain, {req_input} → image {axis} (dB re 1 {unit})")
            self.phase_plot = self.gui.add_uplot(
                phases, _series(labels), scales=_SCALES, axes=_axes("phase (deg)"), aspect=1.6,
                title=f"Phase, {req_input} → image {axis} (deg)")
        self.shown_labels, self._signature = labels, signature
        for h in old:
            if h is not None:
                h.remove()

    def _error(self, text: str) -> None:
        self.state.content = f"Bode: **failed**: {text}"

    def close(self) -> None:
        self.live.close()


__all__ = ["BodePanel", "chart_data", "live_freqs", "pinned_preset"]
