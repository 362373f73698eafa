"""Live outputs: the image-plane view, the metrics readout and the two uPlot charts.

The charts are the paper's Figs. 3 and 4: image error e = p - p* per axis and the control u per
axis against time, over a sliding window. They get rows already decimated by the runner, so one
update is a few thousand floats.
"""

from __future__ import annotations

import numpy as np
import viser

from handeye_core.trace import INDEX

from .live_metrics import LiveSummary
from .runner import RunView

X_COLOR, Y_COLOR = "#1f77b4", "#d62728"
_T, _PX, _PY = INDEX["t"], INDEX["p_x"], INDEX["p_y"]
_RX, _RY, _UX, _UY = INDEX["p_ref_x"], INDEX["p_ref_y"], INDEX["u_x"], INDEX["u_y"]


def _series(unit: str) -> tuple[dict, ...]:
    return ({"label": "t [s]"},
            {"label": f"x [{unit}]", "stroke": X_COLOR, "width": 1.5},
            {"label": f"y [{unit}]", "stroke": Y_COLOR, "width": 1.5})


def _fmt(v: float | None, unit: str = "", digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}g} {unit}".strip()


def metrics_markdown(m: LiveSummary, view: RunView) -> str:
    """The metrics readout as a small markdown table."""
    if view.status == "diverged":
        head = f"**Diverged** at t = {view.t:.2f} s — {view.reason}"
    else:
        head = (f"**t = {m.t_s:.1f} s** · catch-up "
                f"{_fmt(m.catch_up_s, 's') if m.catch_up_s is not None else 'not yet'} · "
                f"not diverged")
    rows = [
        ("steady RMS error", m.steady_rms_px, "px"),
        ("steady max error", m.steady_max_px, "px"),
        ("effort RMS u", m.effort_rms_mm_s, "mm/s"),
        ("chatter of u", m.chatter_mm_s2, "mm/s²"),
    ]
    table = "\n".join(f"| {name} | {_fmt(x)} | {_fmt(y)} | {unit} |" for name, (x, y), unit in rows)
    settle = view.preset.metrics.settle_s
    return (f"{head}\n\n| metric | x | y | unit |\n|---|---|---|---|\n{table}\n\n"
            f"Steady = t ≥ {settle:g} s; catch-up = both |e| < {view.preset.metrics.catch_px:g} px.")


class LivePanel:
    """Image-plane view, metrics and charts (built inside the caller's container)."""

    def __init__(self, gui: viser.GuiApi, image: np.ndarray):
        self.image = gui.add_image(image, label="Image plane (target ring, hand disc, error red)",
                                   format="jpeg", jpeg_quality=85)
        self.metrics = gui.add_markdown("")
        empty = np.zeros(2)
        scales = {"x": {"time": False}}
        self.error_plot = gui.add_uplot(
            (empty, empty, empty), _series("px"), title="Image error e = p − p* (Fig. 3)",
            scales=scales, aspect=2.0)
        self.u_plot = gui.add_uplot(
            (empty, empty, empty), _series("mm/s"), title="Control u (Fig. 4)",
            scales=scales, aspect=2.0)

    def update_image(self, image: np.ndarray) -> None:
        self.image.image = image

    def update(self, view: RunView) -> None:
        """New metrics and chart data from ``view`` (rows decimated by the runner)."""
        self.metrics.content = metrics_markdown(view.metrics, view)
        rows = view.rows
        if len(rows) < 2:
            rows = np.zeros((2, len(INDEX)))
        t = rows[:, _T]
        self.error_plot.data = (t, rows[:, _PX] - rows[:, _RX], rows[:, _PY] - rows[:, _RY])
        self.u_plot.data = (t, rows[:, _UX], rows[:, _UY])
