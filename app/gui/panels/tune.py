"""Tune: differential evolution of the ADRC gains (handeye_core.tune) in the background.

The search runs in a child process (:mod:`app.runtime.processes`): in a thread it shared the
server's interpreter lock with the live run and could end a 15 s budget before its first generation.
Before starting, the time of the first generation is estimated (a short batch of the same size,
timed now); a budget that cannot finish it is refused, saying what would. "Apply" is offered only
when the search lowered the cost.

The gains to tune are typed as names (``all``, or e.g. ``r, k0, j_hat``), tied over both axes or
per axis; the budget, seeds and run length default to :func:`handeye_core.tune.tune`'s own
defaults. The search runs on a snapshot of the on-screen preset in a :class:`~app.runtime.jobs.Job`
thread, with a progress bar (budget used, generation, best cost) and Stop (the best so far is
kept). "Apply" puts the tuned gains on screen through the editor, with the provenance in
``meta.tuned``, so the panel shows they differ from the loaded preset and "Save preset" keeps
where they came from.
"""

from __future__ import annotations

import inspect
from typing import Any

import viser

from handeye_core.laws import LAWS, facts, tune_refusal
from handeye_core.presets import PresetError
from handeye_core.sweep import expand_values, with_values
from handeye_core.tune import (DEFAULT_GAINS, DEFAULT_SEEDS, FOV_MARGIN_PX, TuneProgress,
                               TuneResult, check_tune, cost_text, dims_for, hard_limits, tune,
                               tuning_seeds)

from app.gui.panels.robust_tune import OverPoses
from app.gui.problems import worded
from app.gui.widgets.job_controls import JobControls, JobPanel
from app.gui.widgets.notify import notify
from app.runtime.editor import PresetEditor
from app.runtime.jobs import Job
from app.runtime.processes import run_in_process
from app.runtime.robust_tuning import RobustTuneRequest
from app.runtime.tuning import TuneRequest, estimate_first_generation_s, generation_sets, \
    tune_worker

_DEFAULTS = {k: v.default for k, v in inspect.signature(tune).parameters.items()}
def gain_names(kind: str) -> dict[str, str]:
    """{name: key} of the gains the law names for tune (laws.LawFacts.tune): k0 ->
    controller.*.k0, kp -> controller.pid.*.kp (the part after the axis)."""
    return {key.partition("*.")[2] or key.rsplit(".", 1)[-1]: key for key in facts(kind).tune}


def tune_keys(text: str, tie: bool, kind: str = LAWS[0].kind) -> tuple[str, ...]:
    """Dotted keys from ``all`` or comma-separated gain names of the law ``kind``; PresetError
    naming a bad one."""
    known = gain_names(kind)
    names = [n.strip() for n in text.replace(";", ",").split(",") if n.strip()]
    if not names or names == ["all"]:
        names = list(known)
    bad = [n for n in names if n not in known]
    if bad:
        raise PresetError([f"Gains: unknown gain {', '.join(map(repr, bad))} of {kind} (names: "
                           f"{', '.join(known)} or all)"])
    tied = [known[n] for n in names]
    if tie:
        keys = tuple(tied)
    else:
        keys = tuple(dict.fromkeys(k.replace("*", axis) for axis in ("x", "y") for k in tied))
    dims_for(keys)  # every key must have a box from the models
    return keys


class TunePanel(JobPanel):
    """The "Tune" folder: gains, tie, budget, seeds, run length; Tune / Stop; result; Apply."""

    tune_button = JobPanel.run_button

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, server: Any,
                 executor: Any = None, grid: Any = None):
        self.editor, self.server = editor, server
        self.grid = grid  # () -> the Robustness view's (yaw, pitch) texts, for "Tune over poses"
        self.executor = executor  # None: in-process; else the cluster serve was given
        self.gains = gui.add_text(
            "Gains", "all", hint="gains to tune: all, or comma-separated names of "
                                 + "; ".join(f"{law.kind}: {', '.join(gain_names(law.kind))}"
                                             for law in LAWS if law.tunable))
        self.tie = gui.add_checkbox("Same gains on X and Y", DEFAULT_GAINS[0].startswith(
            "controller.*."), hint="tune one value per gain for both axes (else X and Y apart)")
        self.budget = gui.add_number("Budget s", float(_DEFAULTS["budget_s"]), min=0.1,
                                     hint="wall-clock time the search may take (its worker "
                                          "process starts first, in a few seconds)")
        self.seeds = gui.add_slider("Tune seeds", 1, 8, 1, DEFAULT_SEEDS,
                                    hint="noise seeds the cost is averaged over: the preset's "
                                         "seed + 1 .. + K (not the live seed)")
        self.run_length = gui.add_number("Tune run length s", float(_DEFAULTS["duration_s"]),
                                         min=0.1, hint="simulated seconds of each tuning run "
                                                       "(must exceed metrics.settle_s)")
        # The hard limits, as tune's --max-speed-mm-s and --fov-margin-px (docs/tuning.md).
        self.max_speed = gui.add_number(
            "Max speed mm/s", 0.0, min=0.0,
            hint="hard limit: the peak speed the law may command on every tuning run; 0: the "
                 "preset's robot.speed_limit_mm_s (none when it is 0)")
        self.fov_margin = gui.add_number(
            "FOV margin px", FOV_MARGIN_PX, min=0.0,
            hint="hard limit: the hand's image stays this far inside the image's edge")
        self.job_controls = JobControls(
            gui, server, "tune", run="Tune", stop="Stop tuning", run_icon=viser.Icon.WAND,
            busy="a tuning run is already going", failed="Tuning failed", on_done=self._on_done,
            status="Cost (px): mean steady RMS + weights on catch-up and chatter, over the "
                   "seeds; see docs/tuning.md.")
        self.over_poses = OverPoses(gui, self)
        self.apply_button = gui.add_button("Apply tuned gains", disabled=True,
                                           hint="put the tuned gains on screen (then save them "
                                                "as a preset in the Presets tab)")
        self.result: TuneResult | None = None
        self._loads = editor.loads  # the Load its shown result belongs to
        self._tuned_on = editor.loaded_name  # the preset it was tuned on
        editor.add_load_listener(self._on_load)
        self.tune_button.on_click(lambda e: self.start(e.client))
        self.apply_button.on_click(lambda e: self.apply(e.client))

    def _on_load(self, name: str) -> None:
        """A result tuned on the preset before a Load is not offered for the one loaded now."""
        if self.result is None:
            return  # nothing shown to clear (a tune still going is labelled when it ends)
        was = self._tuned_on
        self.result = None
        self.apply_button.disabled = True
        self.status.content = (f"Cleared by Load of **{name}**: the last tuning result was of "
                               f"{was}. Press Tune to tune {name}.")

    def request(self) -> TuneRequest:
        """The tuning run the controls describe, validated (PresetError naming the field)."""
        base = self.editor.preset
        refusal = tune_refusal(base.controller.kind)  # a law naming no gains, before its names
        if refusal:
            raise PresetError([refusal])
        keys = tune_keys(str(self.gains.value), bool(self.tie.value), base.controller.kind)
        budget, length = float(self.budget.value), float(self.run_length.value)
        try:  # what the CLI asks too
            check_tune(base, length)
        except PresetError as exc:
            raise worded(exc, {"duration_s": "Tune run length s"}) from None
        if not budget > 0:
            raise PresetError([f"Budget s: must be > 0 (got {budget:g})"])
        with_values(base, {"scenario.duration_s": length})  # validates the length
        k = int(self.seeds.value)
        seeds = tuple(tuning_seeds(base, k))
        speed = float(self.max_speed.value)
        try:  # what the CLI asks too; the problem names this folder's control
            limits = hard_limits(base, speed if speed > 0 else None, float(self.fov_margin.value))
        except PresetError as exc:
            raise worded(exc, {"max_speed_mm_s": "Max speed mm/s",
                               "fov_margin_px": "FOV margin px"}) from None
        return TuneRequest(base, self.editor.loaded_name, keys, seeds, budget, length, limits)

    def start(self, client: Any) -> bool:
        """Start tuning in the background; False (with a notification) if refused."""
        return self.job_controls.start(client, "Tune", self._checked_request, self._work,
                                   self._show_start)

    def _checked_request(self) -> TuneRequest:
        """request(), and a budget that can finish one generation (PresetError if not)."""
        req = self.request()
        self.check_budget(req)
        return req

    def check_budget(self, req: TuneRequest) -> None:
        """PresetError when the budget cannot finish one generation (nothing could improve)."""
        need = estimate_first_generation_s(req)
        if need > req.budget_s:
            n = generation_sets(req.keys)
            text = (f"Budget s: {req.budget_s:g} s cannot finish one generation: about "
                    f"{need:.0f} s for the base and {n} parameter sets x {len(req.seeds)} seeds x "
                    f"{req.duration_s:g} s runs (timed just now). Raise the budget to "
                    f"{1.3 * need + 2:.0f} s or more, or tune fewer gains, seeds or a shorter run "
                    f"length.")
            self.status.content = f"**Not started.** {text}"
            raise PresetError([text])

    def _show_start(self, req: Any) -> str:
        self._loads = self.editor.loads
        self._tuned_on = getattr(req, "base_name", self.editor.loaded_name)
        self.result = None  # the previous one is no longer what the panel offers to apply
        self.apply_button.disabled = True
        if isinstance(req, RobustTuneRequest):
            return self.over_poses.show_start(req)
        return (f"Tuning {len(req.keys)} keys on seeds {list(req.seeds)}, budget "
                f"{req.budget_s:g} s: starting its worker process…")

    def _work(self, job: Job, req: Any) -> TuneResult:
        def progress(p: TuneProgress) -> bool:
            used = p.elapsed_s  # of the search itself (the child's start-up is not counted)
            return self.job_controls.report(used / req.budget_s, lambda: (
                f"Tuning: {used:.1f} / {req.budget_s:g} s · generation {p.generation} · "
                f"{p.evaluations} sets · cost {cost_text(p.base_cost)} → best "
                f"**{cost_text(p.best_cost)}**"))

        if isinstance(req, RobustTuneRequest):
            return self.over_poses.work(job, req, progress)
        if self.executor is not None:
            # On a cluster the evaluations run on the workers: the search itself is light and
            # stays in this thread (it must, to reach the cluster's client).
            return tune(req.base, req.keys, list(req.seeds), budget_s=req.budget_s,
                        duration_s=req.duration_s, base_name=req.base_name, progress=progress,
                        executor=self.executor, limits=req.limits)
        # In-process, the search runs in a child process, away from the live run's interpreter
        # lock (in a thread it made almost no progress while the run played).
        return run_in_process(tune_worker, (req,), on_progress=progress,
                              stop_requested=lambda: job.stop_requested)

    def _on_done(self, result: TuneResult) -> None:
        if self.editor.loads != self._loads:  # another preset was loaded while it ran
            self.result = None
            self.apply_button.disabled = True
            self.status.content = (f"Tuned **{self._tuned_on}** (cost "
                                   f"{cost_text(result.cost_before)} → "
                                   f"{cost_text(result.cost_after)} px), but "
                                   f"**{self.editor.loaded_name}** was loaded meanwhile: not "
                                   "offered to apply. Tune again on this preset.")
            return
        stopped = " (**stopped**; best so far)" if result.stopped else ""
        values = ", ".join(f"{k.split('.', 1)[1]} = {v:.4g}" for k, v in result.values.items())
        self.status.content = (f"Cost **{cost_text(result.cost_before)} → "
                               f"{cost_text(result.cost_after)}** px after {result.evaluations} "
                               f"sets, {result.generations} generations, "
                               f"{result.elapsed_s:.1f} s{stopped}.  \n{values}")
        if result.bounds_hint:  # the range is widened on the command line (tune --range)
            self.status.content += f"  \n{result.bounds_hint} (on the command line)."
        improved = result.cost_after < result.cost_before
        if not improved:
            self.status.content += ("  \n**No improvement** within the budget: nothing to apply "
                                    "(raise the budget or tune fewer gains).")
        self.apply_button.disabled = not improved
        self.over_poses.done(result)
        self.result = result  # last: whoever sees the result sees the panel that shows it

    def apply(self, client: Any) -> list[str]:
        """Put the tuned gains (and meta.tuned) on screen through the editor; returns problems."""
        r = self.result
        if r is None:
            problems = ["no tuning result yet"]
        elif not r.cost_after < r.cost_before:
            problems = [f"the tuning run found nothing better than the gains on screen (cost "
                        f"{r.cost_before:.4g} px)"]
        else:
            updates: dict[str, Any] = expand_values(r.values)
            tuned = r.preset.meta.tuned
            if tuned is not None:  # kept so a saved preset says where its gains came from
                updates["meta.tuned"] = tuned.model_dump(mode="json")
                updates["meta.description"] = r.preset.meta.description
            problems = self.editor.change(updates)
        if problems:
            notify(client, "Apply refused", "\n".join(problems), ok=False)
        else:
            notify(client, "Tuned gains applied", "They differ from the loaded preset now: save "
                   "them in the Presets tab.")
        return problems
