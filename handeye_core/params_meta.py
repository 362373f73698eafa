"""What a preset says about itself, not used by the simulation: its description and the
provenance of a tuned preset ([meta]), and what validating it demands ([expect]).
"""

from __future__ import annotations

from pydantic import Field

from .section import Section, param


class ExpectParams(Section):
    """What validating this preset demands; an absent key is not checked."""

    max_catch_up_s: float | None = param(None, "largest catch-up time", "s", gt=0)
    max_steady_rms_px: float | None = param(None, "largest steady RMS error on either axis", "px",
                                            gt=0)
    max_steady_max_px: float | None = param(None, "largest steady max |error| on either axis",
                                            "px", gt=0)
    max_reach_s: float | None = param(None, "largest reach time of a step task", "s", gt=0)
    max_final_error_px: float | None = param(None, "largest error norm at the end", "px", gt=0)
    max_effort_rms_mm_s: float | None = param(None, "largest RMS of u on either axis", "mm/s",
                                              gt=0)
    max_chatter_mm_s2: float | None = param(None, "largest chatter of u on either axis", "mm/s^2",
                                            gt=0)
    max_command_peak_mm_s: float | None = param(None, "largest peak speed |(u_x, u_y)| the law "
                                                "commanded, before the loop's limits", "mm/s",
                                                gt=0)
    diverges: bool = param(False, "true when the preset is expected to diverge (a stress case)")


class RobustProvenance(Section):
    """How a tune over camera poses was made (handeye_core.robust), and its result on the grid."""

    yaw_deg: tuple[float, ...] = param((), "yaw offsets of the pose grid (study robustness)", "deg")
    pitch_deg: tuple[float, ...] = param((), "pitch offsets of the pose grid", "deg")
    distance_mm: tuple[float, ...] = param((), "camera distances of the grid; empty: the nominal",
                                           "mm")
    poses: int = param(0, "poses of the grid in view (the tuned ones)", "1", ge=0)
    out_of_view: int = param(0, "poses of the grid out of view (left out)", "1", ge=0)
    aggregate: str = param("worst", "how the per-pose costs were combined: worst, mean, cvar:BETA")
    optimiser: str = param("de", "the search: de (differential evolution) or cmaes")
    evaluate: str = param("active", "full (every pose per set) or active (an active set)")
    generations: int = param(0, "generations searched", "1", ge=0)
    runs: int = param(0, "simulated runs in all", "1", ge=0)
    active_poses: tuple[str, ...] = param((), "the active set at the end, yaw/pitch/distance")
    caught: int = param(0, "in-view poses caught on every tuning seed", "1", ge=0)
    worst_steady_rms_px: float | None = param(None, "worst caught pose's steady RMS (worse axis, "
                                                    "mean over the tuning seeds)", "px")
    median_steady_rms_px: float | None = param(None, "median over the caught poses", "px")


class TuneProvenance(Section):
    """Where an auto-tuned preset came from (written by handeye_core.tune)."""

    base: str = param("", "the preset the tuning started from")
    gains: tuple[str, ...] = param((), "the dotted keys that were tuned")
    seeds: tuple[int, ...] = param((), "the noise seeds the cost was averaged over")
    duration_s: float = param(0.0, "simulated length of each tuning run", "s", ge=0)
    budget_s: float = param(0.0, "wall-clock budget of the search", "s", ge=0)
    elapsed_s: float = param(0.0, "wall-clock time the search took", "s", ge=0)
    evaluations: int = param(0, "parameter sets simulated (each on every seed)", "1", ge=0)
    cost_before: float = param(0.0, "cost of the base preset (see tune.py)", "px")
    cost_after: float = param(0.0, "cost of the tuned preset (see tune.py)", "px")
    cost: str = param("", "the cost definition and its weights")
    stopped: bool = param(False, "true when the search was stopped before its budget")
    max_speed_mm_s: float | None = param(None, "hard limit the tune kept on every tuning run: the "
                                         "peak speed the law commanded (none when absent)",
                                         "mm/s", gt=0)
    fov_margin_px: float | None = param(None, "hard limit the tune kept on every tuning run: the "
                                        "hand's image this far inside the image's edge (no "
                                        "field-of-view rule when absent)", "px", ge=0)
    ranges: tuple[str, ...] = param((), "the search range of each tuned key, KEY=LO:HI (the "
                                    "field's ui range unless tune --range gave one)")
    on_bounds: tuple[str, ...] = param((), "tuned keys that ended on a bound of their search "
                                       "range, KEY=lower or KEY=upper: the best may lie beyond; "
                                       "widen it with tune --range KEY=LO:HI")
    robust: RobustProvenance | None = Field(default=None, description="set by a tune over "
                                            "camera poses (tune --over-poses)")


class MetaParams(Section):
    """Free text about a preset; not used by the simulation."""

    description: str = param("", "what this preset is and where its values come from")
    tuned: TuneProvenance | None = Field(default=None, description="provenance of a tuned preset")
