"""The live "Robustness" view: the on-screen preset over a coarse grid of camera poses, kept up to
date while the gains change.

After every accepted change of the on-screen preset (the editor's listener) the view asks
:class:`~app.runtime.robust_map.LiveMap` for a new map, which computes it in a worker process
after a short quiet time (debounce), a newer change superseding an older computation; the live
run never waits for it. The map is the study's (handeye_core/study.py: the same poses, out-of-view
rule and steady RMS, one seed, runs of ``metrics.settle_s`` + the steady window): yaw across,
the highest pitch on top (as the study's figure), crossed cells not caught, the nominal pose under
the white cross-hair, the axes ticked in degrees, and a colour bar in px on a fixed log scale
(from "Map colour top px" / 100 to it, default DEFAULT_COLOUR_TOP_PX): a colour means the same
error before and after a change. A table under it gives every pose's value. The line under it says
worst and median and whether the map is up to date or updating; after a Load the map of the
preset before is hidden until the loaded preset's comes. The view can be
turned off (nothing is computed) and its grid changed; a bad grid is refused with its reason and
nothing is computed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser

from handeye_core.params import Preset
from handeye_core.presets import PresetError
from handeye_core.robust import pose_grid

from app.gui.problems import worded
from app.gui.widgets import heatmap
from app.gui.widgets.notify import notify
from app.runtime.editor import PresetEditor
from app.runtime.robust_map import LiveMap, MapResult

#: The default coarse grid: 5 x 5 over +-40 deg (the study's default grid).
DEFAULT_GRID = "-40:40:5"
#: Seconds of steady window after metrics.settle_s each map run lasts (the map is of steady RMS).
DEFAULT_STEADY_S = 5.0
#: The top of the map's colour bar, px (yellow; larger errors too); the bar starts 100 x lower.
DEFAULT_COLOUR_TOP_PX = 30.0
#: Most runs of one live map (a bigger grid is a job for the Robustness study folder).
MAX_MAP_RUNS = 400
#: Most integration steps of one live map, over its runs (25 runs of 15 s at 1 ms are 375 000):
#: about 15 s of one core; a longer map would be stale before it is shown.
MAX_MAP_STEPS = 20_000_000
MAP_WIDTH_PX = 260
#: The control of this panel that sets each field of a pose grid (handeye_core.poses.FLAGS).
CONTROLS = {"yaw": "Map yaw deg", "pitch": "Map pitch deg", "poses": "Robustness map",
            "study": "Robustness map"}


class RobustnessPanel:
    """The folder's controls, the map image and its state line."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, enabled: bool = True):
        self.editor = editor
        self.enabled = gui.add_checkbox(
            "Live robustness map", enabled,
            hint="recompute the map below in the background after every change (a worker "
                 "process: the live run does not wait for it)")
        self.yaw = gui.add_text("Map yaw deg", DEFAULT_GRID, hint="A:B:N yaw offsets")
        self.pitch = gui.add_text("Map pitch deg", DEFAULT_GRID, hint="A:B:N pitch offsets")
        self.steady = gui.add_number("Map steady window s", DEFAULT_STEADY_S, min=0.1,
                                     hint="each map run lasts metrics.settle_s + this")
        self.colour_top = gui.add_number(
            "Map colour top px", DEFAULT_COLOUR_TOP_PX, min=0.01,
            hint="the colour bar's top (yellow), px: a fixed log scale from this / 100 to this, "
                 "so colours keep their meaning between updates")
        self.image = gui.add_image(np.full((8, 8, 3), 255, np.uint8),
                                   label="Steady RMS over camera poses (white +: nominal pose; "
                                         "crossed: not caught or out of view)",
                                   format="png", visible=False)
        self.table = gui.add_markdown("")
        self.state = gui.add_markdown("Robustness map: off" if not enabled else
                                      "Robustness map: **updating…**")
        self.result: MapResult | None = None
        self._last: MapResult | None = None  # the newest map come in (kept over a Load)
        self.problem = ""
        self.map = LiveMap(self._show, self._error)
        editor.add_listener(lambda p: self.request(p))
        editor.add_load_listener(self._on_load)
        for handle in (self.yaw, self.pitch, self.steady):
            handle.on_update(lambda e: self._control_changed(e.client))
        self.enabled.on_update(lambda e: self._control_changed(e.client))
        self.colour_top.on_update(lambda e: self._redraw())

    # -- requests ---------------------------------------------------------------------------------
    def grid(self, preset: Preset | None = None) -> tuple[tuple[float, ...], tuple[float, ...],
                                                          float]:
        """(yaw, pitch, run length s) of the controls, checked (PresetError naming the field)."""
        preset = preset or self.editor.preset
        steady = float(self.steady.value)
        if not steady > 0:
            raise PresetError([f"Map steady window s: must be > 0 (got {steady:g})"])
        length = preset.metrics.settle_s + steady
        try:
            g = pose_grid(preset, str(self.yaw.value), str(self.pitch.value), None, 1, length,
                          MAX_MAP_RUNS)
        except PresetError as exc:
            raise worded(exc, CONTROLS, "use the Robustness study folder") from None
        steps = g.steps()  # image-mode frames weighted, as the command line counts them
        if steps > MAX_MAP_STEPS:
            raise PresetError([f"Robustness map: {len(g.poses)} runs of {length:g} s "
                               f"(metrics.settle_s {preset.metrics.settle_s:g} s + the steady "
                               f"window) are {steps:.3g} steps, over the live map's "
                               f"{MAX_MAP_STEPS:.0e}; use a coarser grid, a shorter window, or "
                               f"the Robustness study folder"])
        return g.spec.yaw, g.spec.pitch, length

    def request(self, preset: Preset | None = None) -> int | None:
        """Ask for the map of ``preset`` (default: on screen); its id, None when off or refused."""
        if not self.enabled.value:
            return None
        preset = preset or self.editor.preset
        try:
            yaw, pitch, length = self.grid(preset)
        except PresetError as exc:
            self.map.cancel()
            self.problem = "; ".join(exc.problems)
            self.state.content = f"Robustness map: **not computed**: {self.problem}"
            return None
        self.problem = ""
        rid = self.map.submit(preset, yaw, pitch, length)
        last = self._last
        if last is not None and last.id == rid and self.map.up_to_date:
            self._show(last)  # the same request as the one shown (an echo, a Load of the same)
            return rid
        self.state.content = self._line("**updating…**")
        return rid

    def _control_changed(self, client: Any) -> None:
        if self.editor.is_syncing():
            return
        if not self.enabled.value:
            self.map.cancel()
            self.image.visible = False
            self.table.content = ""
            self.state.content = "Robustness map: off"
            return
        if self.request() is None and self.problem:
            notify(client, "Robustness map refused", self.problem, ok=False)

    def _on_load(self, name: str) -> None:
        """The map of the preset before a Load is not this one's: hidden until this one's
        map comes (it was asked for by the change the Load made)."""
        if self.result is None:
            return
        self.result = None
        self.image.visible = False
        self.table.content = ""
        if self.enabled.value and not self.problem:
            self.state.content = f"Robustness map: **updating…** (the map of **{name}**)"

    # -- results ----------------------------------------------------------------------------------
    def _line(self, state: str) -> str:
        r = self.result
        if r is None:
            return f"Robustness map: {state}"
        s = r.summary
        worst, median = s["worst_steady_rms_px"], s["median_steady_rms_px"]
        nums = ("no pose caught" if worst is None else
                f"worst **{worst:.3g} px**, median {median:.3g} px")
        fails = [f"{s[k]} {label}" for k, label in (("diverged", "diverged"),
                                                      ("never_caught", "never caught"),
                                                      ("out_of_view", "out of view")) if s[k]]
        extra = f" ({', '.join(fails)})" if fails else ""
        best = s["best_steady_rms_px"]
        sc = self.scale()
        scale = f" · colours: log, {sc.lo:.3g} (dark) to {sc.hi:.3g} px (yellow) and above"
        return (f"Robustness map: {state} · {nums} · caught {s['caught']}/{s['in_view']}{extra}"
                f" · {len(r.yaw)} x {len(r.pitch)} poses in {r.compute_s:.2f} s{scale}")

    def scale(self) -> heatmap.Scale:
        """The colour bar's fixed scale (log, top / 100 to top px)."""
        top = float(self.colour_top.value)
        top = top if math.isfinite(top) and top > 0 else DEFAULT_COLOUR_TOP_PX
        return heatmap.Scale(top / 100.0, top, log=True)

    def _redraw(self) -> None:
        """Draw the last map again on the colour scale now set (nothing is recomputed)."""
        if self.result is not None and self.enabled.value:
            self._draw(self.result)

    def _draw(self, r: MapResult) -> None:
        cell = int(max(12, min(48, MAP_WIDTH_PX // max(len(r.yaw), len(r.pitch)))))
        # Rows flipped: the highest pitch on top, as in the study's figure (docs/robustness.png).
        nominal = (len(r.pitch) - 1 - heatmap.position_index(r.pitch, 0.0, False),
                   heatmap.position_index(r.yaw, 0.0, False))
        self.image.image = heatmap.figure(
            r.rms[::-1], rows=r.pitch[::-1], cols=r.yaw, row_label="pitch deg",
            col_label="yaw deg", unit="px", scale=self.scale(), cell=cell, current=nominal)
        self.image.visible = True
        self.table.content = pose_table(r)
        self.state.content = self._line("**up to date**" if self.map.up_to_date
                                        else "**updating…**")

    def _show(self, r: MapResult) -> None:
        if not self.enabled.value:
            return
        self.result = self._last = r
        self._draw(r)

    def _error(self, text: str) -> None:
        self.state.content = f"Robustness map: **failed**: {text}"

    def close(self) -> None:
        self.map.close()


def pose_table(r: MapResult) -> str:
    """Every pose's steady RMS, px, as a markdown table: pitch rows (highest first), yaw columns;
    "—" where the run was not caught or out of view; the nominal pose in bold."""
    head = "| pitch \\ yaw [deg] | " + " | ".join(f"{y:g}" for y in r.yaw) + " |"
    lines = [head, "|---|" + "---|" * len(r.yaw)]
    for i in reversed(range(len(r.pitch))):
        cells = []
        for j, y in enumerate(r.yaw):
            v = float(r.rms[i, j])
            text = f"{v:.3g}" if math.isfinite(v) else "—"
            cells.append(f"**{text}**" if r.pitch[i] == 0 and y == 0 else text)
        lines.append(f"| {r.pitch[i]:g} | " + " | ".join(cells) + " |")
    return "Steady RMS [px] per pose (bold: nominal):\n\n" + "\n".join(lines)


__all__ = ["DEFAULT_COLOUR_TOP_PX", "DEFAULT_GRID", "MAX_MAP_RUNS", "RobustnessPanel",
           "pose_table"]
