"""Margins of the nonlinear loop, measured: how far a preset is from failing, one knob at a time.

The rule (:func:`judge`), the same for every margin: a run *holds* when it finishes (status
"finished", or "reached" on a step task), catches up (catch_up_s defined) and its worse axis's
steady RMS is at most ``band_px``. A margin is the last value of one knob, moved away from the
preset's own, at which the run still holds, found on a grid of stated resolution; the next grid
value (``outside``) does not hold. Both were run by the search and are what a fresh run gives
(the runs are deterministic: the preset's noise seed).

The margins (their names are the JSON's):

- ``jhat_factor``: [lo, hi], one factor on both axes' Jacobian estimate (the ADRC's
  controller.x/y.j_hat, the LADRC's controller.ladrc.x/y.b0, Broyden's start estimate
  controller.broyden.j0; the calibrated IBVS has no such estimate: not applicable), on a
  geometric grid (ratio RATIO) from 1 to 1/FACTOR_END and FACTOR_END;
- ``delay_frames_max``: the largest camera.delay_frames (extra frames of measurement delay), grid 1;
- ``noise_sigma_px_max``: the largest noise.sigma_px (noise.clip_px kept), grid NOISE_STEP_PX;
- ``speed_limit_mm_s_min``: the smallest robot.speed_limit_mm_s, on a geometric grid down from the
  base run's peak command (a limit at or above it changes nothing) or the preset's own limit;
- ``pose_cone_deg``: the largest half-angle θ of a cone of camera orientations about the nominal
  one: the camera swung around its pivot (handeye_core.poses) so its optical axis tilts by θ
  towards DIRECTIONS evenly spaced azimuths; θ holds when every one of them holds. A pose whose
  camera does not see the hand's start does not hold. Grid CONE_STEP_DEG.

The search (:func:`search`): each margin's grid is indexed from 0 (the preset's own value, which
must hold: else :class:`BaseFails` before any other run) to its end n. Each round every unfinished
margin proposes up to ``candidates`` indices in its open bracket (a k-section), all of them run as
one batch; the bracket moves to the first failing candidate from the held side. The worst-case
count of runs is known before any run (:func:`plan`), so a job is sized and refused up front.

Nothing claims that every value between the preset's and the margin holds: the loop is nonlinear,
and the margin is the boundary the bisection found, held on its inside and failing just outside.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from .batch import run_batch
from .errors import PresetError, Problem
from .laws import facts
from .limits import (BATCH_STEPS_PER_S, MAX_JOB_STEPS, check_steps, run_steps, size_label,
                     weighted_steps)
from .metrics import Metrics, steady_window_problem
from .params import JACOBIAN_MAX, CameraParams, Preset
from .poses import Pose, camera_overrides, hand_problem, nominal_distance
from .presets import to_dict
from .section import field_info
from .sweep import data_with_values
from .status import COMPLETED, RunStatus

#: The margins, in the order they are searched and shown (the JSON's names).
NAMES: tuple[str, ...] = ("jhat_factor", "delay_frames_max", "noise_sigma_px_max",
                          "speed_limit_mm_s_min", "pose_cone_deg")
DEFAULT_BAND_PX = 5.0  # worse-axis steady RMS a run may hold, px
DEFAULT_CANDIDATES = 4  # values of each margin run per round (a k-section)
RATIO = 1.02  # geometric grid step of the Ĵ factor and the speed limit (2 %)
FACTOR_END = 1000.0  # the Ĵ factor is searched over [1/FACTOR_END, FACTOR_END]
SPEED_SPAN = 1000.0  # the speed limit is searched down to its start / SPEED_SPAN
NOISE_STEP_PX = 0.1
NOISE_END_PX = 50.0  # 10 x the default noise.clip_px: past it a clipped noise barely changes
CONE_STEP_DEG = 0.5
CONE_END_DEG = 90.0
DEFAULT_DIRECTIONS = 8  # azimuths of the cone tested at each half-angle
#: The largest camera.delay_frames, from the schema (one source of truth).
DELAY_MAX = int(field_info(CameraParams, "delay_frames")["le"])


class BaseFails(PresetError):
    """The preset does not hold the rule itself: no margin can be measured from it."""


# -- the rule -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Verdict:
    """Whether one run (or one cone angle: all its runs) holds, why not, and what it measured."""

    holds: bool
    reason: str = ""  # why it does not hold ("" when it does)
    catch_up_s: float | None = None  # the worst over the runs of a cone angle
    rms_px: float | None = None  # worse-axis steady RMS, the worst over a cone angle's runs
    where: dict[str, Any] = field(default_factory=dict)  # the overrides of the failing run


def worse_rms(m: Metrics) -> float | None:
    """The worse axis's steady RMS of a run, px (None when undefined)."""
    return None if None in m.steady_rms_px else max(m.steady_rms_px)  # type: ignore[type-var]


def judge(m: Metrics, band_px: float) -> Verdict:
    """The rule of every margin (module docstring) for one run's metrics."""
    rms = worse_rms(m)
    if m.diverged:
        why = f"diverged at t = {m.diverged_at_s:.3g} s ({m.diverge_reason})"
    elif m.status not in COMPLETED:
        why = f"did not finish ({m.status})"
    elif m.catch_up_s is None:
        why = "never caught up"
    elif rms is None:
        why = "no steady RMS (the run ended before metrics.settle_s)"
    elif not rms <= band_px:
        why = f"worse-axis steady RMS {_above(rms, band_px)} px > {band_px:g} px"
    else:
        return Verdict(True, "", m.catch_up_s, rms)
    return Verdict(False, why, m.catch_up_s, rms)


def _above(x: float, bound: float) -> str:
    """``x`` in the fewest digits (3 or more) that still read above ``bound``."""
    for digits in range(3, 17):
        text = f"{x:.{digits}g}"
        if float(text) > bound:
            return text
    return repr(x)


def _nice(x: float) -> float:
    """A grid value kept to 4 significant digits: what is run is what is printed."""
    return float(f"{x:.4g}")


# -- the knobs ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Axis:
    """One searched knob: grid index 0 is the preset's own value, ``n`` the search's end.

    ``value_at(i)`` is the knob's value at index i; ``runs_at(i)`` the overrides of each run
    that value needs (several for a cone angle), or a string when a run cannot be made (a pose
    out of view: that value does not hold).
    """

    name: str  # a margin's name, "jhat_factor" searched twice: ".lo" and ".hi"
    n: int
    value_at: Callable[[int], float]
    runs_at: Callable[[int], list[dict[str, Any] | str]]
    resolution: str  # the grid's step, in words
    keys: str  # what it sets, in words
    per_value: int = 1  # runs per value


def jhat_keys(preset: Preset) -> tuple[dict[str, Any], str] | str:
    """The base values of the Jacobian estimate the factor scales, and its name; or why the law
    has none (a string)."""
    kind = preset.controller.kind
    law = facts(kind)
    if not law.jacobian:
        where = f" ({law.table}.calibration)" if law.calibration else ""
        return (f"not applicable: controller.kind = {kind!r} computes its Jacobian from the "
                f"camera model each frame{where}, it has no estimate to scale")
    values: dict[str, Any] = {}
    for name in law.jacobian:  # the law's Jacobian estimate (laws.LawFacts.jacobian)
        value: Any = preset
        for part in f"{law.table}.{name}".split("."):
            value = getattr(value, part)
        values[f"{law.table}.{name}"] = list(value) if isinstance(value, tuple) else value
    words = " and ".join(values)
    if law.jacobian_note:  # the Broyden's: "the start of the online estimate"
        words += f" ({law.jacobian_note})"
    return values, words


def _scaled(base: dict[str, Any], f: float) -> dict[str, Any]:
    return {k: [e * f for e in v] if isinstance(v, list) else v * f for k, v in base.items()}


def _jhat_axes(preset: Preset) -> list[Axis] | str:
    got = jhat_keys(preset)
    if isinstance(got, str):
        return got
    base, words = got
    biggest = max(abs(e) for v in base.values() for e in (v if isinstance(v, list) else [v]))
    end = min(FACTOR_END, JACOBIAN_MAX / biggest)  # a factor past JACOBIAN_MAX is no preset
    hi_n = max(0, math.floor(math.log(end) / math.log(RATIO) + 1e-9))
    lo_n = math.floor(math.log(FACTOR_END) / math.log(RATIO) + 1e-9)

    def lo(i: int) -> float:
        return 1.0 if i == 0 else _nice(RATIO ** -i)

    def hi(i: int) -> float:
        return 1.0 if i == 0 else _nice(min(RATIO ** i, end))

    res = f"ratio {RATIO:g} ({(RATIO - 1) * 100:.0f} %)"
    return [Axis("jhat_factor.lo", lo_n, lo, lambda i: [_scaled(base, lo(i))], res, words),
            Axis("jhat_factor.hi", hi_n, hi, lambda i: [_scaled(base, hi(i))], res, words)]


def cone_pose(theta_deg: float, azimuth_rad: float, distance_mm: float) -> Pose:
    """The pose whose optical axis is tilted by ``theta_deg`` from the nominal one, towards
    ``azimuth_rad`` (0: image +x, pi/2: image -y, as poses.py's yaw and pitch): yaw a then
    pitch b (poses.py) with cos a cos b = cos θ."""
    t = math.radians(theta_deg)
    yaw = math.atan2(math.sin(t) * math.cos(azimuth_rad), math.cos(t))
    pitch = math.asin(max(-1.0, min(1.0, math.sin(t) * math.sin(azimuth_rad))))
    return Pose(math.degrees(yaw), math.degrees(pitch), distance_mm)


def cone_poses(preset: Preset, theta_deg: float, directions: int) -> list[Pose]:
    """The poses of one cone angle: ``directions`` azimuths evenly spaced from image +x."""
    d = nominal_distance(preset)
    return [cone_pose(theta_deg, 2 * math.pi * j / directions, d) for j in range(directions)]


def pose_run(preset: Preset, pose: Pose) -> dict[str, Any] | str:
    """The overrides of the run at ``pose``, or why the camera there does not see the hand."""
    why = hand_problem(preset, pose)
    if why:
        return f"out of view at yaw {pose.yaw_deg:.3g}, pitch {pose.pitch_deg:.3g} deg: {why}"
    over = camera_overrides(preset, pose)
    if facts(preset.controller.kind).calibration and preset.controller.ibvs.calibration is None:
        # As in the study: the calibrated law keeps its model of the nominal camera.
        over["controller.ibvs.calibration"] = to_dict(preset)["camera"]
    return over


def axes_for(preset: Preset, directions: int = DEFAULT_DIRECTIONS,
             only: Sequence[str] = NAMES) -> tuple[list[Axis], dict[str, str]]:
    """The knobs searched for ``preset`` and the margins not applicable to it (name -> why)."""
    axes: list[Axis] = []
    skipped: dict[str, str] = {}
    if "jhat_factor" in only:
        got = _jhat_axes(preset)
        if isinstance(got, str):
            skipped["jhat_factor"] = got
        else:
            axes += got
    if "delay_frames_max" in only:
        d0 = preset.camera.delay_frames
        axes.append(Axis("delay_frames_max", DELAY_MAX - d0, lambda i: d0 + i,
                         lambda i: [{"camera.delay_frames": d0 + i}], "1 frame",
                         "camera.delay_frames"))
    if "noise_sigma_px_max" in only:
        s0 = preset.noise.sigma_px

        def sigma(i: int) -> float:
            return s0 if i == 0 else _nice(s0 + NOISE_STEP_PX * i)

        n = max(0, math.floor((NOISE_END_PX - s0) / NOISE_STEP_PX + 1e-9))
        axes.append(Axis("noise_sigma_px_max", n, sigma,
                         lambda i: [{"noise.sigma_px": sigma(i)}], f"{NOISE_STEP_PX:g} px",
                         "noise.sigma_px"))
    if "pose_cone_deg" in only:
        def angle(i: int) -> float:
            return CONE_STEP_DEG * i

        axes.append(Axis("pose_cone_deg", math.floor(CONE_END_DEG / CONE_STEP_DEG + 1e-9), angle,
                         lambda i: [pose_run(preset, p) for p in cone_poses(preset, angle(i),
                                                                           directions)],
                         f"{CONE_STEP_DEG:g} deg, {directions} azimuths",
                         "the camera pose (camera.euler_deg, camera.translation_mm, "
                         "robot.start_px, robot.start_depth_mm)", directions))
    return axes, skipped


#: The last index of the speed-limit grid: known before the base run (only its start depends on
#: that run), so the search is sized before any run.
SPEED_N = math.floor(math.log(SPEED_SPAN) / math.log(RATIO) + 1e-9)


def speed_axis(preset: Preset, base: Metrics) -> Axis:
    """The speed-limit knob, from the base run: index 0 is the smaller of the preset's own limit
    and the base run's peak command (both leave the base run as it is)."""
    own = preset.robot.speed_limit_mm_s if preset.robot.speed_limit_mm_s > 0 else math.inf
    peak = base.command_peak_mm_s if base.command_peak_mm_s is not None else math.inf
    start = min(own, math.ceil(peak)) if math.isfinite(min(own, peak)) else 0.0

    def limit(i: int) -> float:
        return start if i == 0 else _nice(start * RATIO ** -i)

    return Axis("speed_limit_mm_s_min", SPEED_N if start > 0 else 0, limit,
                lambda i: [{"robot.speed_limit_mm_s": limit(i)}],
                f"ratio {RATIO:g} ({(RATIO - 1) * 100:.0f} %)", "robot.speed_limit_mm_s")


# -- the k-section --------------------------------------------------------------------------------
def picks(held: int, failed: int | None, n: int, k: int) -> list[int]:
    """The indices a round runs: up to k evenly spread in (held, n] while nothing has failed
    (the end n among them), then in the open bracket (held, failed)."""
    if failed is None:
        g = n - held
        m = min(k, g)
        return [held + math.ceil(j * g / m) for j in range(1, m + 1)] if m > 0 else []
    g = failed - held
    m = min(k, g - 1)
    return [held + math.floor(j * g / (m + 1) + 0.5) for j in range(1, m + 1)] if m > 0 else []


@lru_cache(maxsize=4096)
def _worst(held: int, failed: int | None, n: int, k: int) -> tuple[int, int]:
    """(rounds, runs) of the worst outcome of a search from this bracket (values, not sizes)."""
    ps = picks(held, failed, n, k)
    if not ps:
        return 0, 0
    worst = (0, 0)
    edges = [held, *ps]
    for j, p in enumerate(ps):  # the first failure at p: the bracket (edges[j], p)
        r, c = _worst(0, p - edges[j], p - edges[j], k)
        worst = max(worst, (r, c))
    return worst[0] + 1, worst[1] + len(ps)


def worst_case(n: int, k: int) -> tuple[int, int]:
    """(rounds, values run) of a search over a grid 0..n, at most, with k candidates a round."""
    if n <= 0:
        return 0, 0
    first = picks(0, None, n, k)
    edges = [0, *first]
    rounds, values = 0, 0
    for j, p in enumerate(first):
        r, c = _worst(0, p - edges[j], p - edges[j], k)
        rounds, values = max(rounds, r), max(values, c)
    return rounds + 1, values + len(first)


@dataclass
class Search:
    """One knob's bracket: ``held`` holds, ``failed`` does not (None: nothing failed yet)."""

    axis: Axis
    held: int = 0
    failed: int | None = None
    verdicts: dict[int, Verdict] = field(default_factory=dict)

    def next_picks(self, k: int) -> list[int]:
        return picks(self.held, self.failed, self.axis.n, k)

    def update(self, got: dict[int, Verdict]) -> None:
        """Move the bracket to the first failing value from the held side."""
        self.verdicts.update(got)
        for i in sorted(got):
            if got[i].holds:
                self.held = i
            else:
                self.failed = i
                break


# -- the job ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class MarginSpec:
    """What to measure: the rule's band, the k-section, the cone's azimuths, which margins."""

    band_px: float = DEFAULT_BAND_PX
    candidates: int = DEFAULT_CANDIDATES
    directions: int = DEFAULT_DIRECTIONS
    only: tuple[str, ...] = NAMES

    def problems(self) -> list[str | Problem]:
        """What is wrong with the search's own arguments (Problems naming each field)."""
        out: list[str | Problem] = []
        if not (math.isfinite(self.band_px) and self.band_px > 0):
            out.append(Problem("band_px", f"{self.band_px:g}", "must be a number > 0 (px)",
                               "--band-px"))
        if not 1 <= self.candidates <= 64:
            out.append(Problem("candidates", str(self.candidates), "must be 1..64 values per "
                               "round", "--candidates"))
        if not 1 <= self.directions <= 64:
            out.append(Problem("directions", str(self.directions), "must be 1..64 azimuths",
                               "--directions"))
        bad = [n for n in self.only if n not in NAMES]
        if bad or not self.only:
            out.append(Problem("only", ",".join(self.only) or "(empty)",
                               f"each must be one of {', '.join(NAMES)}", "--only"))
        return out


def plan(preset: Preset, spec: MarginSpec) -> tuple[int, int]:
    """(runs, steps) of the job at most, counted before anything runs (the base run included):
    its integration steps, image-mode frames weighted (limits.weighted_steps), the size the
    command line and the dashboard both refuse on."""
    axes, _ = axes_for(preset, spec.directions, spec.only)
    runs = 1
    for ax in axes:
        runs += worst_case(ax.n, spec.candidates)[1] * ax.per_value
    if "speed_limit_mm_s_min" in spec.only:
        runs += worst_case(SPEED_N, spec.candidates)[1]
    return runs, weighted_steps(preset, runs * run_steps(preset.scenario.duration_s,
                                                         preset.sim.dt_s))


def check(preset: Preset, spec: MarginSpec, max_steps: float = MAX_JOB_STEPS,
          source: str = "") -> tuple[int, int]:
    """Refuse a margin search that cannot work or is too large (PresetError, one line each),
    before any run; its (runs, steps) at most."""
    problems = spec.problems()
    window = steady_window_problem(preset.scenario.duration_s, preset.metrics.settle_s,
                                   "no run would have a steady RMS, so none could hold the rule",
                                   source, "scenario.duration_s", "")
    if window:
        problems.append(window)
    if problems:
        raise PresetError(problems)
    runs, steps = plan(preset, spec)
    check_steps(size_label(f"margins ({runs} runs at most)", preset), steps, max_steps,
                BATCH_STEPS_PER_S)
    return runs, steps


@dataclass
class Margin:
    """One margin found: its value (the last holding grid value) and the first failing one."""

    name: str
    value: float | list[float] | None
    outside: float | list[float] | None  # None: it held to the search's end (or not applicable)
    resolution: str = ""
    keys: str = ""
    catch_up_s: Any = None  # at the value (the worst over a cone angle's azimuths)
    steady_rms_px: Any = None
    reason: Any = ""  # why ``outside`` fails; or why the margin does not apply
    set: Any = None  # the overrides of the run(s) at the value
    outside_set: Any = None  # the overrides of the failing run
    to_end: Any = False  # True: the value is the search's end and held

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class MarginResult:
    """The margins of one preset, the base run, and what the search cost."""

    spec: MarginSpec
    base: Verdict
    margins: dict[str, Margin]
    runs: int = 0
    rounds: int = 0
    elapsed_s: float = 0.0
    stopped: bool = False

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {name: self.margins[name].value for name in self.margins}
        out["details"] = {name: m.to_dict() for name, m in self.margins.items()}
        out["rule"] = (f"a run holds when it finishes, catches up and its worse-axis steady RMS "
                       f"is <= {self.spec.band_px:g} px")
        out["band_px"] = self.spec.band_px
        out["base"] = {"catch_up_s": self.base.catch_up_s, "steady_rms_px": self.base.rms_px}
        out.update(runs=self.runs, rounds=self.rounds, candidates=self.spec.candidates,
                   elapsed_s=round(self.elapsed_s, 3), stopped=self.stopped)
        return out


def _run_values(data: dict[str, Any], runs: list[dict[str, Any] | str],
                source: str) -> list[Preset | str]:
    return [r if isinstance(r, str) else data_with_values(data, r, source) for r in runs]


def _verdict(overs: list[dict[str, Any] | str], row: list[int | str], metrics: list[Metrics],
             band_px: float) -> Verdict:
    """The verdict of one value from its runs (``row``: batch indices, or why a run could not be
    made): it holds when every run holds; else the first failure, with that run's overrides."""
    catch: list[float] = []
    rms: list[float] = []
    for over, slot in zip(overs, row):
        if isinstance(slot, str):
            return Verdict(False, slot)
        one = judge(metrics[slot], band_px)
        if not one.holds:
            return Verdict(False, one.reason, one.catch_up_s, one.rms_px,
                           over if isinstance(over, dict) else {})
        catch.append(one.catch_up_s or 0.0)
        rms.append(one.rms_px or 0.0)
    return Verdict(True, "", max(catch), max(rms))


def _finish(s: Search) -> Margin:
    """The Margin of a finished (or stopped) search."""
    ax = s.axis
    at = s.verdicts.get(s.held)
    at_runs = ax.runs_at(s.held)
    out = s.verdicts.get(s.failed) if s.failed is not None else None
    return Margin(
        ax.name, ax.value_at(s.held),
        ax.value_at(s.failed) if s.failed is not None else None, ax.resolution, ax.keys,
        at.catch_up_s if at else None, at.rms_px if at else None,
        out.reason if out else "", at_runs if ax.per_value > 1 else at_runs[0],
        out.where if out else None, s.failed is None and s.held == ax.n)


def _combine(lo: Margin, hi: Margin) -> Margin:
    """The two searches of the Ĵ factor as one range margin."""
    return Margin("jhat_factor", [lo.value, hi.value], [lo.outside, hi.outside], lo.resolution,
                  lo.keys, [lo.catch_up_s, hi.catch_up_s], [lo.steady_rms_px, hi.steady_rms_px],
                  [lo.reason, hi.reason], [lo.set, hi.set], [lo.outside_set, hi.outside_set],
                  [lo.to_end, hi.to_end])


def search(preset: Preset, spec: MarginSpec = MarginSpec(), source: str = "margins",
           max_steps: float = MAX_JOB_STEPS,
           progress: Callable[[float], object] | None = None) -> MarginResult:
    """Measure the margins of ``preset`` (module docstring). Raises PresetError for a bad spec or
    a job too large, BaseFails when the preset does not hold the rule itself, both before the
    search runs. ``progress(fraction)`` returning True stops it (``stopped``; the margins are
    then the brackets reached so far)."""
    t0 = time.perf_counter()
    planned, _ = check(preset, spec, max_steps, source)
    data = to_dict(preset)
    m0 = run_batch([preset]).metrics[0]
    base = judge(m0, spec.band_px)
    if not base.holds:
        raise BaseFails([f"{source}: the preset does not hold the rule itself ({base.reason}): "
                         "no margin can be measured from it"])
    axes, skipped = axes_for(preset, spec.directions, spec.only)
    if "speed_limit_mm_s_min" in spec.only:
        axes.append(speed_axis(preset, m0))
    searches = [Search(ax) for ax in axes]
    for s in searches:
        s.verdicts[0] = base
    runs, rounds, stopped = 1, 0, False
    while True:
        todo = [(s, i) for s in searches for i in s.next_picks(spec.candidates)]
        if not todo:
            break
        rounds += 1
        plans = [(s, i, s.axis.runs_at(i)) for s, i in todo]
        presets: list[Preset] = []
        slots: list[list[int | str]] = []  # per (search, index): a batch index or a refusal
        for s, i, overs in plans:
            row: list[int | str] = []
            for p, over in zip(_run_values(data, overs, source), overs):
                if isinstance(p, str):
                    row.append(p)
                else:
                    row.append(len(presets))
                    presets.append(p)
            slots.append(row)

        def report(f: float, done: int = runs, size: int = len(presets)) -> object:
            return progress((done + f * size) / planned) if progress is not None else None

        got = run_batch(presets, progress=report if progress is not None else None)
        runs += len(presets)
        if any(m.status == RunStatus.RUNNING.word for m in got.metrics):
            stopped = True
            break
        by_search: dict[int, dict[int, Verdict]] = {}
        for (s, i, overs), row in zip(plans, slots):
            by_search.setdefault(id(s), {})[i] = _verdict(overs, row, got.metrics, spec.band_px)
        for s in searches:
            if id(s) in by_search:
                s.update(by_search[id(s)])
    found = {s.axis.name: _finish(s) for s in searches}
    margins: dict[str, Margin] = {}
    for name in NAMES:
        if name not in spec.only:
            continue
        if name in skipped:
            margins[name] = Margin(name, None, None, reason=skipped[name])
        elif name == "jhat_factor":
            margins[name] = _combine(found["jhat_factor.lo"], found["jhat_factor.hi"])
        else:
            margins[name] = found[name]
    return MarginResult(spec, base, margins, runs, rounds, time.perf_counter() - t0, stopped)


__all__ = ["BaseFails", "DEFAULT_BAND_PX", "DEFAULT_CANDIDATES", "DEFAULT_DIRECTIONS", "Margin",
           "MarginResult", "MarginSpec", "NAMES", "Verdict", "check", "cone_pose", "cone_poses",
           "jhat_keys", "judge", "plan", "search", "worst_case"]
