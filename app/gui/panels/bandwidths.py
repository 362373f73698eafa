"""The observer's and the controller's bandwidths, read-only beside the gains: the LADRC's ω_o
and ω_c, or the ADRC's equivalents at stated error amplitudes (handeye_core.frequency.bandwidths:
the describing function of each fal())."""

from __future__ import annotations

from handeye_core.frequency import bandwidths
from handeye_core.params import Preset

#: The error amplitudes (px) the ADRC's equivalents are shown at.
ADRC_AMPLITUDES_PX: tuple[float, ...] = (1.0, 10.0)
EULER_LIMIT_OMEGA_O_H = 0.82  # docs/analysis.md: the euler LADRC loop is unstable from about here


def bandwidths_markdown(preset: Preset) -> str:
    """The bandwidths as a small table, or a line saying the law has no observer."""
    kind = preset.controller.kind
    if kind == "ladrc":
        b = bandwidths(preset)
        assert b is not None
        rows = [f"| {ax} | {d['omega_o_rad_s']:.4g} | {d['omega_c_rad_s']:.4g} | "
                f"{d['omega_o_h']:.3g} |" for ax, d in b.items()]
        disc = preset.controller.ladrc.discretisation
        note = (f" The euler observer's loop goes unstable near ω_o·h ≈ "
                f"{EULER_LIMIT_OMEGA_O_H:g}." if disc == "euler" else "")
        return ("**Bandwidths** (LADRC, its gains; h the substep):\n\n"
                "| axis | ω_o rad/s | ω_c rad/s | ω_o·h |\n|---|---|---|---|\n"
                + "\n".join(rows) + f"\n\n{disc} observer.{note}")
    if kind == "adrc":
        rows = []
        for amp in ADRC_AMPLITUDES_PX:
            b = bandwidths(preset, amp)
            assert b is not None
            rows += [f"| {ax} | {amp:g} | {d['omega_o_rad_s']:.3g} | {d['zeta_o']:.2g} | "
                     f"{d['omega_c_rad_s']:.3g} |" for ax, d in b.items()]
        return ("**Bandwidths** (ADRC equivalents at an error amplitude |e|, from the "
                "describing function N(A) of each fal(): ω_o = √(b₂N₂), ζ_o = b₁N₁/(2ω_o), "
                "ω_c = |Ĵ|k₀N):\n\n"
                "| axis | \\|e\\| px | ω_o rad/s | ζ_o | ω_c rad/s |\n|---|---|---|---|---|\n"
                + "\n".join(rows))
    return f"**Bandwidths**: none ({kind} has no observer)."
