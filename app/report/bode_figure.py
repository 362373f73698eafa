"""The Bode plot of a frequency response (handeye_core.frequency): gain and phase of the measured
curves (one per amplitude) and, for the LADRC, the analytic loop's curve; several responses (the
euler and the zoh observer) may share one plot, each in its own colours; PNG and SVG."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from handeye_core.frequency import GAIN_UNITS, BodeResult

from app.report.figures import COLOURS, STYLE, WIDTH_IN, _save, plt


def _unwrapped(phase_deg: Sequence[float]) -> np.ndarray:
    return np.unwrap(np.radians(np.asarray(phase_deg, dtype=float))) * 180 / np.pi


def bode_figure(result: BodeResult | Sequence[tuple[str, BodeResult]], out: Path,
                stem: str = "bode", title: str = "") -> list[Path]:
    """Draw ``result`` (or labelled results on one plot) into out/STEM.png and out/STEM.svg;
    return the paths."""
    cases = [("", result)] if isinstance(result, BodeResult) else list(result)
    with plt.rc_context(STYLE):
        fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(WIDTH_IN, 3.6), sharex=True)
        k = 0
        for label, res in cases:
            prefix = f"{label}, " if label else ""
            for c in res.measured:
                colour = COLOURS[k % len(COLOURS)]
                k += 1
                text = f"{prefix}measured, {c.amplitude:g} {c.unit.replace('_', '/')}"
                ax_g.semilogx(c.freqs_hz, c.gain_db, "o-", ms=2.5, color=colour, label=text)
                ax_p.semilogx(c.freqs_hz, _unwrapped(c.phase_deg), "o-", ms=2.5, color=colour)
            a = res.analytic_fine or res.analytic
            if a is not None:
                colour = "#000000" if len(cases) == 1 else COLOURS[(k - 1) % len(COLOURS)]
                style = "--" if len(cases) == 1 else ":"
                ax_g.semilogx(a.freqs_hz, a.gain_db, style, color=colour,
                              label=f"{prefix}analytic (LTI)")
                ax_p.semilogx(a.freqs_hz, _unwrapped(a.phase_deg), style, color=colour)
        r = cases[0][1].request
        unit = GAIN_UNITS[r.input]
        ax_g.set_ylabel("gain (dB)" if unit == "px/px" else f"gain (dB re 1 {unit})")
        ax_p.set_ylabel("phase (deg)")
        ax_p.set_xlabel("frequency (Hz)")
        for ax in (ax_g, ax_p):
            ax.grid(True, which="both")
        ax_g.legend(loc="best", fontsize="small")
        ax_g.set_title(title or f"{r.input} -> image {r.axis}")
        fig.tight_layout()
        return _save(fig, out, stem)
