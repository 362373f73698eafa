"""What the paper publishes, next to what the shipped paper presets reproduce.

Only values the paper states clearly (/work/shared/paper: section 4.1 text and eq. 14, section 4.2
text describing Fig. 5). Each row: what, the published value, the reproduced one, how close.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handeye_core.metrics import Metrics
from handeye_core.trace import Trace

#: Fig. 5 (section 4.2): hand positions at sampling instants 0, 9 and 16, px.
FIG5_HAND = {0: (17.0, 4.0), 9: (71.0, 79.0), 16: (200.0, 207.0)}
FIG5_TARGETS = ((113.0, 108.0), (184.0, 212.0))  # still for samples 0-9, then moved
SEC41_HAND_START, SEC41_TARGET_START = (0.0, 0.0), (0.0, 150.0)
SEC41_NOISE_MAX_PX = 5.0


@dataclass(frozen=True)
class Row:
    section: str
    what: str
    published: str
    reproduced: str
    closeness: str


def _xy(x: float, y: float) -> str:
    return f"({x:.1f}, {y:.1f})"


def section41_rows(trace: Trace, m: Metrics) -> list[Row]:
    """Section 4.1 (paper-simulation): start positions, noise bound, catch-up, x vs y error."""
    rows = []
    hx, hy = trace["p_x"][0], trace["p_y"][0]
    rows.append(Row("4.1", "hand start (px)", _xy(*SEC41_HAND_START), _xy(hx, hy),
                    f"{math.hypot(hx - SEC41_HAND_START[0], hy - SEC41_HAND_START[1]):.2g} px off"))
    tx, ty = trace["p_ref_x"][0], trace["p_ref_y"][0]
    rows.append(Row("4.1", "target start (px), eq. 14", _xy(*SEC41_TARGET_START), _xy(tx, ty),
                    f"{math.hypot(tx - SEC41_TARGET_START[0], ty - SEC41_TARGET_START[1]):.2g} px off"))
    noise = float(np.max(np.abs(np.r_[trace["pm_x"] - trace["p_x"], trace["pm_y"] - trace["p_y"]])))
    rows.append(Row("4.1", "noise magnitude (px)", f"at most {SEC41_NOISE_MAX_PX:g}",
                    f"max {noise:.2f}", "within" if noise <= SEC41_NOISE_MAX_PX + 1e-9 else "exceeds"))
    catch = "never" if m.catch_up_s is None else f"{m.catch_up_s:.2f} s"
    rows.append(Row("4.1", "catch-up (Fig. 2)", "\"catches up quickly\" (no time given)", catch,
                    "qualitative: the paper gives no number"))
    rx, ry = m.steady_rms_px
    if rx is not None and ry is not None:
        verdict = "agrees" if rx > ry else "differs: x is not the larger"
        rows.append(Row("4.1", "steady tracking error x vs y", "x larger, systematically",
                        f"RMS x {rx:.2f} px, y {ry:.2f} px", verdict))
    return rows


def section42_rows(trace: Trace, m: Metrics) -> list[Row]:
    """Section 4.2 (paper-experiment), Fig. 5: the sampled hand positions and the stop."""
    rows = []
    n = len(trace)
    for k, (x, y) in FIG5_HAND.items():
        if k < n:
            px, py = trace["p_x"][k], trace["p_y"][k]
            rows.append(Row("4.2", f"hand at sample {k} (px), Fig. 5", _xy(x, y), _xy(px, py),
                            f"{math.hypot(px - x, py - y):.1f} px off"))
        else:
            rows.append(Row("4.2", f"hand at sample {k} (px), Fig. 5", _xy(x, y),
                            f"run stopped at sample {n - 1}", "not reached"))
    targets = np.unique(np.column_stack([trace["p_ref_x"], trace["p_ref_y"]]), axis=0)
    shown = ", ".join(_xy(*t) for t in targets)
    same = len(targets) == len(FIG5_TARGETS) and all(
        any(np.allclose(t, p) for t in targets) for p in FIG5_TARGETS)
    rows.append(Row("4.2", "target positions (px)", ", ".join(_xy(*t) for t in FIG5_TARGETS),
                    shown, "equal" if same else "differ"))
    moved = np.flatnonzero(np.diff(trace["p_ref_x"]) != 0)
    moved_at = int(moved[0]) + 1 if len(moved) else None
    rows.append(Row("4.2", "target moves at sample", "9", str(moved_at),
                    "equal" if moved_at == 9 else "differs"))
    stop = n - 1
    rows.append(Row("4.2", "stops (error under threshold) at sample", "16",
                    f"{stop} ({m.status})", f"{abs(stop - 16)} sample(s) off"))
    return rows
