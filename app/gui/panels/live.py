"""Live outputs: the image-plane view, the metrics readout, the response charts and the reference.

The charts are the paper's Figs. 3 and 4: image error e = p - p* per axis and the control u per
axis against time, over a sliding window, plus a "Full run" pair over the whole run (decimated by
the runner, zoom by dragging a range, double-click to reset). They get rows already decimated by
the runner, so one update is a few thousand floats.

Response analysis, as MATLAB's PID Tuner does it:

- "Pin response" keeps the current run as a dashed reference ("pinned"); "Apply and restart"
  restarts at t = 0 with the gains now set, and the runner re-runs the pinned run beside it in
  lockstep (same seed: the same response point for point). Charts, metrics table and image view
  show it until "Unpin".
- Every live change of the run (:class:`~handeye_core.session.AppliedChange`) is a thin grey
  vertical line on the charts. Hovering a chart shows, in its legend, the value in effect at the
  cursor of the (up to three) keys changed last; the list under the charts names the latest
  changes.
- The metrics table has a "since t = ..." column: the metrics of the rows after the last change.

uPlot in viser 1.1.1 takes data and options, not JavaScript hooks, so the markers are data: one
series on its own fixed 0..1 scale that sits below the plot (clipped) except at a change, where
it rises through the whole plot; three extra x samples per change carry it. The other series are
interpolated at those samples, so their lines do not change.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import viser

from handeye_core.trace import INDEX

from app.gui.panels.metrics_table import metrics_markdown  # noqa: F401  (the table's home)
from app.gui.widgets import image_view, scene, ur5
from app.gui.widgets.charts import scales, series, short_key
from app.gui.widgets.pan import PAN_BUTTONS, PanRange
from app.runtime.runner import RunView
from handeye_core.session import AppliedChange

_T, _PX, _PY = INDEX["t"], INDEX["p_x"], INDEX["p_y"]
_MX, _MY = INDEX["pm_x"], INDEX["pm_y"]
_RX, _RY, _UX, _UY = INDEX["p_ref_x"], INDEX["p_ref_y"], INDEX["u_x"], INDEX["u_y"]
HOVER_KEYS = 3  # keys whose value in effect the legend shows at the cursor
MAX_MARKERS = 60  # change lines drawn per chart (the newest)
FULL_POINTS = 1000  # points per series of the full-run charts
FULL_PERIOD_S = 1.0  # the full-run charts are resent at most this often (and only if they grew)
LIST_CHANGES = 4  # changes listed under the charts
SPANS = ("whole run", "5 s", "10 s", "20 s", "30 s")  # what the full-run charts can show


def span_seconds(choice: str) -> float | None:
    """The seconds of a Span choice ("10 s" -> 10.0); None for the whole run."""
    return None if choice == SPANS[0] else float(choice.split()[0])


def _fmt_value(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    return str(v)


def hover_keys(changes: tuple[AppliedChange, ...]) -> tuple[str, ...]:
    """The (up to HOVER_KEYS) numeric keys changed last, newest first."""
    out: list[str] = []
    for c in reversed(changes):
        numeric = isinstance(c.new, (int, float)) and not isinstance(c.new, bool)
        if numeric and c.key not in out:
            out.append(c.key)
            if len(out) == HOVER_KEYS:
                break
    return tuple(out)


def _number(v: object) -> float:
    """A value as a float for the hover series (NaN if it is not a number, e.g. unset)."""
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def value_in_effect(changes: tuple[AppliedChange, ...], key: str, t: np.ndarray) -> np.ndarray:
    """The value of ``key`` in effect at each time ``t`` (a change counts from its t_s on)."""
    mine = [c for c in changes if c.key == key]
    times = np.array([c.t_s for c in mine])
    values = np.array([_number(mine[0].old)] + [_number(c.new) for c in mine])
    return values[np.searchsorted(times, t, side="right")]


def _interp(x: np.ndarray, rows: np.ndarray | None, col: np.ndarray | None, hold: bool
            ) -> np.ndarray:
    """``col`` (sampled at rows' t) at times ``x``; NaN past its end unless ``hold``."""
    if rows is None or len(rows) == 0:
        return np.full(len(x), np.nan)
    t = rows[:, _T]
    out = np.interp(x, t, col)
    if not hold:
        out[(x > t[-1] + 1e-9) | (x < t[0] - 1e-9)] = np.nan
    return out


def chart_arrays(rows: np.ndarray, view: RunView, compared_rows: np.ndarray | None,
                 ref_rows: np.ndarray | None, keys: tuple[str, ...], window_s: float
                 ) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """(error chart data, control chart data) over the t span of ``rows``, markers included."""
    if len(rows) >= 2:
        t = rows[:, _T]
    else:  # nothing run yet (start, Load, Reset): a clean axis from 0, not the old run's
        t = np.array([0.0, window_s])
        rows = None
    lo, hi = float(t[0]), float(t[-1])
    marks = np.unique([c.t_s for c in view.changes if lo <= c.t_s <= hi])[-MAX_MARKERS:]
    x = np.concatenate([t, np.repeat(marks, 3)])
    order = np.argsort(x, kind="stable")
    x = x[order]
    comb = np.concatenate([np.full(len(t), -1.0), np.tile([-1.0, 2.0, -1.0], len(marks))])[order]
    extra = tuple(value_in_effect(view.changes, k, x) for k in keys)

    def cols(r: np.ndarray | None, hold: bool) -> tuple[np.ndarray, ...]:
        if r is None:
            return (np.full(len(x), np.nan),) * 4
        return (_interp(x, r, r[:, _PX] - r[:, _RX], hold),
                _interp(x, r, r[:, _PY] - r[:, _RY], hold),
                _interp(x, r, r[:, _UX], hold), _interp(x, r, r[:, _UY], hold))

    live = cols(rows, True) if rows is not None else (np.zeros(len(x)),) * 4
    e, u = [x, live[0], live[1]], [x, live[2], live[3]]
    for r, hold in ((compared_rows, True), (ref_rows, False)):  # in the order of series()
        if r is not None:
            c = cols(r, hold)
            e += c[:2]
            u += c[2:]
    return (*e, comb, *extra), (*u, comb, *extra)


def decimate(rows: np.ndarray | None, n: int = FULL_POINTS) -> np.ndarray | None:
    """Every k-th row so that at most about ``n`` remain (the last row always kept)."""
    if rows is None or len(rows) <= n:
        return rows
    step = int(math.ceil(len(rows) / n))
    idx = np.arange(0, len(rows), step)
    if idx[-1] != len(rows) - 1:
        idx = np.append(idx, len(rows) - 1)
    return rows[idx]


def reference_markdown(view: RunView) -> str:
    """One line on the pinned reference, and the latest changes of the live run."""
    ref = view.reference
    if ref is None:
        text = ("No reference. **Pin response** keeps this run as a dashed reference; **Apply "
                "and restart** reruns from t = 0 with the gains now set, beside it.")
    elif ref.rerun:
        text = (f"Reference (dotted): the run pinned at {ref.t_pinned:.1f} s, re-run from t = 0 "
                f"in lockstep ({len(ref.changes)} change(s) replayed at their frames). "
                "**Unpin** drops it.")
    else:
        text = (f"Reference (dotted): this run up to {ref.t_pinned:.1f} s. **Apply and "
                "restart** reruns both from t = 0; **Unpin** drops it.")
    if view.changes:
        latest = "; ".join(f"{c.t_s:.2f} s: {short_key(c.key)} {_fmt_value(c.old)} → "
                           f"{_fmt_value(c.new)}" for c in view.changes[-LIST_CHANGES:][::-1])
        text += f"\n\nChanges (grey lines; newest first): {latest}"
    return text


def _swatch(rgb: tuple[int, int, int], symbol: str = "■") -> str:
    return f'<span style="color: rgb{tuple(rgb)}; font-size: 1.2em">{symbol}</span>'


def legend_markdown(kinematics: str = "point", measure: str = "projection",
                    compared: bool = False, reached: bool = True) -> str:
    """What each colour means, in the image view and in the 3D scene (the same colours in both),
    for what is drawn: the robot's kinematics, the measurement, a compared run, an arm pose short
    of the hand."""
    arm = {"point": "point kinematics: the pose its IK finds for the hand",
           "arm": "its joint angles, resolved rate", "mujoco": "its joint angles, MuJoCo dynamics"}
    items = [
        f"{_swatch(scene.HAND_COLOR, '●')} hand (cyan ball in 3D, at the arm's flange) and its "
        f"trail",
        f"{_swatch(scene.TARGET_COLOR, '○')} target (orange ring in 3D: where the hand must be, "
        f"on its plane of motion, for the camera to see it on target) and its trail",
        f"{_swatch(image_view.ERROR, '―')} error e",
    ]
    if compared:
        items.append(f"{_swatch(scene.COMPARED_COLOR, '●')} compared run (dashed trail)")
    items.append(f"{_swatch(ur5.SILVER)}{_swatch(ur5.UR_BLUE)} UR5 arm ({arm[kinematics]})")
    if not reached:
        items.append(f"{_swatch(ur5.OUT_OF_REACH)} **out of reach**: red joints, and a red line "
                     f"from the flange to the hand")
    items.append(f"{_swatch(scene.FRUSTUM_COLOR, '◹')} camera frustum with the live image (drag "
                 f"its gizmo to move the camera)")
    items.append(f"{_swatch(scene.FLOOR_COLOR)} floor at the arm's base, or under the task where "
                 f"it goes lower (the base then on a {_swatch(scene.PEDESTAL_COLOR)} pedestal), "
                 f"grid 0.1 m (lines every 0.5 m)")
    if measure == "image":
        items.append(f"image mode: the rendered frame behind, the hand's true projection as a "
                     f"ring, {_swatch(image_view.DETECTION, '+')} the detection, "
                     f"{_swatch(image_view.LOST, '●')} lost frames")
    return " · ".join(items)


#: The legend of the default preset's first view (point kinematics, projection, nothing compared).
LEGEND = legend_markdown()


class LivePanel:
    """Image-plane view, metrics, reference controls and charts (in the caller's container)."""

    def __init__(self, gui: viser.GuiApi, image: np.ndarray, container: Any = None,
                 runner: Any = None, window_s: float = 20.0):
        self.runner, self.window_s = runner, window_s
        self.image = gui.add_image(image, label="Image plane (target ring, hand disc, error red)",
                                   format="jpeg", jpeg_quality=85)
        self.legend = gui.add_markdown(LEGEND)
        self._legend_key: tuple = ("point", "projection", False, True)
        self.metrics = gui.add_markdown("")
        # No hint: its tooltip stayed open after a click, over the metrics table above. The line
        # under the buttons (reference_markdown) says what each does.
        self.reference = gui.add_button_group(
            "Reference", ("Pin response", "Apply and restart", "Unpin"))
        self.reference.on_click(self._on_reference)
        self.reference_text = gui.add_markdown("")
        self._gui, self._container = gui, container
        self._signature: tuple = (None, False, ())
        self.error_plot, self.u_plot = self._add_plots(self._signature)
        self.full_folder = gui.add_folder("Full run (drag to zoom, double-click to reset)",
                                          expand_by_default=False)
        with self.full_folder:
            # Pan: uPlot in viser 1.1.1 has no hooks, so the shown range is chosen here and only
            # its rows are sent (the drag-zoom works inside it).
            self.full_span = gui.add_dropdown(
                "Span", SPANS, initial_value=SPANS[0],
                hint="how much of the run the two charts below show")
            # Shown once a span is chosen (a button group cannot be disabled in viser 1.1.1).
            self.full_start = gui.add_slider("From t (s)", 0.0, 60.0, 0.1, 0.0,
                                             hint="where the shown span starts", visible=False)
            self.full_pan = gui.add_button_group("Pan", PAN_BUTTONS, visible=False)
            self.full_error, self.full_u = self._add_plots(self._signature, full=True)
        self.full_span.on_update(self._on_span)
        self.full_start.on_update(self._on_start)
        self.full_pan.on_click(self._on_pan)
        self.pan = PanRange()  # shared with the callbacks above: its own lock
        self._full_signature = self._signature
        self._full_sent: tuple | None = None
        self._full_wall = -math.inf

    # -- full-run pan (callbacks publish the range; the render thread draws it) ---------------
    def _on_span(self, _event: viser.GuiEvent) -> None:
        span = span_seconds(str(self.full_span.value))
        self.full_start.visible = self.full_pan.visible = span is not None
        self.pan.set_span(span)  # redrawn at the next frame, even paused

    def _on_start(self, _event: viser.GuiEvent) -> None:
        self.pan.set_start(float(self.full_start.value))

    def _on_pan(self, event: viser.GuiEvent) -> None:
        with self.pan.lock:  # the new start and the slider showing it, as one step
            start = self.pan.pan(event.target.value, float(self.full_start.max))
            if start is not None:
                self.full_start.value = start

    @property
    def full_dirty(self) -> bool:
        """A pan waits to be drawn (the render thread draws it at once)."""
        return self.pan.dirty

    def full_range(self, t_end: float) -> tuple[float, float] | None:
        """The shown (lo, hi) of the full-run charts for a run that reached ``t_end`` (None: all)."""
        return self.pan.shown(t_end)

    def _on_reference(self, event: viser.GuiEvent) -> None:
        if self.runner is None:
            return
        action = event.target.value
        if action == "Pin response":
            self.runner.pin()
        elif action == "Apply and restart":
            self.runner.apply_and_restart()
        elif action == "Unpin":
            self.runner.unpin()

    def _add_plots(self, signature: tuple, full: bool = False,
                   orders: tuple[float | None, float | None] = (None, None)) -> tuple[Any, Any]:
        """The two charts for ``signature`` = (comparison name or None, pinned, hover keys)."""
        compared, pinned, keys = signature
        n = 4 + 2 * (compared is not None) + 2 * pinned + len(keys)
        empty = (np.array([0.0, self.window_s]),) + (np.zeros(2),) * (n - 1)
        which = "whole run" if full else f"last {self.window_s:g} s"
        dashed = "; dashed: compared" if compared else ""
        dotted = "; dotted: pinned" if pinned else ""
        gui = self._gui
        e = gui.add_uplot(empty, series("px", compared, pinned, keys), scales=scales(keys),
                          aspect=2.0, order=orders[0],
                          title=f"Image error e = p − p*, {which} (Fig. 3{dashed}{dotted})")
        u = gui.add_uplot(empty, series("mm/s", compared, pinned, keys), scales=scales(keys),
                          aspect=2.0, order=orders[1],
                          title=f"Control u, {which} (Fig. 4{dashed}{dotted})")
        return e, u

    def _rebuild(self, signature: tuple, full: bool) -> None:
        """New charts in place of the old ones: changing a live chart's series left its x range
        stuck in the browser (viser 1.1.1), a fresh chart scales like at start."""
        old = (self.full_error, self.full_u) if full else (self.error_plot, self.u_plot)
        orders = (old[0].order, old[1].order)
        container = self.full_folder if full else self._container
        if container is not None:
            with container:
                new = self._add_plots(signature, full, orders)
        else:
            new = self._add_plots(signature, full, orders)
        if full:
            self.full_error, self.full_u = new
        else:
            self.error_plot, self.u_plot = new
        for h in old:
            h.remove()

    def update_image(self, image: np.ndarray) -> None:
        self.image.image = image

    def update_legend(self, view: RunView, reached: bool) -> None:
        """The legend of what the scene draws for ``view`` (``reached``: the arm's pose reaches
        the hand)."""
        key = (view.preset.robot.kinematics, view.preset.camera.measure, view.compared is not None,
               reached)
        if key != self._legend_key:
            self._legend_key = key
            self.legend.content = legend_markdown(*key)

    def update(self, view: RunView) -> None:
        """New metrics and chart data from ``view`` (rows decimated by the runner)."""
        self.metrics.content = metrics_markdown(view.metrics, view)
        self.reference_text.content = reference_markdown(view)
        g, ref = view.compared, view.reference
        keys = hover_keys(view.changes)
        signature = (None if g is None else g.name, ref is not None, keys)
        if signature != self._signature:  # show / hide / name the extra series
            self._signature = signature
            self._rebuild(signature, full=False)
        e, u = chart_arrays(view.rows, view, None if g is None else g.rows,
                            None if ref is None else ref.rows, keys, self.window_s)
        self.error_plot.data = e
        self.u_plot.data = u
        self._update_full(view, signature)

    def _update_full(self, view: RunView, signature: tuple) -> None:
        """The full-run charts: at most once per FULL_PERIOD_S, and only when they changed (a
        paused run keeps the user's zoom); at once after a pan."""
        hist = view.history if view.history is not None else view.rows
        ref = view.reference
        t_end = float(hist[-1, _T]) if len(hist) else 0.0
        shown = self.full_range(t_end)
        sent = (view.generation, len(hist), t_end, signature,
                None if ref is None else (len(ref.history), ref.rerun), len(view.changes), shown)
        now = time.monotonic()
        panned = self.pan.take_dirty()
        if sent == self._full_sent or (not panned and now - self._full_wall < FULL_PERIOD_S
                                       and sent[0] == (self._full_sent or (None,))[0]):
            return
        self._full_sent, self._full_wall = sent, now
        self.pan.drawn_to(t_end)
        if signature != self._full_signature:
            self._full_signature = signature
            self._rebuild(signature, full=True)
        if self.full_start.max != view.preset.scenario.duration_s:
            self.full_start.max = view.preset.scenario.duration_s
        g = view.compared

        def part(rows: np.ndarray | None) -> np.ndarray | None:
            if rows is None or shown is None:
                return decimate(rows)
            t = rows[:, _T]
            return decimate(rows[(t >= shown[0] - 1e-9) & (t <= shown[1] + 1e-9)])

        e, u = chart_arrays(part(hist), view, None if g is None else part(g.history),
                            None if ref is None else part(ref.history), signature[2],
                            self.window_s if shown is None else shown[1] - shown[0])
        self.full_error.data = e
        self.full_u.data = u
