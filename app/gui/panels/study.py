"""Robustness study: the live preset (and others) over a grid of camera poses, as heat maps.

The presets are typed as names (``live`` is the on-screen preset; others are names from the
presets folder or the built-ins); the yaw, pitch and distance ranges are ``A:B:N`` as on the
command line (their meaning: handeye_core/study.py). The study runs in a
:class:`~app.runtime.jobs.Job` thread, in-process or on the cluster ``serve`` was given
(--workers / --scheduler), with a progress bar counting finished runs and Stop (what has finished
is kept, marked partial). The result is one heat map at a time (app/gui/widgets/heatmap.py:
yaw across, pitch down, steady RMS; crossed cells diverged or never caught), chosen by preset and
distance, with every preset's summary line. "Download CSV" sends the study on screen to the
browser as robustness.csv, the same text the command line writes (enabled once a study ended).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from handeye_core import presets as store
from handeye_core.presets import PresetError
from handeye_core.study import (DEFAULT_DURATION_S, DEFAULT_PITCH, DEFAULT_YAW, PresetMap,
                                StudyResult, run_study, spec_from)

from app.gui.panels.presets import BUILTIN_SUFFIX, load_choice
from app.gui.problems import worded
from app.gui.widgets import heatmap
from app.gui.widgets.job_controls import JobControls, JobPanel
from app.gui.widgets.notify import notify
from app.runtime.editor import PresetEditor
from app.runtime.jobs import Job

LIVE = "live"
#: The control of this folder that sets each field of a study (handeye_core.poses.FLAGS).
CONTROLS = {"yaw": "Yaw offsets deg", "pitch": "Pitch offsets deg", "distance_mm": "Distances mm",
            "seeds": "Study seeds", "duration_s": "Study run length s", "study": "Robustness study"}
#: What a study over a size limit is told to do.
TOO_LARGE = ("use fewer Yaw offsets deg, Pitch offsets deg, Distances mm or Study seeds, or a "
             "shorter Study run length s; `handeye-dashboard study robustness` runs a larger one")
#: Most runs a study started from the dashboard may have (the CLI's --max-runs is the way past).
MAX_GUI_RUNS = 20_000


@dataclass(frozen=True)
class StudyOutcome:
    result: StudyResult
    maps: list[PresetMap]


class StudyPanel(JobPanel):
    """The "Robustness study" folder: presets, ranges, seeds, run length; Run / Stop; maps."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, server: Any, presets_dir: Path,
                 executor: Any = None):
        self.editor, self.server, self.executor = editor, server, executor
        self.presets_dir = Path(presets_dir)
        where = executor.description if executor is not None else "this process"
        gui.add_markdown(f"Each preset over camera poses swung around the work space (yaw about "
                         f"the camera's image-y axis, pitch about its image-x axis); every "
                         f"controller keeps its nominal-pose model. Runs on {where}.")
        self.names = gui.add_text("Study presets", LIVE,
                                  hint="comma-separated: live (the on-screen preset) and preset "
                                       "names, e.g. live, ibvs-circle, broyden-circle")
        self.yaw = gui.add_text("Yaw offsets deg", DEFAULT_YAW, hint="A:B:N")
        self.pitch = gui.add_text("Pitch offsets deg", DEFAULT_PITCH, hint="A:B:N")
        self.distance = gui.add_text("Distances mm", "", hint="A:B:N, or empty for each "
                                                              "preset's own")
        self.seeds = gui.add_slider("Study seeds", 1, 8, 1, 1)
        self.run_length = gui.add_number("Study run length s", DEFAULT_DURATION_S, min=0.1)
        self.job_controls = JobControls(gui, server, "study", run="Run study", stop="Stop study",
                                        busy="a study is already running", failed="Study failed",
                                        on_done=self._on_done)
        self.show_preset = gui.add_dropdown("Map of", ("-",), initial_value="-", disabled=True)
        self.show_distance = gui.add_dropdown("At distance", ("-",), initial_value="-",
                                              disabled=True)
        self.image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="Robustness map",
                                   format="png", visible=False)
        self.axes_text = gui.add_markdown("")
        self.download_button = gui.add_button(
            "Download CSV", icon=viser.Icon.DOWNLOAD, disabled=True,
            hint="robustness.csv of the study on screen: one row per preset x pose x seed, as "
                 "`handeye-dashboard study robustness` writes it")
        self.outcome: StudyOutcome | None = None
        self._shown: StudyOutcome | None = None  # the outcome on screen
        self.run_button.on_click(lambda e: self.start(e.client))
        self.download_button.on_click(lambda e: self.download(e.client))
        self.show_preset.on_update(lambda _e: self._show_selected())
        self.show_distance.on_update(lambda _e: self._show_selected())
        self._before_load = ""  # the Load made after the study on screen ran, if any
        editor.add_load_listener(self._on_load)

    def request(self):
        """The study the controls describe, validated (PresetError naming the field if not)."""
        names = [n.strip() for n in str(self.names.value).split(",") if n.strip()] or [LIVE]
        loaded = []
        for n in names:
            if n == LIVE:
                loaded.append((self.editor.loaded_name or LIVE, self.editor.preset))
            else:
                loaded.append(self._load(n))
        if len({n for n, _ in loaded}) != len(loaded):
            raise PresetError([f"Study presets: a preset is given twice ({', '.join(names)})"])
        try:
            spec = spec_from(loaded, str(self.yaw.value), str(self.pitch.value),
                             str(self.distance.value).strip() or None, int(self.seeds.value),
                             float(self.run_length.value))
            spec.check(MAX_GUI_RUNS)
        except PresetError as exc:
            raise worded(exc, CONTROLS, TOO_LARGE) from None
        return spec

    def _load(self, name: str):
        """A typed name: the presets folder's file of that name, else the built-in (never a
        path outside the folder: safe_preset_path refuses it)."""
        name = name.removesuffix(BUILTIN_SUFFIX)
        path = store.safe_preset_path(self.presets_dir, name)
        if not path.exists() and name in store.builtin_names():
            return name, store.load_builtin(name)
        return load_choice(self.presets_dir, name)

    def start(self, client: Any) -> bool:
        """Start the study in the background; False (with a notification) if refused."""
        return self.job_controls.start(client, "Study", self.request, self._work, self._show_start)

    def _show_start(self, spec) -> str:
        self.outcome = None
        self.download_button.disabled = True  # the result on screen is no longer the latest
        return f"Study: {spec.runs} runs of {spec.duration_s:g} s…"

    def _work(self, job: Job, spec) -> StudyOutcome:
        total = spec.runs

        def progress(fraction: float) -> bool:
            return self.job_controls.report(
                fraction, lambda: f"Study: {int(round(fraction * total))} / {total} runs…")

        result, _ = run_study(spec, self.executor, progress)
        return StudyOutcome(result, result.maps())

    def _on_done(self, out: StudyOutcome) -> None:
        names = tuple(m.name for m in out.maps)
        self.show_preset.options = names
        self.show_preset.value = names[0]
        self.show_preset.disabled = False
        self._shown = out
        self._before_load = ""
        self._set_distances()
        self._show_selected()
        self.download_button.disabled = False
        self.outcome = out  # last: whoever sees the outcome sees the panel that shows it

    def _on_load(self, name: str) -> None:
        """A study on screen stays (its presets are named in "Map of"), labelled as made before
        the Load: its "live" map is of the preset shown then, not of the one loaded now."""
        if self._shown is None:
            return
        self._before_load = name
        self._show_selected()

    def download(self, client: Any) -> bool:
        """Send the last study's robustness.csv to the tab; False (with a note) if there is none."""
        out = self.outcome
        if out is None:
            notify(client, "Download refused", "no study result yet: run a study first", ok=False)
            return False
        if client is not None:
            client.send_file_download("robustness.csv", out.result.csv_text().encode(),
                                      save_immediately=True)
        return True

    def _selected(self) -> PresetMap | None:
        out = self._shown
        if out is None:
            return None
        return next((m for m in out.maps if m.name == self.show_preset.value), out.maps[0])

    def _set_distances(self) -> None:
        m = self._selected()
        if m is None:
            return
        opts = tuple(f"{d:g}" for d in m.distances)
        self.show_distance.options = opts
        if self.show_distance.value not in opts:
            self.show_distance.value = opts[0]
        self.show_distance.disabled = len(opts) < 2

    def _show_selected(self) -> None:
        """Draw the chosen preset's map at the chosen distance, and every summary line."""
        m, out = self._selected(), self._shown
        if m is None or out is None:
            return
        if self.show_distance.value not in tuple(f"{d:g}" for d in m.distances):
            self._set_distances()
        d = [f"{x:g}" for x in m.distances].index(self.show_distance.value)
        grid = m.rms[d][::-1]  # the largest pitch on top, as in robustness.png
        cell = max(8, min(40, 384 // max(grid.shape[1], 1)))
        current = None
        if 0.0 in m.yaw and 0.0 in m.pitch and m.distances[d] in (m.nominal_mm, None):
            current = (float(len(m.pitch) - 1 - m.pitch.index(0.0)), float(m.yaw.index(0.0)))
        # One scale for every preset and distance of the study: switching keeps the colours.
        scale = heatmap.auto_scale(np.concatenate([np.ravel(pm.rms) for pm in out.maps]))
        self.image.image = heatmap.figure(
            grid, rows=m.pitch[::-1], cols=m.yaw, row_label="pitch deg", col_label="yaw deg",
            unit="px", scale=scale, cell=cell, current=current)
        self.image.visible = True
        fails = int(np.isin(m.state[d], ("diverged", "never caught")).sum())
        unseen = int((m.state[d] == "out of view").sum())
        finite = grid[np.isfinite(grid)]
        scale_text = (f"colour: steady RMS {scale.lo:.3g} px (dark) → {scale.hi:.3g} px "
                      f"(yellow), "
                      f"{'log, ' if scale.log else ''}one scale for the whole study"
                      if finite.size else "no pose has a value")
        crossed = f"diverged or never caught ({fails})"
        if unseen:
            crossed += (f", out of view ({unseen}: the camera does not see the hand or the "
                        "target at the start; counted apart)")
        self.axes_text.content = "  \n".join([
            f"columns → yaw deg: {heatmap.ticks(m.yaw)}",
            f"rows ↓ pitch deg: {heatmap.ticks(m.pitch[::-1])}",
            f"{scale_text}; crossed red-grey: {crossed} or not run; white cross: the nominal pose"])
        stopped = " (**stopped**: partial)" if out.result.stopped else ""
        lines = [f"- {pm.line()}" for pm in out.maps]
        before = (f"**Made before the Load of {self._before_load}**: the maps are of the presets "
                  f"named in \"Map of\" as they were then. Run the study again for "
                  f"{self._before_load}.  \n" if self._before_load else "")
        self.status.content = (f"{before}{len(out.result.rows)} runs in "
                               f"{out.result.elapsed_s:.1f} s{stopped}:  \n" + "\n".join(lines))
