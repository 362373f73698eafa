"""The camera-pose robustness study: each preset over a grid of camera poses around its own.

Where the camera of each pose is, and when a pose is out of view: handeye_core.poses.

What each controller keeps. Every controller keeps the model it was given for the nominal pose:
the ADRC its ``j_hat`` (it has no camera model), LADRC its ``b0``, Broyden its start estimate
``j0`` (then learns online), and the calibrated IBVS its calibration: the study sets
``controller.ibvs.calibration`` to the preset's own camera (unless the preset already gives one),
so IBVS computes its Jacobian from the nominal camera while the true camera moves.

Per run, ``caught`` means the run caught the target (catch_up_s is defined) and did not diverge.
A pose is caught when every seed's run caught; its steady RMS is the mean over the seeds of the
worse axis's steady RMS (the convention of ``expect.max_steady_rms_px``).
"""

from __future__ import annotations

import copy
import csv
import io
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import PresetError
from .execution import Done, Member, Runs
from .files import atomic_write_text
from .laws import facts
from .limits import (BATCH_STEPS_PER_S, MAX_JOB_STEPS, check_runs, check_steps, run_steps,
                     weighted_steps)
from .metrics import Metrics, steady_window_problem
from .params import Preset
from .poses import (ANGLE_MAX_DEG, DISTANCE_MAX_MM, TARGET_SAMPLES, Pose, Range,
                    camera_overrides, grid_problem, hand_problem, hand_start, in_image, is_nominal, moved_camera, nominal_distance, parse_range,
                    target_problem, view_problem)
from .presets import to_dict
from .sweep import METRIC_COLUMNS, metric_row
from .status import COMPLETED, RunStatus

#: Defaults: 5 x 5 orientations 20 degrees apart around the nominal pose, the nominal distance,
#: one seed, 20 s runs (a 10 s steady window after metrics.settle_s): four presets (one per
#: controller kind) take under a minute on one core.
DEFAULT_YAW = "-40:40:5"
DEFAULT_PITCH = "-40:40:5"
DEFAULT_SEEDS = 1
DEFAULT_DURATION_S = 20.0
#: Poses per study above which it is refused unless asked (--max-runs): about 10 CPU-hours.
MAX_RUNS = 200_000


def study_base(preset: Preset, duration_s: float | None) -> dict[str, Any]:
    """The raw data every member of one preset starts from: the run length, and IBVS's
    calibration pinned to the nominal camera."""
    data = to_dict(preset)
    if duration_s is not None:
        data["scenario"]["duration_s"] = float(duration_s)
    law = facts(preset.controller.kind)
    if law.calibration:  # a calibrated law (IBVS): its calibration is the nominal camera
        table = data
        for part in law.table.split("."):
            table = table[part]
        if table.get("calibration") is None:
            # A copy: an alias would follow the camera overrides (deepcopy keeps aliases).
            table["calibration"] = copy.deepcopy(data["camera"])
    return data


@dataclass(frozen=True)
class StudyPreset:
    """One preset of a study: its name (as given) and its validated preset."""

    name: str
    preset: Preset


@dataclass
class StudySpec:
    """A study: its presets and the pose grid (values of each axis), seeds and run length."""

    presets: list[StudyPreset]
    yaw: tuple[float, ...]
    pitch: tuple[float, ...]
    distances: tuple[float, ...] | None = None  # None: each preset's nominal distance only
    seeds: int = DEFAULT_SEEDS
    duration_s: float | None = DEFAULT_DURATION_S
    _views: dict[str, dict[Pose, str]] = field(default_factory=dict, init=False, repr=False,
                                               compare=False)

    def views(self, sp: StudyPreset) -> dict[Pose, str]:
        """view_problem of every pose of one preset (computed once per preset)."""
        if sp.name not in self._views:
            target = target_problem(sp.preset, self.duration_s)
            self._views[sp.name] = {pose: view_problem(sp.preset, pose, target=target)
                                    for pose in self.poses(sp.preset)}
        return self._views[sp.name]

    def distances_of(self, preset: Preset) -> tuple[float, ...]:
        return self.distances if self.distances is not None else (nominal_distance(preset),)

    def poses(self, preset: Preset) -> list[Pose]:
        """The grid of one preset, distance-major, then pitch, then yaw."""
        return [Pose(y, p, d) for d in self.distances_of(preset) for p in self.pitch
                for y in self.yaw]

    def seeds_of(self, preset: Preset) -> list[int]:
        return [preset.noise.seed + j for j in range(self.seeds)]

    @property
    def runs(self) -> int:
        """Runs of the study, counted (no pose is built)."""
        n_dist = len(self.distances) if self.distances is not None else 1
        return len(self.presets) * n_dist * len(self.pitch) * len(self.yaw) * max(0, self.seeds)

    def steps(self) -> int:
        """Integration steps of the whole study, counted (image-mode frames weighted:
        limits.weighted_steps)."""
        per_preset = len(self.distances or (0,)) * len(self.pitch) * len(self.yaw) * self.seeds
        return sum(weighted_steps(sp.preset, per_preset * run_steps(
            self.duration_s if self.duration_s is not None else sp.preset.scenario.duration_s,
            sp.preset.sim.dt_s)) for sp in self.presets)

    def check(self, max_runs: int = MAX_RUNS, max_steps: float = MAX_JOB_STEPS) -> None:
        """Refuse a study that is empty or too big (PresetError with its size and the flag).
        The arguments' own rules first, then its size, counted (a huge grid is refused at once,
        nothing built), then every pose (at most max_runs of them) and run length."""
        problems = []
        if not self.presets:
            problems.append("study: give at least one preset")
        if self.seeds < 1:
            problems.append(grid_problem("seeds", str(self.seeds), "must be >= 1"))
        if self.duration_s is not None and not (math.isfinite(self.duration_s)
                                                and 0 < self.duration_s <= 36000):
            problems.append(grid_problem("duration_s", str(self.duration_s),
                                         "must be > 0 and <= 36000 s"))
        if self.distances is not None and any(not d > 0 for d in self.distances):
            problems.append(grid_problem("distance_mm", "", f"every distance must be > 0 mm "
                                         f"(got {list(self.distances)[:8]})"))
        for angle, values in (("yaw", self.yaw), ("pitch", self.pitch)):
            if any(not abs(v) <= ANGLE_MAX_DEG for v in values):  # NaN too
                problems.append(grid_problem(
                    angle, f"{min(values):g}..{max(values):g}", f"every angle must be within "
                    f"+-{ANGLE_MAX_DEG:g} deg (a swing past half a turn is the same pose again)"))
        if self.distances is not None and any(not d <= DISTANCE_MAX_MM for d in self.distances):
            problems.append(grid_problem("distance_mm", "", f"every distance must be <= "
                                         f"{DISTANCE_MAX_MM:g} mm (got {max(self.distances):g})"))
        if problems:
            raise PresetError(problems)
        check_runs("study", self.runs, max_runs)
        check_steps("study", self.steps(), max_steps, BATCH_STEPS_PER_S)
        for sp in self.presets:
            length = self.duration_s if self.duration_s is not None else \
                sp.preset.scenario.duration_s
            # the map is of steady RMS: every cell would be empty
            problem = steady_window_problem(length, sp.preset.metrics.settle_s,
                                            "no pose would have a steady RMS", sp.name)
            if problem:
                problems.append(problem)
            for pose in self.poses(sp.preset):  # every pose must keep the hand in front
                try:
                    camera_overrides(sp.preset, pose)
                except PresetError as exc:
                    problems += [f"{sp.name}: {line}" for line in exc.problems]
                    break
        if problems:
            raise PresetError(problems)

    def members(self) -> Iterator[tuple[StudyPreset, Pose, int, Member]]:
        """Every run, lazily: (preset, pose, seed, member), preset-major, seeds innermost."""
        for sp in self.presets:
            base = study_base(sp.preset, self.duration_s)
            for pose in self.poses(sp.preset):
                over = camera_overrides(sp.preset, pose)
                for seed in self.seeds_of(sp.preset):
                    yield sp, pose, seed, Member(base, {**over, "noise.seed": seed}, sp.name)


def caught(m: Metrics | None) -> bool:
    """The run caught the target and did not diverge."""
    return m is not None and not m.diverged and m.catch_up_s is not None and \
        m.status in COMPLETED


def worse_rms(m: Metrics | None) -> float | None:
    """The worse axis's steady RMS, px (None when undefined)."""
    if m is None or None in m.steady_rms_px:
        return None
    return max(m.steady_rms_px)  # type: ignore[type-var]


COLUMNS: tuple[str, ...] = ("preset", "controller", "yaw_deg", "pitch_deg", "distance_mm", "seed",
                            "in_view", "caught", "steady_rms_worse_px", *METRIC_COLUMNS,
                            "problem")


@dataclass
class StudyRow:
    """One run of the study; ``view`` is the pose's view_problem ("" when in view)."""

    preset: str
    controller: str
    pose: Pose
    seed: int
    metrics: Metrics | None
    problem: str = ""
    view: str = ""

    def as_dict(self) -> dict[str, Any]:
        m = self.metrics
        out: dict[str, Any] = {
            "preset": self.preset, "controller": self.controller, "yaw_deg": self.pose.yaw_deg,
            "pitch_deg": self.pose.pitch_deg, "distance_mm": self.pose.distance_mm,
            "seed": self.seed, "in_view": not self.view, "caught": caught(m),
            "steady_rms_worse_px": worse_rms(m)}
        out.update(metric_row(m) if m is not None else {c: None for c in METRIC_COLUMNS})
        if m is None:
            out["status"] = "invalid"
        out["problem"] = "; ".join(t for t in (self.view, self.problem) if t)
        return out


@dataclass
class PresetMap:
    """One preset's grid: cube[d, p, y] of the pose's steady RMS (NaN where not caught, out of
    view or no value) and state[d, p, y]: "ok", "diverged", "never caught", "no value",
    "out of view" (whatever its runs did) or "missing" (not run)."""

    name: str
    controller: str
    yaw: tuple[float, ...]
    pitch: tuple[float, ...]
    distances: tuple[float, ...]
    rms: np.ndarray
    state: np.ndarray
    nominal_mm: float | None = None  # the preset's own distance (the nominal pose is there)

    def summary(self) -> dict[str, Any]:
        poses = int(self.state.size)
        ok = self.state == "ok"
        good = self.rms[ok & np.isfinite(self.rms)]
        caught_n = int(np.isin(self.state, ("ok", "no value")).sum())
        out_of_view = int((self.state == "out of view").sum())
        return {
            "preset": self.name, "controller": self.controller, "poses": poses,
            "in_view": poses - out_of_view, "out_of_view": out_of_view,
            "caught": caught_n, "diverged": int((self.state == "diverged").sum()),
            "never_caught": int((self.state == "never caught").sum()),
            "missing": int((self.state == "missing").sum()),
            "median_steady_rms_px": float(np.median(good)) if good.size else None,
            "worst_steady_rms_px": float(np.max(good)) if good.size else None,
            "best_steady_rms_px": float(np.min(good)) if good.size else None,
        }

    def line(self) -> str:
        """The printed summary: ``adrc: caught in 81/81 poses, median steady RMS 1.3 px, ...``."""
        s = self.summary()
        text = f"{self.name}: caught in {s['caught']}/{s['in_view']} poses"
        if s["out_of_view"]:
            text += " in view"
        if s["median_steady_rms_px"] is not None:
            text += (f", median steady RMS {s['median_steady_rms_px']:.3g} px, worst "
                     f"{s['worst_steady_rms_px']:.3g} px")
        fails = [f"{s[k]} {label}" for k, label in (("diverged", "diverged"),
                                                      ("never_caught", "never caught"),
                                                      ("missing", "not run")) if s[k]]
        if s["out_of_view"]:  # counted apart: a pose the camera cannot servo from
            fails.append(f"{s['out_of_view']} out of view: the hand or the target starts outside "
                         "the image")
        if fails:
            text += f" ({', '.join(fails)})"
        return text


@dataclass
class StudyResult:
    """The rows of a study (in grid order; a stopped study lacks some) and their maps."""

    spec: StudySpec
    rows: list[StudyRow] = field(default_factory=list)
    stopped: bool = False
    elapsed_s: float = 0.0

    def maps(self) -> list[PresetMap]:
        """One map per preset (by preset order)."""
        out = []
        for sp in self.spec.presets:
            dists = self.spec.distances_of(sp.preset)
            shape = (len(dists), len(self.spec.pitch), len(self.spec.yaw))
            runs: dict[tuple[int, int, int], list[StudyRow]] = {}
            di = {d: i for i, d in enumerate(dists)}
            pi = {p: i for i, p in enumerate(self.spec.pitch)}
            yi = {y: i for i, y in enumerate(self.spec.yaw)}
            for r in self.rows:
                if r.preset == sp.name:
                    key = (di[r.pose.distance_mm], pi[r.pose.pitch_deg], yi[r.pose.yaw_deg])
                    runs.setdefault(key, []).append(r)
            rms = np.full(shape, np.nan)
            state = np.full(shape, "missing", dtype=object)
            for pose, why in self.spec.views(sp).items():
                if why:  # known before any run: the pose is no test of the controller
                    key = (di[pose.distance_mm], pi[pose.pitch_deg], yi[pose.yaw_deg])
                    state[key] = "out of view"
            for key, rs in runs.items():
                if state[key] == "out of view":
                    continue
                ms = [r.metrics for r in rs]
                if len(rs) < self.spec.seeds or any(m is None or m.status == RunStatus.RUNNING.word
                                                    for m in ms):
                    continue  # partial: shown as missing
                if any(m.diverged for m in ms):  # type: ignore[union-attr]
                    state[key] = "diverged"
                elif not all(caught(m) for m in ms):
                    state[key] = "never caught"
                else:
                    vals = [worse_rms(m) for m in ms]
                    if None in vals:
                        state[key] = "no value"
                    else:
                        state[key] = "ok"
                        rms[key] = float(np.mean(vals))
            out.append(PresetMap(sp.name, sp.preset.controller.kind, self.spec.yaw,
                                 self.spec.pitch, dists, rms, state, nominal_distance(sp.preset)))
        return out

    def csv_text(self) -> str:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="\n")
        writer.writeheader()
        for row in self.rows:
            writer.writerow({k: ("" if v is None else v) for k, v in row.as_dict().items()})
        if self.stopped:  # as a stopped sweep's CSV: never mistaken for a whole one
            buf.write(f"# partial: {len(self.rows)} of {self.spec.runs} runs (stopped)\n")
        return buf.getvalue()

    def write_csv(self, path) -> None:
        atomic_write_text(path, self.csv_text())

    def summary(self) -> dict[str, Any]:
        """What summary.json holds."""
        s = self.spec
        return {
            "presets": [m.summary() for m in self.maps()],
            "grid": {"yaw_deg": list(s.yaw), "pitch_deg": list(s.pitch),
                     "distance_mm": list(s.distances) if s.distances is not None else "nominal",
                     "seeds": s.seeds, "duration_s": s.duration_s},
            "runs": s.runs, "rows": len(self.rows), "partial": self.stopped,
            "elapsed_s": round(self.elapsed_s, 3),
            "definitions": {
                "pose": "camera swung about its own image-y (yaw) then image-x (pitch) axis "
                        "around the pivot, the point of the nominal optical axis at the hand's "
                        "start depth; distance_mm from the pivot along the optical axis",
                "caught": "every seed caught the target (catch_up_s defined) and none diverged",
                "out_of_view": "at the start the camera does not see the hand (projected in front "
                               "of it, inside the image) or the whole target path: counted apart, "
                               "neither caught nor failed",
                "steady_rms_px": "mean over seeds of the worse axis's steady RMS image error",
            },
        }


def collect(spec: StudySpec, done: Sequence[Done],
            index: Sequence[tuple[StudyPreset, Pose, int]]) -> list[StudyRow]:
    """Study rows from the executor's results (``index`` maps a member index to its run)."""
    rows = []
    for d in done:
        sp, pose, seed = index[d.index]
        rows.append(StudyRow(sp.name, sp.preset.controller.kind, pose, seed, d.metrics,
                             d.problem, spec.views(sp)[pose]))
    return rows


def spec_from(presets: Sequence[tuple[str, Preset]], yaw: str = DEFAULT_YAW,
              pitch: str = DEFAULT_PITCH, distance_mm: str | None = None,
              seeds: int = DEFAULT_SEEDS,
              duration_s: float | None = DEFAULT_DURATION_S) -> StudySpec:
    """A StudySpec from the command line's forms (``A:B:N``)."""
    dist = parse_range("distance_mm", distance_mm).values if distance_mm else None
    return StudySpec([StudyPreset(n, p) for n, p in presets], parse_range("yaw", yaw).values,
                     parse_range("pitch", pitch).values, dist, seeds, duration_s)


def run_study(spec: StudySpec, executor=None, progress=None, chunk: int | None = None):
    """Run every member of the study (in-process, or on ``executor``); (StudyResult, Runs)."""
    t0 = time.perf_counter()
    index: list[tuple[StudyPreset, Pose, int]] = []

    def members() -> Iterator[Member]:
        for sp, pose, seed, member in spec.members():
            index.append((sp, pose, seed))
            yield member

    runs = Runs(members(), executor, spec.runs, progress, chunk)
    done = list(runs)
    result = StudyResult(spec, collect(spec, done, index), runs.stopped,
                         time.perf_counter() - t0)
    return result, runs


__all__ = ["COLUMNS", "DEFAULT_DURATION_S", "DEFAULT_PITCH", "DEFAULT_SEEDS", "DEFAULT_YAW",
           "Pose", "PresetMap", "StudyPreset", "StudyResult", "StudySpec", "camera_overrides",
           "caught", "hand_problem", "hand_start", "in_image", "moved_camera", "parse_range",
           "run_study", "spec_from", "study_base", "target_problem", "view_problem"]


#: The study, and the pose API it re-exports from handeye_core.poses (callers import it here).
__all__ = [
    "COLUMNS", "DEFAULT_DURATION_S", "DEFAULT_PITCH", "DEFAULT_SEEDS", "DEFAULT_YAW", "MAX_RUNS",
    "TARGET_SAMPLES", "Pose", "PresetMap", "Range", "StudyPreset", "StudyResult", "StudyRow",
    "StudySpec", "camera_overrides", "caught", "collect", "hand_problem", "hand_start", "in_image",
    "is_nominal", "moved_camera", "nominal_distance", "parse_range", "run_study", "spec_from",
    "study_base", "target_problem", "view_problem", "worse_rms",
]
