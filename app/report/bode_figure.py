"""The Bode plot of a frequency response (handeye_core.frequency): gain and phase of the measured
curves (one per amplitude) and, for the LADRC, the analytic loop's curve; PNG and SVG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handeye_core.frequency import BodeResult

from app.report.figures import COLOURS, STYLE, WIDTH_IN, _save, plt


def bode_figure(result: BodeResult, out: Path, stem: str = "bode", title: str = "") -> list[Path]:
    """Draw ``result`` into out/STEM.png and out/STEM.svg; return the paths."""
    with plt.rc_context(STYLE):
        fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(WIDTH_IN, 3.6), sharex=True)
        for k, c in enumerate(result.measured):
            colour = COLOURS[k % len(COLOURS)]
            label = f"measured, {c.amplitude_px:g} px"
            ax_g.semilogx(c.freqs_hz, c.gain_db, "o-", ms=2.5, color=colour, label=label)
            ax_p.semilogx(c.freqs_hz, np.unwrap(np.radians(c.phase_deg)) * 180 / np.pi, "o-",
                          ms=2.5, color=colour)
        a = result.analytic_fine or result.analytic
        if a is not None:
            f = np.asarray(a.freqs_hz)
            ax_g.semilogx(f, a.gain_db, "--", color="#000000", label="analytic (LTI)")
            ax_p.semilogx(f, np.unwrap(np.radians(a.phase_deg)) * 180 / np.pi, "--",
                          color="#000000")
        ax_g.set_ylabel("gain (dB)")
        ax_p.set_ylabel("phase (deg)")
        ax_p.set_xlabel("frequency (Hz)")
        for ax in (ax_g, ax_p):
            ax.grid(True, which="both")
        ax_g.legend(loc="lower left")
        r = result.request
        ax_g.set_title(title or f"{r.input} -> image {r.axis}")
        fig.tight_layout()
        return _save(fig, out, stem)
