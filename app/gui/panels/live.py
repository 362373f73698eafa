"""Live outputs: the image-plane view, the metrics readout and the two uPlot charts.

The charts are the paper's Figs. 3 and 4: image error e = p - p* per axis and the control u per
axis against time, over a sliding window. They get rows already decimated by the runner, so one
update is a few thousand floats. A comparison run (RunView.ghost) adds two dashed series to each
chart and a column to the metrics table; without one those series are hidden.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from handeye_core.trace import INDEX

from handeye_core.live_metrics import LiveSummary
from app.gui.widgets import image_view, scene
from app.runtime.runner import RunView

X_COLOR, Y_COLOR = "#1f77b4", "#d62728"
_T, _PX, _PY = INDEX["t"], INDEX["p_x"], INDEX["p_y"]
_RX, _RY, _UX, _UY = INDEX["p_ref_x"], INDEX["p_ref_y"], INDEX["u_x"], INDEX["u_y"]


GHOST_X_COLOR, GHOST_Y_COLOR = "#7fb2d9", "#ea9393"  # faded x / y for the comparison run
_DASH = (6.0, 4.0)


def _series(unit: str, ghost: str | None = None) -> tuple[dict, ...]:
    """Live x, y and the comparison run's x, y (dashed; hidden when ``ghost`` is None)."""
    name = ghost or "compare"
    return ({"label": "t [s]"},
            {"label": f"x [{unit}]", "stroke": X_COLOR, "width": 1.5},
            {"label": f"y [{unit}]", "stroke": Y_COLOR, "width": 1.5},
            {"label": f"{name} x", "stroke": GHOST_X_COLOR, "width": 1.2, "dash": _DASH,
             "show": ghost is not None},
            {"label": f"{name} y", "stroke": GHOST_Y_COLOR, "width": 1.2, "dash": _DASH,
             "show": ghost is not None})


def _fmt(v: float | None, unit: str = "", digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}g} {unit}".strip()


_PAIRS = (("steady RMS error", "steady_rms_px", "px"), ("steady max error", "steady_max_px", "px"),
          ("effort RMS u", "effort_rms_mm_s", "mm/s"), ("chatter of u", "chatter_mm_s2", "mm/s²"))


def _state(status: str, reason: str) -> str:
    return "**diverged**" if status == "diverged" else ("running" if status == "running" else status)


def metrics_markdown(m: LiveSummary, view: RunView) -> str:
    """The metrics readout: one table, a column per run (live, then the comparison run)."""
    if view.status == "diverged":
        head = f"**Diverged** at t = {view.t:.2f} s — {view.reason}"
    else:
        head = (f"**t = {m.t_s:.1f} s** · catch-up "
                f"{_fmt(m.catch_up_s, 's') if m.catch_up_s is not None else 'not yet'} · "
                f"not diverged")
    runs: list[tuple[str, LiveSummary, str, str]] = [
        (f"live ({view.preset.controller.kind})", m, view.status, view.reason)]
    g = view.ghost
    if g is not None:
        runs.append((f"{g.name} ({g.preset.controller.kind})", g.metrics, g.status, g.reason))
    lines = ["| metric | " + " | ".join(name for name, *_ in runs) + " | unit |",
             "|---|" + "---|" * len(runs) + "---|"]
    if g is not None:
        lines.append("| state | " + " | ".join(_state(s, r) for _, _, s, r in runs) + " | |")
    lines.append("| catch-up | " + " | ".join(
        _fmt(r.catch_up_s) if r.catch_up_s is not None else "not yet" for _, r, *_ in runs)
        + " | s |")
    if view.preset.scenario.kind == "steps":  # the step task's own metrics
        lines.append("| reached at | " + " | ".join(
            _fmt(r.t_s) if s == "reached" else "not yet" for _, r, s, _ in runs) + " | s |")
    lines.append("| error now | " + " | ".join(_fmt(r.final_error_px) for _, r, *_ in runs)
                 + " | px |")
    for label, attr, unit in _PAIRS:  # "x / y" in one cell keeps the table short
        cells = " | ".join(f"{_fmt(getattr(r, attr)[0])} / {_fmt(getattr(r, attr)[1])}"
                           for _, r, *_ in runs)
        lines.append(f"| {label} x / y | {cells} | {unit} |")
    settle = view.preset.metrics.settle_s
    note = ""
    if g is not None and g.status == "diverged":
        note = f"\n\n{g.name} diverged: {g.reason}"
    return (f"{head}\n\n" + "\n".join(lines) + f"{note}\n\n"
            f"Steady = t ≥ {settle:g} s; catch-up = both |e| < {view.preset.metrics.catch_px:g} px.")


def _swatch(rgb: tuple[int, int, int], symbol: str = "■") -> str:
    return f'<span style="color: rgb{tuple(rgb)}; font-size: 1.2em">{symbol}</span>'


#: What each colour means, in the image view and in the 3D scene (the same colours in both).
LEGEND = (
    f"{_swatch(scene.HAND_COLOR, '●')} hand (cyan ball in 3D) · "
    f"{_swatch(scene.TARGET_COLOR, '○')} target (orange ring in 3D) · "
    f"{_swatch(image_view.ERROR, '―')} error e · "
    f"{_swatch(scene.GHOST_COLOR, '●')} compared run · "
    f"{_swatch(scene.ARM_COLOR)} arm (pale and thin: point kinematics, an IK pose; red: out of "
    f"reach) · ◹ camera frustum with the live image (drag its gizmo)")


class LivePanel:
    """Image-plane view, metrics and charts (built inside the caller's container)."""

    def __init__(self, gui: viser.GuiApi, image: np.ndarray, container: Any = None):
        self.image = gui.add_image(image, label="Image plane (target ring, hand disc, error red)",
                                   format="jpeg", jpeg_quality=85)
        self.legend = gui.add_markdown(LEGEND)
        self.metrics = gui.add_markdown("")
        self._gui, self._container = gui, container
        self._ghost_name: str | None = None
        self.error_plot, self.u_plot = self._add_plots(None)

    def _add_plots(self, ghost: str | None, orders: tuple[float | None, float | None] = (None, None)
                   ) -> tuple[Any, Any]:
        """The two charts, their dashed series shown and named for ``ghost`` (None: hidden)."""
        empty = np.zeros(2)
        scales = {"x": {"time": False}}
        gui = self._gui
        e = gui.add_uplot((empty,) * 5, _series("px", ghost), scales=scales, aspect=2.0,
                          title="Image error e = p − p* (Fig. 3; dashed: compared)",
                          order=orders[0])
        u = gui.add_uplot((empty,) * 5, _series("mm/s", ghost), scales=scales, aspect=2.0,
                          title="Control u (Fig. 4; dashed: compared)", order=orders[1])
        return e, u

    def _rebuild_plots(self, ghost: str | None) -> None:
        """New charts in place of the old ones: changing a live chart's series left its x range
        stuck in the browser (viser 1.1.1), a fresh chart scales like at start."""
        old = (self.error_plot, self.u_plot)
        orders = (old[0].order, old[1].order)
        if self._container is not None:
            with self._container:
                self.error_plot, self.u_plot = self._add_plots(ghost, orders)
        else:
            self.error_plot, self.u_plot = self._add_plots(ghost, orders)
        for h in old:
            h.remove()

    def update_image(self, image: np.ndarray) -> None:
        self.image.image = image

    def update(self, view: RunView) -> None:
        """New metrics and chart data from ``view`` (rows decimated by the runner)."""
        self.metrics.content = metrics_markdown(view.metrics, view)
        rows = view.rows
        if len(rows) < 2:
            rows = np.zeros((2, len(INDEX)))
        t = rows[:, _T]
        ex, ey = rows[:, _PX] - rows[:, _RX], rows[:, _PY] - rows[:, _RY]
        ux, uy = rows[:, _UX], rows[:, _UY]
        g = view.ghost
        name = None if g is None else g.name
        if g is not None and len(g.rows) >= 1:
            gr = g.rows
            # On the live time axis (lockstep: the same samples; a diverged ghost ends early,
            # and after its end it holds its last value rather than sending NaN to uPlot).
            gt = gr[:, _T]
            gex = np.interp(t, gt, gr[:, _PX] - gr[:, _RX])
            gey = np.interp(t, gt, gr[:, _PY] - gr[:, _RY])
            gux, guy = np.interp(t, gt, gr[:, _UX]), np.interp(t, gt, gr[:, _UY])
        else:  # hidden series; finite data keeps uPlot's autoscale sane
            gex, gey, gux, guy = ex, ey, ux, uy
        self.error_plot.data = (t, ex, ey, gex, gey)
        self.u_plot.data = (t, ux, uy, gux, guy)
        if name != self._ghost_name:  # show / hide (and name) the dashed series
            self._ghost_name = name
            self._rebuild_plots(name)
        self.error_plot.data = (t, ex, ey, gex, gey)
        self.u_plot.data = (t, ux, uy, gux, guy)
