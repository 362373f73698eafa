"""The live metrics table: a column per run, differences against the pinned run, the tuner's cost.

Against a pinned reference, a "Δ vs pinned" column shows live minus pinned for each metric, signed
and coloured by the core's one rule (handeye_core.metrics.LOWER_IS_BETTER, judge): green better,
red worse. Every run also shows the tuner's cost (handeye_core.tune.summary_cost with the default
weights, named under the table), so a change is judged by one figure as the tuner judges it.

A figure that is not defined yet says why instead of showing a number: before the steady window
(t >= metrics.settle_s) the steady figures and the cost read "settling (until t = 10 s)"; a run
that ends before the window never has them and says so; a run that has not caught up yet shows
"not caught up yet" as its cost, not the penalty a failed run gets. A pinned run of another set-up
(its task, camera, robot, timing or metrics differ, not only its controller) has no Δ column: the
column says which sections differ.
"""

from __future__ import annotations

import numpy as np

from handeye_core.live_metrics import LiveSummary
from handeye_core.metrics import error_now_px, judge, step_rule
from handeye_core.params import Preset
from handeye_core.status import RunStatus
from handeye_core.tune import CostWeights, summary_cost

from app.runtime.runner import RunView, run_state

BETTER, WORSE, SAME = "#1a7f37", "#cf222e", "#6e7781"  # green, red, grey
COST_WEIGHTS = CostWeights()  # the tuner's defaults: the cost shown is the one `tune` minimises


def diff_cell(value: float | None, reference: float | None) -> str:
    """One signed, coloured difference (value - reference) by the lower-is-better rule."""
    delta, verdict = judge(value, reference)
    if delta is None:
        return "—"
    colour = {"better": BETTER, "worse": WORSE}.get(verdict, SAME)
    sign = "+" if delta > 0 else ("−" if delta < 0 else "±")
    return f'<span style="color: {colour}">{sign}{abs(delta):.3g}</span>'


def run_cost(m: LiveSummary, state: str) -> float:
    """The tuner's cost of a run so far (px)."""
    return summary_cost(m, COST_WEIGHTS, diverged=state == RunStatus.DIVERGED.word)


#: The sections two runs must share for a Δ between them to mean something: the task and how it
#: is measured (the controller may differ, that is what is compared; noise is the same seed).
COMPARABLE_SECTIONS = ("camera", "marker", "robot", "arm", "scenario", "sim", "metrics")


def incomparable(live: Preset, reference: Preset) -> list[str]:
    """The sections of COMPARABLE_SECTIONS in which two runs' presets differ ([] : comparable)."""
    return [s for s in COMPARABLE_SECTIONS if getattr(live, s) != getattr(reference, s)]


def undefined_why(m: LiveSummary, state: str, preset: Preset) -> str | None:
    """Why a run's steady figures are not defined (yet), or None when they are."""
    if None not in m.steady_rms_px:
        return None
    settle, length = preset.metrics.settle_s, preset.scenario.duration_s
    if state == RunStatus.DIVERGED.word:
        return "diverged"
    if length <= settle:
        return f"none: the run ({length:g} s) ends before the steady window (t ≥ {settle:g} s)"
    if m.t_s < settle:
        return f"settling (until t = {settle:g} s)"
    return None


def cost_cell(m: LiveSummary, state: str, preset: Preset) -> str:
    """The tuner's cost of a run so far, or why it has none yet (never the failed-run penalty
    for a run that is only young)."""
    cost = run_cost(m, state)
    if state == RunStatus.DIVERGED.word:
        return f"{_fmt(cost)} (diverged)"
    why = undefined_why(m, state, preset)
    if why is not None:
        return why
    if m.catch_up_s is None:
        return "not caught up yet" if state in ("playing", "paused") else \
            f"{_fmt(cost)} (never caught up)"
    return _fmt(cost)


def _fmt(v: float | None, unit: str = "", digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}g} {unit}".strip()


_PAIRS = (("steady RMS e", "steady_rms_px", "px"), ("steady max e", "steady_max_px", "px"),
          ("effort RMS u", "effort_rms_mm_s", "mm/s"), ("chatter of u", "chatter_mm_s2", "mm/s²"))


def _error_now(view: RunView, rows: np.ndarray | None) -> float | None:
    """The "error now" of the last row, by the task's rule (handeye_core.metrics.error_now_px)."""
    return error_now_px(view.preset.scenario, None if rows is None or not len(rows) else rows[-1])


def metrics_markdown(m: LiveSummary, view: RunView) -> str:
    """The metrics readout: one table, a column per run, all from the one RunView.

    Columns: the live run, the live run since its last change (if any), the pinned reference (if
    pinned), the compared run (if chosen). On a step task that stops on reaching, "reached",
    "catch-up" and "error now" follow the core's one rule (handeye_core.metrics: step_rule,
    catch_up_by_rule, error_now_px): reached = caught up at the first frame where the measured
    ‖pm − p*‖ is under reach_px on the last waypoint, and "error now" is that measured error, so a
    reached run always shows an error under reach_px.
    """
    state = view.state
    if view.status == RunStatus.DIVERGED.word:
        head = f"**Diverged** at t = {view.t:.2f} s — {view.reason}"
    elif view.status == RunStatus.LOST.word:
        head = f"**Lost** at t = {view.event_t:.2f} s — {view.reason}"
    else:
        head = f"**t = {view.t:.1f} s** · {state}"
    # (header, summary, state word, rows for the measured error, its preset)
    runs: list[tuple[str, LiveSummary, str, np.ndarray | None, Preset]] = [
        (f"live ({view.preset.controller.kind})", m, state, view.rows, view.preset)]
    if view.since is not None and view.changes:
        runs.append((f"since {view.changes[-1].t_s:.1f} s", view.since, state, view.rows,
                     view.preset))
    ref = view.reference
    differ = incomparable(view.preset, ref.preset) if ref is not None else []
    if ref is not None:
        ref_state = run_state(ref.status, view.playing) if ref.rerun else "as pinned"
        runs.append(("pinned", ref.metrics, ref_state, ref.history, ref.preset))
    g = view.compared
    if g is not None:
        runs.append((f"{g.name} ({g.preset.controller.kind})", g.metrics,
                     run_state(g.status, view.playing), g.rows, g.preset))
    pinned = ref is not None and not differ  # the "Δ vs pinned" column follows the pinned one
    at = next(i for i, r in enumerate(runs) if r[0] == "pinned") + 1 if pinned else 0
    heads = [r[0] for r in runs]
    if pinned:
        heads.insert(at, "Δ vs pinned")
    lines = ["| metric | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]

    def row(label: str, cells: list[str], diff: str = "") -> None:
        if pinned:
            cells = cells[:at] + [diff] + cells[at:]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")

    live_m, ref_m = m, (ref.metrics if pinned else None)

    row("state", [_state_md(r[2]) for r in runs], "")
    steps = step_rule(view.preset.scenario)
    row("reached = catch-up [s]" if steps else "catch-up [s]",
        [_fmt(r.catch_up_s) if r.catch_up_s is not None else "not yet" for _, r, *_ in runs],
        diff_cell(live_m.catch_up_s, ref_m.catch_up_s) if pinned else "")
    if steps:
        now = [_error_now(view, r[3]) for r in runs]
        row("error now ‖pm − p*‖ [px]", [_fmt(v) for v in now],
            diff_cell(now[0], now[at - 1]) if pinned else "")
    else:
        row("error now ‖e‖ [px]", [_fmt(r.final_error_px) for _, r, *_ in runs],
            diff_cell(live_m.final_error_px, ref_m.final_error_px) if pinned else "")
    whys = [undefined_why(r[1], r[2], r[4]) for r in runs]
    for label, attr, unit in _PAIRS:  # "x / y" in one cell keeps the table short
        diff = ""
        if pinned:
            a, b = getattr(live_m, attr), getattr(ref_m, attr)
            diff = f"{diff_cell(a[0], b[0])} / {diff_cell(a[1], b[1])}"
        steady = attr.startswith("steady")
        row(f"{label} [{unit}]",
            [why if steady and why is not None else
             f"{_fmt(getattr(r, attr)[0])} / {_fmt(getattr(r, attr)[1])}"
             for (_, r, *_), why in zip(runs, whys)],
            diff)
    costs = [run_cost(r[1], r[2]) for r in runs]
    defined = [undefined_why(r[1], r[2], r[4]) is None and r[1].catch_up_s is not None
               for r in runs]
    row("**tuner cost** [px]", [cost_cell(r[1], r[2], r[4]) for r in runs],
        diff_cell(costs[0], costs[at - 1]) if pinned and defined[0] and defined[at - 1] else
        ("—" if pinned else ""))
    if view.preset.robot.speed_limit_mm_s > 0:  # the limit is on: say how often it cut
        row("clipped frames", ["—" if r[0].startswith("since") else
                                f"{r[1].clipped_frames} / {r[1].steps}" for r in runs], "")
    pm = view.preset.metrics
    note = f"Pairs are x / y. Steady = t ≥ {pm.settle_s:g} s."
    note += (f" Tuner cost = {COST_WEIGHTS.describe().split(';')[0]} (the weights `tune` uses; "
             f"{COST_WEIGHTS.fail:g} for a run that fails).")
    if pinned:
        note += (" Lower is better for every metric and the cost: Δ = live − pinned, "
                 f'<span style="color: {BETTER}">green better</span>, '
                 f'<span style="color: {WORSE}">red worse</span>.')
    if steps:
        reach = view.preset.scenario.steps.reach_px
        note += (f" Step task, one rule: reached = caught up at the first frame with measured "
                 f"‖pm − p*‖ < {reach:g} px on the last waypoint (the run stops there); "
                 f"error now is that measured ‖pm − p*‖.")
    else:
        note += f" Catch-up = both |e_x| and |e_y| < {pm.catch_px:g} px."
    if view.since is not None and view.changes:
        note += " \"since\": every row after the last change."
    if view.preset.robot.speed_limit_mm_s > 0:
        note += (f" Clipped frames: frames whose command the speed limit "
                 f"({view.preset.robot.speed_limit_mm_s:g} mm/s) or a workspace face cut.")
    if differ:
        note += (f"\n\n**No Δ vs pinned: not comparable**, the pinned run's "
                 f"{', '.join(differ)} differ from the live run's (only the controller may).")
    if g is not None and g.status == RunStatus.DIVERGED.word:
        note += f"\n\n{g.name} diverged: {g.reason}"
    return f"{head}\n\n" + "\n".join(lines) + f"\n\n{note}"


def _state_md(state: str) -> str:
    return f"**{state}**" if state in (RunStatus.DIVERGED.word, "error", RunStatus.LOST.word) else state
