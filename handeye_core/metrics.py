"""Metrics of a run, computed from its trace, and the check of a preset's [expect] table.

Definitions (errors are the true image error e = p - p*, never the noisy measurement):
- catch_up_s: the first time both |e_x| and |e_y| are under metrics.catch_px; except on a step
  task (below);
- steady_rms_px / steady_max_px: RMS and max of |e| per axis over t >= metrics.settle_s;
- reach_s: the time a step task stopped on reaching its last target; final_error_px: |e| at the end;
- effort_rms_mm_s / effort_max_mm_s: RMS and max of |u| per axis over the run;
- command_peak_mm_s: the peak speed |(u_x, u_y)| the law commanded, before the loop's limits cut
  it (the trace's u is the applied command); clipped_frames: the frames whose command a limit
  cut; both come from the kernel's online sums (a trace alone cannot give the first: None);
- image_peak_px: the largest |p| per axis over the run (the image spans ± half its size);
- events: per [[disturbance]] event (EventMetrics), over its window (its start to the next
  event's): the peak |e|, the recovery time until |e| stays under metrics.band_px, the integral
  of |e|;
- chatter_mm_s2: the total variation of u per second, sum |u[k] - u[k-1]| / duration, per axis.
  For a smooth command it equals the mean |du/dt|; a command that flips sign every step scores
  about 2 |u| / frame period, so it is large for chattering u and independent of the step size
  for smooth u.
A diverged run has no error, effort or chatter metrics (None), only the time and reason.

The step task's one rule (:func:`step_rule`: scenario.kind = "steps" with reach_px > 0, a task that
stops on reaching): the run is *reached*, and *caught up*, at the first frame where the measured
error ||pm - p*|| (what the controller sees, noise included) is under scenario.steps.reach_px on
the last waypoint; the kernel stops the run there. So catch_up_s = reach_s (None until reached),
and the "error now" a live view shows is that measured ||pm - p*|| (:func:`error_now_px`), so a
reached run never shows an error above reach_px. Headless metrics, sweeps, tuning and the
dashboard all take catch_up_s through :func:`catch_up_by_rule`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from . import laws
from .errors import Problem
from .live_metrics import LiveSummary
from .params import ExpectParams, MetricsParams, ScenarioParams
from .scenario_kinds import facts
from .status import RunStatus
from .trace import INDEX, Trace

Pair = tuple[float | None, float | None]


@dataclass(frozen=True)
class EventMetrics:
    """How a run took one disturbance event ([[disturbance]]), over its window: from its start
    to the next event's (or the run's end). |e| is the true image error's norm, px."""

    kind: str
    t0_s: float
    peak_px: float | None = None  # the largest |e| in the window
    recovery_s: float | None = None  # from t0 until |e| stays under metrics.band_px; None:
    # still over it when the window ended (or not reached yet); 0: never over it
    iae_px_s: float | None = None  # the integral of |e| over the window


def event_metrics(kind: str, t0: float, fdt: float, seen: bool, peak: float, iae: float,
                  n_out: int, last_out: float, out_now: bool) -> EventMetrics:
    """An event's metrics from its sums (kernel._events_add, or a trace's rows)."""
    if not seen:
        return EventMetrics(kind, t0)
    recovery = None if out_now else (last_out + fdt - t0 if n_out else 0.0)
    return EventMetrics(kind, t0, _num(peak), None if recovery is None else _num(recovery),
                        _num(iae))


def trace_event_metrics(trace: Trace, disturbance: list, band_px: float,
                        fdt: float) -> tuple[EventMetrics, ...]:
    """The events' metrics of a trace (the definitions kernel._events_add folds online)."""
    t = trace["t"]
    e = np.hypot(trace["p_x"] - trace["p_ref_x"], trace["p_y"] - trace["p_ref_y"])
    starts = [d.t0_s for d in disturbance] + [math.inf]
    out = []
    for k, d in enumerate(disturbance):
        inside = (t >= starts[k] - 1e-12) & (t < starts[k + 1] - 1e-12)
        w, we = t[inside], e[inside]
        over = ~(we < band_px)
        out.append(event_metrics(d.kind, d.t0_s, fdt, bool(inside.any()),
                                 float(np.max(we)) if len(we) else 0.0,
                                 float(np.sum(we) * fdt), int(over.sum()),
                                 float(w[over][-1]) if over.any() else 0.0,
                                 bool(over[-1]) if len(over) else False))
    return tuple(out)


@dataclass(frozen=True)
class Metrics:
    """What a run achieved. None means not defined for this run (never NaN)."""

    status: str  # a status.RunStatus word: "finished", "reached", "diverged", "lost" or "running"
    duration_s: float
    steps: int
    catch_up_s: float | None = None
    steady_rms_px: Pair = (None, None)
    steady_max_px: Pair = (None, None)
    reach_s: float | None = None
    final_error_px: float | None = None
    effort_rms_mm_s: Pair = (None, None)
    effort_max_mm_s: Pair = (None, None)
    chatter_mm_s2: Pair = (None, None)
    command_peak_mm_s: float | None = None  # peak |u| of the law's own command, before the limits
    clipped_frames: int = 0  # frames whose command the limits cut (command.py)
    image_peak_px: Pair = (None, None)  # the largest |p| per axis: how near the image's edge
    events: tuple[EventMetrics, ...] = ()  # one per [[disturbance]] event, in order
    diverged: bool = False
    diverged_at_s: float | None = None
    diverge_reason: str = ""
    lost_frames: int = 0  # image mode: frames without a detection (the law kept the last pm)
    lost_at_s: float | None = None  # image mode: when the run stopped on lost detection
    lost_reason: str = ""
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain JSON-ready dict (pairs as [x, y])."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, tuple):
                out[key] = list(value)
        return out


#: Judging a change, the rule written once: for each of these metrics LOWER IS BETTER (a run that
#: catches up sooner, errs less, commands less and chatters less is the better run). The
#: dashboard's differences against a pinned run and the tuner's cost both follow it.
LOWER_IS_BETTER: tuple[str, ...] = ("catch_up_s", "final_error_px", "steady_rms_px",
                                    "steady_max_px", "effort_rms_mm_s", "effort_max_mm_s",
                                    "chatter_mm_s2")


def judge(value: float | None, reference: float | None,
          rel_tol: float = 1e-9) -> tuple[float | None, str]:
    """(value - reference, verdict) of one metric against a reference run: verdict "better" when
    lower (:data:`LOWER_IS_BETTER`), "worse" when higher, "same" when equal (to ``rel_tol``),
    "" when either is undefined."""
    if value is None or reference is None:
        return None, ""
    delta = float(value) - float(reference)
    if abs(delta) <= rel_tol * max(abs(value), abs(reference), 1e-300):
        return delta, "same"
    return delta, "better" if delta < 0 else "worse"


def steady_window_problem(length_s: float, settle_s: float, consequence: str, source: str = "",
                          field: str = "duration_s", flag: str = "--duration") -> Problem | None:
    """The problem of runs of ``length_s`` that end before ``settle_s`` (no steady window, so no
    steady metric), or None when they leave one: of the job's run length ``field`` (set by the
    command line's ``flag``, "" when a preset key sets it), ``consequence`` says what the job
    would then lose, ``source`` names the preset."""
    if length_s > settle_s:
        return None
    return Problem(field, "", f"runs of {length_s:g} s end before metrics.settle_s = "
                   f"{settle_s:g} s, where the steady window starts: {consequence}; run longer "
                   f"than {settle_s:g} s", flag, source=source)


def step_rule(scenario: ScenarioParams) -> bool:
    """True when the step task's rule applies: a kind that may stop on reaching
    (scenario_kinds: reaches), with scenario.steps.reach_px > 0."""
    return facts(scenario.kind).reaches and scenario.steps.reach_px > 0


def catch_up_by_rule(scenario: ScenarioParams, catch_s: float | None, status: str,
                     event_t: float | None) -> float | None:
    """The catch-up time of a run under its task's rule (see the module docstring).

    ``catch_s`` is the first time both |e| are under catch_px (the rule of every other task);
    ``status`` and ``event_t`` say whether, and when, the run stopped on reaching.
    """
    if step_rule(scenario):
        return event_t if status == RunStatus.REACHED.word else None
    return catch_s


def error_now_px(scenario: ScenarioParams, row: np.ndarray | None) -> float | None:
    """The error "now" of a trace row: the measured ||pm - p*|| on a step task (the quantity its
    stop rule tests), else the true ||p - p*||; None without a row."""
    if row is None or len(row) == 0:
        return None
    if step_rule(scenario):
        v = math.hypot(row[INDEX["pm_x"]] - row[INDEX["p_ref_x"]],
                       row[INDEX["pm_y"]] - row[INDEX["p_ref_y"]])
    else:
        v = math.hypot(row[INDEX["p_x"]] - row[INDEX["p_ref_x"]],
                       row[INDEX["p_y"]] - row[INDEX["p_ref_y"]])
    return v if math.isfinite(v) else None


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def compute_metrics(trace: Trace, params: MetricsParams, status: str, event_t: float | None = None,
                    reason: str = "", end_t: float | None = None,
                    scenario: ScenarioParams | None = None) -> Metrics:
    """The metrics of a trace; event_t is the reach or divergence time (status says which).

    With ``scenario``, catch_up_s follows its task's rule (:func:`catch_up_by_rule`: reach_s on a
    step task); without it, the catch_px rule.

    ``duration_s`` is the simulated time the run covered: from the first row to ``end_t``, the
    simulation clock when it stopped (each row holds its command for one frame, so a finished
    60 s run covers 60 s, not the 59.999 s of its last row). Without end_t, the span of the rows.
    The chatter is the total variation of u over the span of the rows (n - 1 differences).
    """
    t = trace["t"]
    n = len(t)
    span_rows = float(t[-1] - t[0]) if n > 1 else 0.0
    duration = float(end_t - t[0]) if end_t is not None and n > 0 else span_rows
    if status == RunStatus.DIVERGED.word:
        return Metrics(status=status, duration_s=duration, steps=n, diverged=True,
                       diverged_at_s=event_t, diverge_reason=reason)
    ex = trace["p_x"] - trace["p_ref_x"]
    ey = trace["p_y"] - trace["p_ref_y"]
    ux, uy = trace["u_x"], trace["u_y"]
    if n == 0:
        return Metrics(status=status, duration_s=0.0, steps=0)
    inside = (np.abs(ex) < params.catch_px) & (np.abs(ey) < params.catch_px)
    catch = float(t[np.argmax(inside)]) if inside.any() else None
    if scenario is not None:
        catch = catch_up_by_rule(scenario, catch, status, event_t)
    steady = t >= params.settle_s
    if steady.any():
        rms = (_num(np.sqrt(np.mean(ex[steady] ** 2))), _num(np.sqrt(np.mean(ey[steady] ** 2))))
        mx = (_num(np.max(np.abs(ex[steady]))), _num(np.max(np.abs(ey[steady]))))
    else:
        rms = mx = (None, None)
    span = span_rows if span_rows > 0 else float("nan")
    chatter = (_num(np.sum(np.abs(np.diff(ux))) / span), _num(np.sum(np.abs(np.diff(uy))) / span))
    return Metrics(
        status=status, duration_s=duration, steps=n, catch_up_s=catch,
        steady_rms_px=rms, steady_max_px=mx,
        reach_s=event_t if status == RunStatus.REACHED.word else None,
        final_error_px=_num(math.hypot(ex[-1], ey[-1])),
        effort_rms_mm_s=(_num(np.sqrt(np.mean(ux**2))), _num(np.sqrt(np.mean(uy**2)))),
        effort_max_mm_s=(_num(np.max(np.abs(ux))), _num(np.max(np.abs(uy)))),
        chatter_mm_s2=chatter,
        image_peak_px=(_num(np.nanmax(np.abs(trace["p_x"]))), _num(np.nanmax(np.abs(trace["p_y"])))),
    )


def _worst(pair: Pair) -> float | None:
    return None if None in pair else max(pair)  # type: ignore[type-var]


def expect_values(m: Metrics) -> dict[str, float | None]:
    """The value each [expect] limit bounds (ExpectParams' keys but diverges), from a run's
    metrics: the worse axis of a per-axis metric. Both validating and measuring an [expect] read
    it, so a limit is always checked against what was measured for it."""
    return {
        "max_catch_up_s": m.catch_up_s,
        "max_steady_rms_px": _worst(m.steady_rms_px),
        "max_steady_max_px": _worst(m.steady_max_px),
        "max_reach_s": m.reach_s,
        "max_final_error_px": m.final_error_px,
        "max_effort_rms_mm_s": _worst(m.effort_rms_mm_s),
        "max_chatter_mm_s2": _worst(m.chatter_mm_s2),
        "max_command_peak_mm_s": m.command_peak_mm_s,
    }


@dataclass(frozen=True)
class Check:
    """One row of a preset's validation: a metric against its [expect] limit."""

    name: str
    value: float | None
    limit: float | bool
    ok: bool


def check_expect(m: Metrics, expect: ExpectParams) -> list[Check]:
    """Each [expect] limit against the metrics; a missing metric fails its limit."""
    checks = [Check("diverges", m.diverged, expect.diverges, m.diverged == expect.diverges)]
    if m.diverged:
        return checks
    if m.status == RunStatus.LOST.word:  # the marker was lost: never what a preset expects
        checks.append(Check("lost", m.lost_at_s, False, False))
    for name, value in expect_values(m).items():
        limit = getattr(expect, name)
        if limit is not None:
            checks.append(Check(name, value, limit, value is not None and value <= limit))
    return checks


def disturbance_gains(controller) -> tuple[float, float] | None:
    """(x, y) input gains of the law's observer model dp/dt = gain u + f (px/mm), whose total
    disturbance f its observer estimates (the trace's z3 column: the ADRC's z3, the LADRC's z2),
    as its facts name them (laws.LawFacts.observer_gain); None for a law without a disturbance
    observer (the IBVS laws, the PID)."""
    law = laws.facts(controller.kind)
    if not law.observer_gain:
        return None
    gains = []
    for name in law.observer_gain:
        value = controller
        for part in f"{law.table}.{name}".split(".")[1:]:  # below [controller]
            value = getattr(value, part)
        gains.append(float(value))
    x, y = gains
    return x, y


def total_disturbance(t: np.ndarray, p: np.ndarray, u: np.ndarray, gain: float,
                      window_s: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """The true total disturbance of one image axis, px/s: f = dp/dt - gain u, what an ESO of
    the model dp/dt = gain u + f estimates, from rows at times t (s) of the true position p (px)
    and the applied command u (mm/s, held over each interval): the finite difference over each
    interval, then its mean over ``window_s`` (the command chatters faster than an observer
    follows). Returns (the intervals' mid times, f); rows may be decimated (the difference is
    then the mean velocity between them)."""
    t, p, u = (np.asarray(a, dtype=float) for a in (t, p, u))
    if len(t) < 2:
        return np.zeros(0), np.zeros(0)
    dt = np.diff(t)
    f = np.diff(p) / np.where(dt > 0, dt, np.nan) - gain * u[:-1]
    step = float(np.median(dt))
    n = max(1, int(round(window_s / step))) if step > 0 else 1
    if n > 1 and len(f) >= n:
        f = np.convolve(f, np.ones(n) / n, mode="same")
    return t[:-1] + 0.5 * dt, f

class RunningMetrics:
    """:func:`compute_metrics`' error, effort and chatter figures, folded chunk by chunk.

    Constant memory: the dashboard's "since the last change" column keeps its meaning however long
    the run goes on after the change, where a ring buffer would cover only its last rows. The
    definitions are those of :func:`compute_metrics` (the test oracle), over every row added.
    """

    def __init__(self, params: MetricsParams):
        self.params = params
        self.rows = 0
        self.t_last = 0.0
        self._t_first: float | None = None
        self._catch: float | None = None
        self._steady = 0
        self._e2 = np.zeros(2)  # sum of e^2 over t >= settle_s, per axis
        self._emax = np.full(2, -np.inf)  # max |e| over t >= settle_s
        self._u2 = np.zeros(2)  # sum of u^2 over every row
        self._umax = np.full(2, -np.inf)
        self._du = np.zeros(2)  # sum |u[k] - u[k-1]|
        self._u_prev: np.ndarray | None = None
        self._e_last = np.zeros(2)

    def add(self, rows: np.ndarray) -> None:
        """Fold trace rows (trace.COLUMNS first, oldest first) into the sums."""
        if not len(rows):
            return
        t = rows[:, INDEX["t"]]
        e = np.stack([rows[:, INDEX["p_x"]] - rows[:, INDEX["p_ref_x"]],
                      rows[:, INDEX["p_y"]] - rows[:, INDEX["p_ref_y"]]], axis=1)
        u = rows[:, [INDEX["u_x"], INDEX["u_y"]]]
        if self._t_first is None:
            self._t_first = float(t[0])
        if self._catch is None:
            inside = np.all(np.abs(e) < self.params.catch_px, axis=1)
            if inside.any():
                self._catch = float(t[np.argmax(inside)])
        steady = t >= self.params.settle_s
        if steady.any():
            self._steady += int(steady.sum())
            self._e2 += np.sum(e[steady] ** 2, axis=0)
            self._emax = np.maximum(self._emax, np.max(np.abs(e[steady]), axis=0))
        self._u2 += np.sum(u ** 2, axis=0)
        self._umax = np.maximum(self._umax, np.max(np.abs(u), axis=0))
        with_prev = u if self._u_prev is None else np.vstack([self._u_prev, u])
        self._du += np.sum(np.abs(np.diff(with_prev, axis=0)), axis=0)
        self._u_prev = u[-1:].copy()
        self._e_last = e[-1].copy()
        self.rows += len(rows)
        self.t_last = float(t[-1])

    def summary(self, status: str, event_t: float | None = None,
                scenario: ScenarioParams | None = None) -> LiveSummary | None:
        """The figures of every row added so far (None before the first row)."""
        if self.rows == 0 or self._t_first is None:
            return None

        def pair(a: np.ndarray) -> Pair:
            return _num(a[0]), _num(a[1])

        catch = self._catch
        if scenario is not None:
            catch = catch_up_by_rule(scenario, catch, status, event_t)
        if self._steady:
            rms, mx = pair(np.sqrt(self._e2 / self._steady)), pair(self._emax)
        else:
            rms = mx = (None, None)
        span = self.t_last - self._t_first
        chatter = pair(self._du / span) if span > 0 else (None, None)
        return LiveSummary(self.t_last, self.rows, catch, rms, mx,
                           _num(math.hypot(*self._e_last)), pair(np.sqrt(self._u2 / self.rows)),
                           pair(self._umax), chatter)
