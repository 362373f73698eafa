"""The live "Margins" view: the on-screen preset's margins of the nonlinear loop
(handeye_core/margins.py), kept up to date while the gains change.

After every accepted change of the on-screen preset (the editor's listener) the view asks
:class:`~app.runtime.live_margins.LiveMargins` for a new search, which runs in a worker process
after a short quiet time, a newer change superseding an older search; the live run never waits
for it. The search runs the preset for ``metrics.settle_s`` + the folder's steady window (as the
robustness map does), so what it shows is ``margins PRESET --set scenario.duration_s=L`` at that
length L, and the table says so. A search too large, or a preset that does not hold the rule
itself, is said in one line and nothing is shown as margins. After a Load the margins of the
preset before are hidden until the loaded preset's come.

Below the table, from a second worker (so that the margins are not held up): the stability
certificate (handeye_core/certificate.py, at E = the band) beside the measured Ĵ factor range, and
for the LADRC the margins with each observer discretisation side by side.
"""

from __future__ import annotations

import math
from typing import Any

import viser

from handeye_core.margins import DEFAULT_BAND_PX, NAMES, MarginSpec, check
from handeye_core.params import Preset
from handeye_core.presets import PresetError
from handeye_core.sweep import with_values

from app.gui.problems import worded
from app.gui.widgets.notify import notify
from app.runtime.editor import PresetEditor
from app.runtime.live_margins import (CertificateResult, LiveCertificate, LiveMargins,
                                      MarginsResult)

#: Seconds of steady window after metrics.settle_s each run of the search lasts.
DEFAULT_STEADY_S = 5.0
#: Most integration steps of one live search, over its runs at most (the default search of a
#: circle preset, 178 runs of 15 s at 1 ms, is 2.7e6): a longer one would be stale when shown.
MAX_LIVE_STEPS = 20_000_000
#: How each margin reads in the table: its label and unit.
LABELS: dict[str, tuple[str, str]] = {
    "jhat_factor": ("Ĵ factor", "x"), "delay_frames_max": ("delay max", "frames"),
    "noise_sigma_px_max": ("noise σ max", "px"),
    "speed_limit_mm_s_min": ("speed limit min", "mm/s"), "pose_cone_deg": ("pose cone", "deg"),
}


def _num(v: Any) -> str:
    return "–" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)


def margin_row(name: str, d: dict[str, Any]) -> str:
    """One row of the table: the margin, its value, where it fails, and why."""
    label, unit = LABELS[name]
    if d["value"] is None:
        return f"| {label} | n/a | | {d['reason']} |"
    if name == "jhat_factor":
        value = f"{_num(d['value'][0])} – {_num(d['value'][1])}"
        fails = " / ".join("end" if end else _num(out)
                           for out, end in zip(d["outside"], d["to_end"]))
        why = " / ".join(r for r in d["reason"] if r) or "held to the end"
    else:
        value = _num(d["value"])
        fails = "end" if d["to_end"] else _num(d["outside"])
        why = d["reason"] or "held to the search's end"
    return f"| {label} ({unit}) | **{value}** | {fails} | {why} |"


def margins_table(m: dict[str, Any], length_s: float) -> str:
    """The markdown of a search's margins."""
    rows = [margin_row(n, m["details"][n]) for n in NAMES if n in m["details"]]
    return ("| margin | holds to | fails at | why it fails there |\n|---|---|---|---|\n"
            + "\n".join(rows)
            + f"\n\nRuns of {length_s:g} s: `handeye-dashboard margins PRESET --set "
              f"scenario.duration_s={length_s:g}` gives the same.")


def _range(v: Any) -> str:
    return "none" if v is None else f"{_num(v[0])} – {_num(v[1])}"


def certificate_markdown(cert: dict[str, Any], measured: Any) -> str:
    """The certificate beside the measured Ĵ factor range, and what it claims."""
    if cert["kind"] == "none":
        return f"**Certificate**: none ({cert['reason']})"
    e = f" at E = {cert['e_px']:g} px" if cert["e_px"] is not None else ""
    got = (f"Ĵ factor **{_range(cert['jhat_factor'])}**" if cert["jhat_factor"] is not None
           else f"**none** ({cert['reason']})")
    reach = (f"; a start at rest within {cert['reach_px']:.3g} px converges"
             if cert.get("reach_px") is not None else "")
    return (f"**Certificate** ({cert['kind']}){e}: {got} · measured {_range(measured)}  \n"
            f"{cert['claim']}{reach}")


def discretisations_table(own: str, mine: dict[str, Any], other: dict[str, Any]) -> str:
    """The LADRC's margins with each observer discretisation, side by side."""
    cols = [own] + list(other)
    head = "| margin | " + " | ".join(f"{d} (preset)" if d == own else d for d in cols) + " |"
    rows = [head, "|---|" + "---|" * len(cols)]
    for n in NAMES:
        if n not in mine["details"]:
            continue
        cells = []
        for d in cols:
            m = mine if d == own else other[d]
            if isinstance(m, str):
                cells.append(m)
                continue
            v = m[n]
            cells.append(_range(v) if isinstance(v, list) else _num(v))
        rows.append(f"| {LABELS[n][0]} ({LABELS[n][1]}) | " + " | ".join(cells) + " |")
    return "\n".join(rows)


class MarginsPanel:
    """The folder's controls, the margins table and its state line."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, enabled: bool = True):
        self.editor = editor
        self.enabled = gui.add_checkbox(
            "Live margins", enabled,
            hint="recompute the margins below in the background after every change (a worker "
                 "process: the live run does not wait for it)")
        self.band = gui.add_number("Margins band px", DEFAULT_BAND_PX, min=0.01,
                                   hint="a run holds when it finishes, catches up and its "
                                        "worse-axis steady RMS is at most this")
        self.steady = gui.add_number("Margins steady window s", DEFAULT_STEADY_S, min=0.1,
                                     hint="each run of the search lasts metrics.settle_s + this")
        self.table = gui.add_markdown("", visible=False)
        self.cert = gui.add_markdown("", visible=False)
        self.state = gui.add_markdown("Margins: off" if not enabled else
                                      "Margins: **updating…**")
        self.result: MarginsResult | None = None
        self._last: MarginsResult | None = None  # the newest result come in (kept over a Load)
        self.cert_result: CertificateResult | None = None
        self.problem = ""
        self.live = LiveMargins(self._show, self._error)
        self.live_cert = LiveCertificate(self._show_cert, self._error)
        editor.add_listener(lambda p: self.request(p))
        editor.add_load_listener(self._on_load)
        for handle in (self.band, self.steady, self.enabled):
            handle.on_update(lambda e: self._control_changed(e.client))

    # -- requests ---------------------------------------------------------------------------------
    def job(self, preset: Preset | None = None) -> tuple[Preset, MarginSpec]:
        """(the preset with the search's run length, the spec), checked: PresetError naming the
        field when the controls are bad or the search too large."""
        preset = preset or self.editor.preset
        steady, band = float(self.steady.value), float(self.band.value)
        if not steady > 0:
            raise PresetError([f"Margins steady window s: must be > 0 (got {steady:g})"])
        length = preset.metrics.settle_s + steady
        short = with_values(preset, {"scenario.duration_s": length}, "margins")
        spec = MarginSpec(band_px=band)
        try:
            runs, steps = check(short, spec, math.inf, "Margins")
        except PresetError as exc:
            raise worded(exc, {"band_px": "Margins band px"}) from None
        if steps > MAX_LIVE_STEPS:
            raise PresetError([f"Margins: a search of {runs} runs of {length:g} s at most is "
                               f"{steps:.3g} integration steps, over the live limit of "
                               f"{MAX_LIVE_STEPS:.0e}; use a shorter steady window, or "
                               "`handeye-dashboard margins` for a longer search"])
        return short, spec

    def request(self, preset: Preset | None = None) -> int | None:
        """Ask for the margins of ``preset`` (default: on screen); the request id, None when off
        or refused."""
        if not self.enabled.value:
            return None
        try:
            short, spec = self.job(preset)
        except PresetError as exc:
            self.live.cancel()
            self.live_cert.cancel()
            self.problem = "; ".join(exc.problems)
            self.table.visible = False
            self.cert.visible = False
            self.state.content = f"Margins: **not computed**: {self.problem}"
            return None
        self.problem = ""
        rid = self.live.submit_margins(short, spec, MAX_LIVE_STEPS)
        self.live_cert.submit_certificate(preset or self.editor.preset, short, spec,
                                          spec.band_px, MAX_LIVE_STEPS)
        last = self._last
        if last is not None and last.id == rid and self.live.up_to_date:
            self._show(last)  # the same request as the one shown (an echo, a Load of the same)
            return rid
        self.state.content = self._line("**updating…**")
        self._draw_cert()
        return rid

    def _control_changed(self, client: Any) -> None:
        if self.editor.is_syncing():
            return
        if not self.enabled.value:
            self.live.cancel()
            self.live_cert.cancel()
            self.table.visible = False
            self.cert.visible = False
            self.state.content = "Margins: off"
            return
        if self.request() is None and self.problem:
            notify(client, "Margins refused", self.problem, ok=False)

    # -- results ----------------------------------------------------------------------------------
    def _on_load(self, name: str) -> None:
        """The margins of the preset before a Load are not this one's: hidden until this
        one's come (asked for by the change the Load made)."""
        if self.result is None:
            return
        self.result = None
        self.table.visible = False
        if self.enabled.value and not self.problem:
            self.state.content = f"Margins: **updating…** (the margins of **{name}**)"

    def _line(self, state: str) -> str:
        r = self.result
        if r is None:
            return f"Margins: {state}"
        if r.problem:
            return f"Margins: {state} · {r.problem}"
        m = r.margins
        return (f"Margins: {state} · band {m['band_px']:g} px · {m['runs']} runs in "
                f"{m['rounds']} rounds, {r.compute_s:.2f} s")

    def _show(self, r: MarginsResult) -> None:
        if not self.enabled.value:
            return
        self.result = self._last = r
        if r.problem:
            self.table.visible = False
        else:
            self.table.content = margins_table(r.margins, r.length_s)
            self.table.visible = True
        self.state.content = self._line("**up to date**" if self.live.up_to_date
                                        else "**updating…**")
        self._draw_cert()

    def _show_cert(self, r: CertificateResult) -> None:
        if not self.enabled.value:
            return
        self.cert_result = r
        self._draw_cert()

    def _draw_cert(self) -> None:
        """The certificate and (LADRC) the other observer's margins, once both the margins and
        the certificate of the newest request are in; "computing" until then."""
        r, c = self.result, self.cert_result
        if r is None or r.problem or not self.table.visible:
            self.cert.visible = False
            return
        if c is None or not self.live_cert.up_to_date:
            self.cert.content = "**Certificate**: computing…"
        else:
            measured = r.margins.get("jhat_factor")
            text = certificate_markdown(c.certificate, measured)
            if c.other:
                own = self.editor.preset.controller.ladrc.discretisation
                text += "\n\n" + discretisations_table(own, r.margins, c.other)
            self.cert.content = text + f"\n\n({c.compute_s:.1f} s)"
        self.cert.visible = True

    def _error(self, text: str) -> None:
        self.state.content = f"Margins: **failed**: {text}"

    def close(self) -> None:
        self.live.close()
        self.live_cert.close()


__all__ = ["DEFAULT_STEADY_S", "MAX_LIVE_STEPS", "MarginsPanel", "certificate_markdown",
           "discretisations_table", "margins_table"]
