"""Sweep: one or two keys over a grid, run on the batch engine in the background, as a heat map.

Keys: the ADRC gains (``controller.*.NAME`` sets both axes, or one axis) and the other numeric
fields the batch engine varies per member (noise, robot lag, ...), each with a ``ui`` range in
params.py; the start / stop / log defaults come from that range (:func:`handeye_core.tune.dims_for`).
The grid is parsed by :func:`handeye_core.sweep.parse_grid` and run by
:func:`handeye_core.sweep.sweep` on a snapshot of the on-screen preset, in a :class:`~app.runtime.jobs.Job`
thread with a progress bar and Stop. The result is a heat map (app/heatmap.py; lower is better for
every metric offered) with the current value marked, the best cell outlined and named in text;
"Apply best" writes it through the editor like a slider would.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from handeye_core.batch import MEMBER_FIELDS
from handeye_core.laws import LAWS
from handeye_core.params import Preset
from handeye_core.presets import PresetError, get_key
from handeye_core.status import RunStatus
from handeye_core.sweep import (SweepResult, check_sweep, check_sweep_size, expand_key,
                                expand_values, parse_grid, seeds_for, sweep, with_values)
from handeye_core.tune import dims_for

from app.gui.problems import worded
from app.gui.widgets import heatmap
from app.gui.widgets.controls import show_number
from app.gui.widgets.job_controls import JobControls, JobPanel
from app.gui.widgets.notify import notify
from app.runtime.editor import PresetEditor
from app.runtime.jobs import Job

log = logging.getLogger(__name__)
NONE = "none"
#: What a sweep over a size limit is told to do.
TOO_LARGE = ("use fewer Points per axis or Seeds, or a shorter Run length s; "
             "`handeye-dashboard sweep` runs a larger one")
#: The map's colour scales: fixed (log, from "Map colour top" / 100 to it, so two sweeps' colours
#: mean the same values) or the map's own range (every sweep spans dark to yellow).
FIXED, OWN_RANGE = "fixed: log, top / 100 to top", "this map's range"
#: The fixed scale's top for px metrics (the live robustness map's default too); metrics in
#: other units start on their map's own range.
DEFAULT_COLOUR_TOP_PX = 30.0


def sweep_keys() -> tuple[str, ...]:
    """Sweepable keys: every tunable law's gains (laws.LawFacts.tune: both axes, x, y), then
    other per-member numeric fields."""
    keys = list(dict.fromkeys(key.replace("*", axis) for law in LAWS for axis in ("*", "x", "y")
                              for key in law.tune))
    for section, names in MEMBER_FIELDS.items():
        if section == "controller" or names is None:
            continue
        for name in names:
            try:
                dims_for([f"{section}.{name}"])  # has a ui range and is a float: sweepable
            except PresetError:
                continue
            keys.append(f"{section}.{name}")
    return tuple(keys)


def default_range(key: str) -> tuple[float, float, bool]:
    """(start, stop, log) of a key: its model's ui range (log spacing for log fields)."""
    d = dims_for([key])[0]
    return d.to_value(d.lo), d.to_value(d.hi), d.log


def _worse(result: SweepResult, name: str) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.maximum(result.grid(f"{name}_x"), result.grid(f"{name}_y"))  # NaN propagates


#: Metric choices: label -> grid of a SweepResult (lower is better for each).
METRICS: dict[str, Callable[[SweepResult], np.ndarray]] = {
    "steady RMS px (worse axis)": lambda r: _worse(r, "steady_rms_px"),
    "steady max px (worse axis)": lambda r: _worse(r, "steady_max_px"),
    "catch-up s": lambda r: r.grid("catch_up_s"),
    "chatter mm/s² (worse axis)": lambda r: _worse(r, "chatter_mm_s2"),
    "effort RMS mm/s (worse axis)": lambda r: _worse(r, "effort_rms_mm_s"),
    "final error px": lambda r: r.grid("final_error_px"),
    "steady RMS px x": lambda r: r.grid("steady_rms_px_x"),
    "steady RMS px y": lambda r: r.grid("steady_rms_px_y"),
}


def metric_unit(label: str) -> str:
    """The unit a METRICS label names ("steady RMS px (worse axis)" -> "px")."""
    for unit in ("mm/s²", "mm/s", "px", "s"):
        if f" {unit}" in label:
            return unit
    return ""


@dataclass(frozen=True)
class SweepRequest:
    """A validated sweep: the base preset snapshot, the grid and the seeds."""

    base: Preset
    specs: tuple[str, ...]  # parse_grid specs, axis 1 first
    seeds: tuple[int, ...]
    metric: str


@dataclass(frozen=True)
class SweepOutcome:
    """A finished (or stopped) sweep as shown: the grid, the best point."""

    request: SweepRequest
    result: SweepResult
    grid: np.ndarray
    best: dict[str, float] | None  # key -> value of the best cell; None if every cell undefined
    best_value: float | None
    elapsed_s: float


class SweepPanel(JobPanel):
    """The "Sweep" folder: keys, ranges, points, seeds, metric; Run / Stop; heat map; Apply best."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, server: Any,
                 executor: Any = None):
        self.editor, self.server = editor, server
        self.executor = executor  # None: in-process; else the cluster serve was given
        keys = sweep_keys()
        self.keys = keys
        self.key1 = gui.add_dropdown("Key 1 (rows)", keys, initial_value="controller.*.k0",
                                     hint="swept key; controller.*.NAME sets both axes")
        self.start1 = gui.add_number("Start 1", 0.0)
        self.stop1 = gui.add_number("Stop 1", 1.0)
        self.log1 = gui.add_checkbox("Log spacing 1", False)
        self.key2 = gui.add_dropdown("Key 2 (columns)", (NONE, *keys),
                                     initial_value="controller.*.r",
                                     hint="second swept key, or none for a 1-D sweep")
        self.start2 = gui.add_number("Start 2", 0.0)
        self.stop2 = gui.add_number("Stop 2", 1.0)
        self.log2 = gui.add_checkbox("Log spacing 2", False)
        self.points = gui.add_slider("Points per axis", 2, 32, 1, 12)
        self.seeds = gui.add_slider("Seeds", 1, 8, 1, 1,
                                    hint="noise seeds per point (the preset's seed, +1, ...); "
                                         "the metric is averaged over them")
        self.run_length = gui.add_number(
            "Run length s", float(editor.preset.scenario.duration_s), min=0.1,
            hint="simulated seconds of each sweep run (the live preset's duration at start)")
        self.metric = gui.add_dropdown("Metric", tuple(METRICS), initial_value=tuple(METRICS)[0])
        self.colours = gui.add_dropdown(
            "Map colours", (FIXED, OWN_RANGE), initial_value=FIXED,
            hint="fixed: the same colour means the same value in every sweep; this map's "
                 "range: dark is this sweep's lowest value, yellow its highest")
        self.colour_top = gui.add_number(
            "Map colour top", DEFAULT_COLOUR_TOP_PX, min=1e-9,
            hint="the fixed scale's top (yellow; larger values too), in the metric's unit; "
                 "dark is this / 100")
        self.job_controls = JobControls(gui, server, "sweep", run="Run sweep", stop="Stop sweep",
                                        busy="a sweep is already running", failed="Sweep failed",
                                        on_done=self._on_done)
        self.image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="Sweep heat map",
                                   format="png", visible=False)
        self.axes_text = gui.add_markdown("")
        self.cell = gui.add_dropdown("Cell", ("(no sweep yet)",), hint="read the value of any cell "
                                     "of the map (row, column: key values → metric)")
        self.apply_button = gui.add_button("Apply best", disabled=True,
                                           hint="put the best point's values on screen")
        self.outcome: SweepOutcome | None = None
        self._loads = editor.loads  # the Load the shown sweep belongs to
        self._swept = editor.loaded_name
        editor.add_load_listener(self._on_load)
        self._set_range(1)
        self._set_range(2)
        self.key1.on_update(lambda _e: self._set_range(1))
        self.key2.on_update(lambda _e: self._set_range(2))
        self.metric.on_update(lambda _e: self._metric_changed())
        self.colours.on_update(lambda _e: self._colours_changed())
        self.colour_top.on_update(lambda _e: self._redraw())
        self.run_button.on_click(lambda e: self.start(e.client))
        self.apply_button.on_click(lambda e: self.apply_best(e.client))

    def _on_load(self, name: str) -> None:
        """A map swept around the preset before a Load is not this preset's: cleared."""
        if self.outcome is None:
            return
        self.outcome = None
        self.apply_button.disabled = True
        self.image.visible = False
        self.axes_text.content = ""
        self.cell.options = ("(no sweep yet)",)
        self.status.content = (f"Cleared by Load of **{name}**: the last sweep was around "
                               f"{self._swept}. Run the sweep again for {name}.")

    # -- inputs -----------------------------------------------------------------------------------
    def _metric_changed(self) -> None:
        """A px metric starts on the fixed px scale, another on its map's own range."""
        px = metric_unit(self.metric.value) == "px"
        self.colours.value = FIXED if px else OWN_RANGE
        if px:
            self.colour_top.value = DEFAULT_COLOUR_TOP_PX

    def scale(self, grid: np.ndarray) -> heatmap.Scale:
        """The colour scale the controls set for ``grid``."""
        top = float(self.colour_top.value)
        if self.colours.value != FIXED or not (np.isfinite(top) and top > 0):
            return heatmap.auto_scale(grid)
        return heatmap.fixed_scale(top)

    def _colours_changed(self) -> None:
        """The top is a control of the fixed scale only."""
        self.colour_top.visible = self.colours.value == FIXED
        self._redraw()

    def _redraw(self) -> None:
        """Draw the sweep on screen again on the colour scale now set (nothing is re-run)."""
        if self.outcome is not None:
            self.show(self.outcome)

    def _set_range(self, axis: int) -> None:
        key = (self.key1 if axis == 1 else self.key2).value
        start, stop, log_ = (self.start1, self.stop1, self.log1) if axis == 1 else \
            (self.start2, self.stop2, self.log2)
        visible = key != NONE
        for h in (start, stop, log_):
            h.visible = visible
        if not visible:
            return
        lo, hi, is_log = default_range(key)
        show_number(start, lo)  # 0.1 shown as 0.1, not rounded to 0
        show_number(stop, hi)
        start.value, stop.value, log_.value = lo, hi, is_log

    def request(self) -> SweepRequest:
        """The sweep the controls describe, validated (PresetError naming the field if not)."""
        n = int(self.points.value)
        specs, axes = [], []
        for key, start, stop, log_ in ((self.key1, self.start1, self.stop1, self.log1),
                                       (self.key2, self.start2, self.stop2, self.log2)):
            if key.value == NONE:
                continue
            spec = f"{key.value}={'log:' if log_.value else ''}{start.value}:{stop.value}:{n}"
            try:
                axes.append(parse_grid(spec))
            except PresetError as exc:
                raise worded(exc, {"grid": "Sweep axis"}) from None
            specs.append(spec)
        length = float(self.run_length.value)
        base = with_values(self.editor.preset, {"scenario.duration_s": length})
        seeds = tuple(seeds_for(base, int(self.seeds.value)))
        steady = self.metric.value if self.metric.value.startswith("steady") else None
        try:  # as the CLI asks
            check_sweep(base, axes, seeds, steady)
        except PresetError as exc:
            raise worded(exc, {"scenario.duration_s": "Run length s",
                               "grid": "Key 1 (rows), Key 2 (columns)"}) from None
        try:  # and its limits, before anything is built
            check_sweep_size(base, axes, len(seeds), "Sweep")
        except PresetError as exc:
            raise worded(exc, {}, TOO_LARGE) from None
        return SweepRequest(base, tuple(specs), seeds, self.metric.value)

    # -- the job ----------------------------------------------------------------------------------
    def start(self, client: Any) -> bool:
        """Start the sweep in the background; False (with a notification) if refused."""
        return self.job_controls.start(client, "Sweep", self.request, self._work, self._show_start)

    def _show_start(self, req: SweepRequest) -> str:
        self._loads, self._swept = self.editor.loads, self.editor.loaded_name
        self.outcome = None  # the previous one is no longer what the panel offers to apply
        self.apply_button.disabled = True
        n = int(np.prod([len(parse_grid(s)) for s in req.specs])) * len(req.seeds)
        return f"Sweeping {n} runs of {req.base.scenario.duration_s:g} s…"

    def _work(self, job: Job, req: SweepRequest) -> SweepOutcome:
        t0 = time.perf_counter()
        axes = [parse_grid(s) for s in req.specs]
        result = sweep(req.base, axes, list(req.seeds), progress=self.job_controls.report,
                       executor=self.executor)
        grid = METRICS[req.metric](result)
        best, best_value = None, None
        if np.isfinite(grid).any():
            idx = np.unravel_index(int(np.nanargmin(grid)), grid.shape)
            best = {a.key: a.values[i] for a, i in zip(axes, idx)}
            best_value = float(grid[idx])
        return SweepOutcome(req, result, grid, best, best_value, time.perf_counter() - t0)

    def _on_done(self, out: SweepOutcome) -> None:
        if self.editor.loads != self._loads:  # another preset was loaded while it ran
            self.status.content = (f"The sweep around **{self._swept}** finished after "
                                   f"**{self.editor.loaded_name}** was loaded: not shown. Run it "
                                   "again for this preset.")
            return
        self.show(out)
        self.apply_button.disabled = out.best is None
        self.outcome = out  # last: whoever sees the outcome sees the panel that shows it

    # -- result -----------------------------------------------------------------------------------
    def current_index(self, out: SweepOutcome) -> tuple[float, float]:
        """Fractional (row, col) of the on-screen values in the grid."""
        axes = out.result.axes
        pos = [heatmap.position_index(a.values, float(get_key(self.editor.preset,
                                                              expand_key(a.key)[0])), a.log)
               for a in axes]
        return (pos[0], pos[1]) if len(pos) == 2 else (pos[0], 0.0)

    def show(self, out: SweepOutcome) -> None:
        """Draw the heat map and the text of a sweep outcome."""
        g = out.grid
        axes = out.result.axes
        best_idx = None
        if out.best is not None:
            best_idx = np.unravel_index(int(np.nanargmin(g)), g.shape)
        shape = g.shape if g.ndim == 2 else (g.shape[0], 1)
        cell = max(10, min(48, 380 // max(shape[1], 1), 480 // max(shape[0], 1)))
        cols = axes[1] if len(axes) == 2 else None
        sc = self.scale(g)
        self.image.image = heatmap.figure(
            g, rows=axes[0].values, cols=None if cols is None else cols.values,
            row_label=axes[0].key, col_label="" if cols is None else cols.key,
            unit=metric_unit(out.request.metric), scale=sc, cell=cell,
            best=best_idx, current=self.current_index(out))
        self.image.visible = True
        self._fill_cells(out)
        finite = g[np.isfinite(g)]
        undefined = int(g.size - finite.size)
        how = "fixed" if self.colours.value == FIXED else "this map's range"
        scale = (f"colour ({how}): {sc.lo:.3g} (dark) → {sc.hi:.3g} (yellow"
                 f"{' and above' if how == 'fixed' else ''}){', log scale' if sc.log else ''}"
                 if finite.size else "no defined cell")
        lines = []
        for label, a in zip(("rows ↓ (top to bottom)", "columns → (left to right)"), axes):
            lines.append(f"{label} `{a.key}`{' (log)' if a.log else ''}: {heatmap.ticks(a.values)}")
        unit = metric_unit(out.request.metric)
        lines.append(f"{scale} (the bar beside the map, {unit}); crossed red-grey = undefined "
                     f"({undefined}: diverged / no value); white cross = on-screen values; white "
                     "box = best. Read any cell's value in \"Cell\" below.")
        if best_idx is not None:
            edges = heatmap.on_edge(best_idx if g.ndim == 2 else (best_idx[0],), g.shape)
            for a in edges:
                ax = axes[a]
                end = "first" if best_idx[a] == 0 else "last"
                lines.append(f"**The best cell lies on the edge of the grid** ({end} value of "
                             f"`{ax.key}`): the best may lie outside; widen that range.")
        self.axes_text.content = "  \n".join(lines)
        stopped = " (**stopped**: partial grid)" if out.result.stopped else ""
        if out.best is None:
            self.status.content = f"No cell has a value for {out.request.metric}.{stopped}"
        else:
            where = ", ".join(f"`{k}` = {v:.4g}" for k, v in out.best.items())
            self.status.content = (f"Best {out.request.metric}: **{out.best_value:.4g}** at "
                                   f"{where} ({len(out.result.rows)} runs in "
                                   f"{out.elapsed_s:.1f} s){stopped}")

    def _fill_cells(self, out: SweepOutcome) -> None:
        """The "Cell" readout: every cell's key values and metric, best first chosen."""
        g, axes = out.grid, out.result.axes
        options = []
        for idx in np.ndindex(g.shape):
            where = ", ".join(f"{a.key.split('.')[-1]} = {a.values[i]:.4g}" for a, i in zip(axes, idx))
            v = g[idx]
            cell = "/".join(str(i + 1) for i in idx)
            options.append(f"[{cell}] {where} → {v:.4g}" if np.isfinite(v) else
                           f"[{cell}] {where} → undefined")
        self.cell.options = tuple(options)
        if out.best is not None:
            self.cell.value = options[int(np.nanargmin(g))]
        else:
            self.cell.value = options[0]

    def apply_best(self, client: Any) -> list[str]:
        """Put the best point's values on screen through the editor; returns its problems."""
        out = self.outcome
        if out is None or out.best is None:
            problems = ["no sweep result with a best point yet"]
        else:
            updates = expand_values(out.best)
            problems = self.editor.change(updates)
            if not problems:
                self.show(out)  # the cross-hair moves to the applied values
        if problems:
            notify(client, "Apply best refused", "\n".join(problems), ok=False)
        else:
            view = self.editor.runner.view(0.0, 1)
            going = view.status == RunStatus.RUNNING.word and view.playing
            notify(client, "Best point applied", "It is on screen now; " + (
                "the run continues with it." if going else "press Play to run with it."))
        return problems
