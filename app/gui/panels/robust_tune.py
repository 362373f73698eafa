""""Tune over poses" in the Tune folder: the robust tune (handeye_core.robust) of the on-screen
preset over the Robustness view's pose grid, with the Tune folder's gains, seeds, budget and run
length, its progress bar, Stop and Apply.

The grid is the one the live Robustness map shows (its yaw and pitch fields), at the preset's
nominal distance; the aggregate is typed here (worst, mean or cvar:BETA). A bad grid or aggregate,
or a budget that cannot evaluate the base on the whole grid once, is refused before anything
starts. The search runs in a child process, as the nominal tune does.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import viser

from handeye_core.batch import run_batch
from handeye_core.presets import PresetError
from handeye_core.robust import RobustResult, parse_aggregate
from handeye_core.poses import camera_overrides
from handeye_core.sweep import with_values
from handeye_core.tune import TuneProgress

from app.gui.problems import worded
from app.runtime.jobs import Job
from app.runtime.processes import run_in_process
from app.runtime.robust_tuning import RobustTuneRequest, grid_of, robust_tune_worker

_PROBE_S = 0.5  # simulated seconds of the batch timed to estimate the grid's cost


#: The control that sets each field of the grid and the aggregate (handeye_core.poses.FLAGS,
#: robust.parse_aggregate): the map's fields are the Robustness folder's, the rest this folder's.
CONTROLS = {"yaw": "Map yaw deg", "pitch": "Map pitch deg", "poses": "Tune over poses",
            "aggregate": "Aggregate over poses", "seeds": "Tune seeds", "duration_s": "Tune run length s"}


class OverPoses:
    """The "Aggregate" field and the "Tune over poses" button of a TunePanel."""

    def __init__(self, gui: viser.GuiApi, panel: Any):
        self.panel = panel
        self.aggregate = gui.add_text("Aggregate over poses", "worst",
                                      hint="worst (the worst pose), mean, or cvar:BETA (the mean "
                                           "of the worst 1-BETA of the poses), 0 < BETA < 1")
        self.button = gui.add_button("Tune over poses", icon=viser.Icon.WAND,
                                     hint="tune the gains for the aggregate over the Robustness "
                                          "map's pose grid (docs/robust-tuning.md)")
        self.button.on_click(lambda e: self.start(e.client))

    def grid_text(self) -> tuple[str, str]:
        g: Callable[[], tuple[str, str]] | None = self.panel.grid
        return g() if g is not None else ("-40:40:5", "-40:40:5")

    def request(self) -> RobustTuneRequest:
        """The robust tune the controls describe, checked (PresetError naming the field)."""
        try:
            tune = self.panel.request()
            yaw, pitch = self.grid_text()
            req = RobustTuneRequest(tune, str(yaw), str(pitch),
                                    parse_aggregate(str(self.aggregate.value)))
            grid = grid_of(req)
        except PresetError as exc:
            raise worded(exc, CONTROLS, "use the command line") from None
        need = self.estimate_s(req, grid)
        if need > tune.budget_s:
            text = (f"Budget s: {tune.budget_s:g} s cannot evaluate the preset once on the "
                    f"{len(grid.poses)} poses x {len(tune.seeds)} seeds (about {need:.0f} s, timed "
                    f"just now); raise the budget to {2 * need + 5:.0f} s or more, or use a "
                    f"smaller grid, fewer seeds or a shorter run length.")
            self.panel.status.content = f"**Not started.** {text}"
            raise PresetError([text])
        return req

    @staticmethod
    def estimate_s(req: RobustTuneRequest, grid: Any) -> float:
        """Seconds of one full-grid evaluation, from a short batch of the same size timed now."""
        t = req.tune
        probe = with_values(t.base, {"scenario.duration_s": _PROBE_S})
        members = [with_values(probe, {**camera_overrides(t.base, p), "noise.seed": s})
                   for p in grid.poses for s in t.seeds]
        t0 = time.perf_counter()
        run_batch(members)
        return (time.perf_counter() - t0) * t.duration_s / _PROBE_S

    def start(self, client: Any) -> bool:
        """Start the robust tune in the Tune folder's job; False (notified) if refused."""
        p = self.panel
        return p.job_controls.start(client, "Tune over poses", self.request, p._work,
                                    p._show_start)

    def show_start(self, req: RobustTuneRequest) -> str:
        """Ready the button; the status line while the job starts."""
        self.button.disabled = True
        return (f"Tuning {len(req.tune.keys)} keys over poses ({req.aggregate}), seeds "
                f"{list(req.tune.seeds)}, budget {req.tune.budget_s:g} s: starting its worker "
                "process…")

    def work(self, job: Job, req: RobustTuneRequest,
             progress: Callable[[TuneProgress], bool]) -> RobustResult:
        try:
            return run_in_process(robust_tune_worker, (req,), on_progress=progress,
                                  stop_requested=lambda: job.stop_requested)
        except PresetError as exc:  # a refusal found while it ran (the budget ended early)
            raise worded(exc, {**CONTROLS, "budget_s": "Budget s"}, "use the command line") \
                from None
        finally:  # done or failed: the button is back (the Tune folder's own are its controls')
            self.button.disabled = False

    def done(self, result: Any) -> None:
        """Add the grid's figures to the Tune folder's result line."""
        if isinstance(result, RobustResult) and result.summary:
            s = result.summary

            def px(v: float | None) -> str:
                return "-" if v is None else f"{v:.3g}"

            self.panel.status.content += (
                f"  \nOver {s['in_view']} poses (tuning seeds): caught {s['caught']}, worst "
                f"steady RMS {px(s['worst_steady_rms_px'])} px, median "
                f"{px(s['median_steady_rms_px'])} px.")
