"""The [expect] table a saved preset carries: measured from the preset's own headless run.

Saving from the dashboard writes what the preset achieves, so that ``handeye-dashboard validate``
later checks that it still performs as when it was saved. The run on screen is not used: it may be
partial, paused, or have had gains changed mid-run. Instead the preset being saved is run once,
headless, from t = 0 to its scenario.duration_s with its own seed -- exactly the run `validate`
makes (same preset and seed, same trajectory, bit for bit) -- and each limit is that run's value
plus a stated margin:

- max_catch_up_s, max_steady_rms_px, max_steady_max_px, max_chatter_mm_s2 (worse axis),
  max_command_peak_mm_s (the peak speed the law commanded, before the loop's limits):
  measured x (1 + MARGIN), at least measured + the floor of FLOORS, rounded up to 3 significant
  digits. The margin leaves room for a later version of the kernel or of numpy to round
  differently; it is far smaller than the effect of any gain change worth tuning.
- A metric the run does not define (no catch-up, a run shorter than metrics.settle_s) is not
  checked. A preset that diverges is saved with ``diverges = true``: validate checks it still does.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .limits import run_steps
from .metrics import Metrics, expect_values
from .params import ExpectParams, Preset
from .sim import Simulation

#: Relative margin of every derived limit.
MARGIN = 0.25
#: Smallest absolute margin per limit (units of the limit), so a near-zero value gets a usable limit.
FLOORS = {"max_catch_up_s": 0.1, "max_steady_rms_px": 0.05, "max_steady_max_px": 0.1,
          "max_chatter_mm_s2": 1.0, "max_command_peak_mm_s": 1.0}
#: Longest run measured on save (steps of sim.dt_s). The compiled kernel runs it in about a
#: second and keeps no trace (its metrics are online); the limit dates from the scalar engine.
MAX_MEASURE_STEPS = 1_000_000

_LABELS = {"max_catch_up_s": ("catch-up", "s"), "max_steady_rms_px": ("steady RMS", "px"),
           "max_steady_max_px": ("steady max", "px"), "max_chatter_mm_s2": ("chatter", "mm/s^2"),
           "max_command_peak_mm_s": ("peak command", "mm/s")}


@dataclass(frozen=True)
class Measured:
    """An [expect] derived from a run, and the comment saying how (written above [expect])."""

    expect: ExpectParams
    comment: str
    metrics: Metrics | None = None  # the run measured, when there was one


def _round_up(x: float, digits: int = 3) -> float:
    if x <= 0.0:
        return x
    scale = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    return math.ceil(x / scale - 1e-9) * scale


def limit(name: str, measured: float) -> float:
    """The limit written for a measured value (see the module docstring)."""
    return float(f"{_round_up(max(measured * (1.0 + MARGIN), measured + FLOORS[name])):.6g}")


def expect_from_metrics(m: Metrics, preset: Preset) -> Measured:
    """The [expect] of a run's metrics, and the comment explaining each limit."""
    how = (f"[expect] measured on save by a fresh headless run of exactly this preset\n"
           f"({preset.scenario.duration_s:g} s, noise.seed {preset.noise.seed}), the run "
           "`handeye-dashboard validate` makes.")
    if m.diverged:
        return Measured(ExpectParams(diverges=True),
                        f"{how}\nIt diverged at t = {m.diverged_at_s:.3f} s ({m.diverge_reason}); "
                        "validate checks that it still does.")
    measured = expect_values(m)
    limits, lines = {}, []
    for name in FLOORS:  # the limits measured on save (the others are set by hand)
        value = measured[name]
        label, unit = _LABELS[name]
        if value is None:
            lines.append(f"  {label}: not defined by this run, not checked")
            continue
        limits[name] = limit(name, value)
        lines.append(f"  {label}: measured {value:.4g} {unit}, limit {limits[name]:g} {unit}")
    rule = (f"Each limit is the measured value (worse axis) + {MARGIN:.0%}, at least + a floor,\n"
            "rounded up to 3 digits (docs/presets.md, \"Saving presets\").")
    return Measured(ExpectParams(**limits), "\n".join([how, rule, *lines]))


def measure(preset: Preset) -> Measured:
    """Run ``preset`` headless and derive its [expect] (ValueError if the run is too long)."""
    steps = run_steps(preset.scenario.duration_s, preset.sim.dt_s)
    if steps > MAX_MEASURE_STEPS:
        raise ValueError(f"the run has {steps:,} steps, more than the {MAX_MEASURE_STEPS:,} "
                         "measured on save")
    m = Simulation(preset, record=False).run().metrics
    return dataclasses.replace(expect_from_metrics(m, preset), metrics=m)


def with_expect(preset: Preset, expect: ExpectParams) -> Preset:
    """``preset`` with its [expect] table replaced."""
    return preset.model_copy(update={"expect": expect})


def measured_for_save(preset: Preset) -> tuple[Preset, Measured]:
    """``preset`` with the [expect] measured by its own headless run (:func:`measure`), and how
    (its comment is written above [expect]): what the dashboard's Save and ``tune --out`` both
    write. A run too long to measure is saved with an empty [expect] (only divergence is
    checked), saying so."""
    try:
        measured = measure(preset)
    except ValueError as exc:  # too long to measure on save
        measured = Measured(ExpectParams(), f"[expect] not measured on save: {exc}. Only "
                            "divergence is checked; add limits by hand (docs/presets.md, Saving "
                            "presets).")
    return with_expect(preset, measured.expect), measured


#: Keys a derived description does not list (they describe the preset, not what it runs).
_NOT_CHANGES = ("meta.", "expect.")


def _short(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_short(v) for v in value) + "]"
    return str(value)


def derived_description(base: Preset, base_name: str, preset: Preset, limit: int = 6) -> str:
    """The description of a preset saved or tuned from ``base``: "based on NAME: key old → new,
    ..." (at most ``limit`` keys, then how many more), or the base's own when nothing differs."""
    from .session import preset_changes  # same layer: the one diff of two presets

    changes = [(k, a, b) for k, a, b in preset_changes(base, preset)
               if not k.startswith(_NOT_CHANGES)]
    if not changes:
        return base.meta.description
    parts = [f"{k.removeprefix('controller.')} {_short(a)} → {_short(b)}"
             for k, a, b in changes[:limit]]
    if len(changes) > limit:
        parts.append(f"and {len(changes) - limit} more")
    return f"based on {base_name.removeprefix('builtin:')}: " + ", ".join(parts)


def with_description(preset: Preset, description: str) -> Preset:
    """``preset`` with meta.description replaced."""
    return preset.model_copy(update={"meta": preset.meta.model_copy(
        update={"description": description})})
