"""Every parameter of a handeye run, defined once.

Each field carries its unit, its valid range, its default and a one-line meaning. Validation,
the TOML preset format, the JSON Schema, the CLI ``--set`` overrides and the dashboard's controls
are all derived from these models; nothing else retypes a range or a default.

A law's own parameter model is in its module (laws/<kind>.py: the ADRC's AxisGains, the LADRC's
LadrcParams, ...), as the camera's is in camera_params.py; ControllerParams gets a table of each
law's model (controller.<kind>; the ADRC's controller.x and controller.y), in the order of the laws.

The defaults are the paper's section 4.1 simulation (see docs/model.md), so ``Preset()`` is
the built-in ``paper-simulation`` preset.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, Field, create_model, field_validator, model_validator

from . import laws, scenario_kinds
# The base of the models, the camera's model (below the laws, whose IBVS holds a camera) and what
# a preset says about itself, in modules of their own; the ADRC's axis gains, in its law's module
# (laws/adrc.py). Their names are part of this module's interface (params.Section,
# params.CameraParams, params.AxisGains, params.GAIN_NAMES, ...), which many callers read.
from .camera_params import EULER_SEQUENCES, CameraParams  # noqa: F401
from .laws.adrc import GAIN_NAMES, AxisGains  # noqa: F401
from .params_meta import (ExpectParams, MetaParams, RobustProvenance,  # noqa: F401
                          TuneProvenance)
from .section import (DELTA_MIN, GAIN_MAX, JACOBIAN_MAX, Section, field_info,  # noqa: F401
                      nonzero, param)

ROBOT_AXES = ("x", "y", "z")
#: Index of a robot axis in a position vector (x, y, z): how robot.axis_map is read.
AXIS_INDEX: dict[str, int] = {axis: i for i, axis in enumerate(ROBOT_AXES)}


#: Every controller.kind: the pure law table's list (laws.py), the one place a kind is written.
CONTROLLER_KINDS: tuple[str, ...] = laws.KINDS


class ControllerParams(Section):
    """Which controller runs, how it is discretised, and its gains (only kind's table is used)."""

    kind: Literal[CONTROLLER_KINDS] = param(  # type: ignore[valid-type]
        CONTROLLER_KINDS[0], "controller law: " + laws.one_of([law.label for law in laws.LAWS]))
    substeps: int = param(1, "substeps of the ADRC (or LADRC) per camera frame (explicit Euler; "
                          "the LADRC's as controller.ladrc.discretisation says)", "1",
                          ge=1, le=1000, ui=(1, 200, 1))
    feed_applied: bool = param(True, "anti-windup: the ADRC's or LADRC's observer is fed the "
                               "applied command (after the speed limit and workspace faces), "
                               "not its own; false = the paper's loop, fed its own command")


def _with_law_tables(base: type[Section]) -> type[Section]:
    """``base`` with the table of every law (laws.MODULES), in the order of the laws: the field
    ``controller.<kind>`` of the model its module defines, or for the law with axis gains (the
    ADRC) the fields ``controller.x`` and ``controller.y``, one model each."""
    tables: dict = {}
    for m in laws.MODULES.values():
        title = m.FACTS.title or m.FACTS.label
        if m.FACTS.axis_gains:
            for axis in ("x", "y"):
                tables[axis] = (m.MODEL, Field(default_factory=m.MODEL,
                                               description=f"{title} of image axis {axis}"))
        else:
            tables[m.FACTS.kind] = (m.MODEL, Field(default_factory=m.MODEL, description=title))
    return create_model(base.__name__, __base__=base, __module__=__name__, __doc__=base.__doc__,
                        **tables)


ControllerParams = _with_law_tables(ControllerParams)  # type: ignore[misc]


class MarkerParams(Section):
    """The marker the hand carries, as image mode renders it (imaging.py): a flat disc whose
    centre is the hand point W, facing the camera, of one grey level on a uniform background."""

    shape: Literal["disc"] = param("disc", "marker pattern: a filled disc (a blob)")
    size_mm: float = param(40.0, "marker diameter", "mm", gt=0, le=1000.0, ui=(1.0, 200.0, 0.5))
    level: int = param(230, "grey level of the marker in the 8-bit image", "DN", ge=0, le=255,
                       ui=(0, 255, 1))
    background: int = param(30, "grey level of the background", "DN", ge=0, le=255,
                            ui=(0, 255, 1))
    blur_px: float = param(0.0, "defocus blur: standard deviation of a Gaussian; 0 = none", "px",
                           ge=0, le=20.0, ui=(0.0, 5.0, 0.05))
    sensor_noise_dn: float = param(0.0, "sensor noise: standard deviation of Gaussian noise on "
                                   "every pixel; 0 = none", "DN", ge=0, le=100.0,
                                   ui=(0.0, 20.0, 0.1))
    min_area_px: float = param(3.0, "a blob smaller than this is not a detection (too small)",
                               "px^2", ge=0, ui=(0.0, 100.0, 0.5))

    @model_validator(mode="after")
    def _contrast(self) -> MarkerParams:
        if abs(self.level - self.background) < 20:
            raise ValueError(f"level and background must differ by at least 20 DN for the "
                             f"detector's threshold (got {self.level} and {self.background})")
        return self


class RobotParams(Section):
    """The hand: dW/dt = U through a velocity lag and limit, as a point or through the arm."""

    kinematics: Literal["point", "arm", "mujoco"] = param(
        "point", "point: W integrates the velocity; arm: resolved-rate control of the UR5; "
        "mujoco: the same resolved rate gives joint velocity targets to the UR5's servos in "
        "MuJoCo, which integrates its dynamics ([mujoco]; needs the mujoco extra)")
    axis_map: tuple[Literal[ROBOT_AXES], Literal[ROBOT_AXES]] = param(  # type: ignore[valid-type]
        ("y", "z"), "robot axis driven by the image-x and the image-y controller")
    lag_tau_s: float = param(0.0, "first-order velocity lag time constant; 0 = ideal", "s",
                             ge=0, le=10.0, ui=(0.0, 2.0, 0.01))
    speed_limit_mm_s: float = param(0.0, "limit on the commanded hand speed (vector norm), "
                                    "applied before the lag; 0 = none", "mm/s", ge=0,
                                    ui=(0.0, 2000.0, 1.0))
    start_px: tuple[float, float] = param((0.0, 0.0), "image position the hand starts at", "px")
    start_depth_mm: float = param(1500.0, "depth along the optical axis of the hand's start", "mm",
                                  gt=0, ui=(100.0, 5000.0, 1.0))

    @model_validator(mode="after")
    def _distinct_axes(self) -> RobotParams:
        if self.axis_map[0] == self.axis_map[1]:
            raise ValueError(f"axis_map: the two image axes must drive different robot axes "
                             f"(got {list(self.axis_map)})")
        return self


class ArmParams(Section):
    """The built-in UR5 arm: where its base stands and how fast its joints may move."""

    base_position_mm: tuple[float, float, float] = param(
        (-450.0, -40.0, -100.0), "UR5 base position in the world", "mm")
    base_rpy_deg: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), "UR5 base roll, pitch, yaw in the world (extrinsic xyz)", "deg")
    home_deg: tuple[float, float, float, float, float, float] = param(
        (0.0, -90.0, 90.0, -90.0, -90.0, 0.0), "joint angles the IK starts from", "deg")
    joint_speed_limit_deg_s: float = param(180.0, "limit on every joint's speed", "deg/s", gt=0,
                                           ui=(1.0, 360.0, 1.0))
    damping: float = param(0.05, "damped-least-squares damping of the resolved-rate step", "m",
                           gt=0, le=1.0, ui=(0.001, 0.5, 0.001))


class MujocoParams(Section):
    """The dynamic UR5 in MuJoCo (robot.kinematics = "mujoco"): its time step and its joint
    servos. The model itself (masses, inertias, damping, armature) is ur5_mjcf.py's."""

    timestep_s: float = param(0.001, "MuJoCo's integration step; it must divide the camera "
                              "frame (sim.dt_s times the steps per frame)", "s", gt=0, le=0.01,
                              ui=(0.0005, 0.01, 0.0005))
    servo_bandwidth_hz: float = param(
        20.0, "bandwidth of every joint's velocity servo (its gain is this times the joint's "
        "inertia at the home pose); 1000 = ideal", "Hz", ge=1.0, le=1000.0,
        ui=(1.0, 1000.0, 1.0), log=True)
    servo_delay_s: float = param(
        0.0, "command delay of the joint servos (a UR's servoJ lookahead and communication: "
        "4-40 ms); a whole multiple of timestep_s", "s", ge=0.0, le=0.1,
        ui=(0.0, 0.1, 0.001))


class RigParams(Section):
    """Safety of rig mode (app/rig/): what a real arm may do. Not used by the simulation."""

    speed_limit_mm_s: float = param(100.0, "every command's speed (vector norm) is clipped to "
                                    "this (and to robot.speed_limit_mm_s when that is set)",
                                    "mm/s", gt=0, le=1000.0, ui=(1.0, 500.0, 1.0))
    workspace_min_mm: tuple[float, float, float] = param(
        (-500.0, -500.0, -500.0), "lower corner of the workspace box the hand must stay in", "mm")
    workspace_max_mm: tuple[float, float, float] = param(
        (500.0, 500.0, 500.0), "upper corner of the workspace box", "mm")
    deadline_margin_s: float = param(0.05, "the watchdog stops the arm when a control-loop "
                                     "period exceeds the frame period by more than this", "s",
                                     gt=0, le=5.0, ui=(0.001, 1.0, 0.001))
    acceleration_m_s2: float = param(0.25, "tool acceleration of the UR speedL command", "m/s^2",
                                     gt=0, le=5.0)
    command_expiry_s: float = param(0.2, "every speed command expires on the robot's side: one "
                                    "older than this is zero speed (the loop renews it every "
                                    "frame; a stuck or killed loop stops the arm)", "s",
                                    gt=0, le=2.0, ui=(0.01, 1.0, 0.01))

    @model_validator(mode="after")
    def _box(self) -> RigParams:
        if any(lo >= hi for lo, hi in zip(self.workspace_min_mm, self.workspace_max_mm)):
            raise ValueError(f"workspace_min_mm must be below workspace_max_mm on every axis "
                             f"(got {list(self.workspace_min_mm)} and {list(self.workspace_max_mm)})")
        return self


class CircleParams(Section):
    """Target moving on a circle: p* = centre + radius (sin(w t + phase), cos(w t + phase))."""

    radius_px: float = param(150.0, "circle radius", "px", gt=0, ui=(1.0, 250.0, 1.0))
    rate_rad_s: float = param(0.2, "angular rate w (the paper's 1/5)", "rad/s",
                              ui=(-2.0, 2.0, 0.01))
    centre_px: tuple[float, float] = param((0.0, 0.0), "circle centre", "px")
    phase_rad: float = param(0.0, "phase at t = 0", "rad", ui=(-math.pi, math.pi, 0.01))


class Waypoint(Section):
    """One target position of the step task, active from t_s on."""

    t_s: float = param(0.0, "time from which this target is shown", "s", ge=0)
    x_px: float = param(0.0, "target image x", "px")
    y_px: float = param(0.0, "target image y", "px")


class StepsParams(Section):
    """Step task: the target jumps between still waypoints; the run stops on reaching the last."""

    waypoints: tuple[Waypoint, ...] = Field(
        default=(Waypoint(t_s=0.0, x_px=113.0, y_px=108.0), Waypoint(t_s=0.9, x_px=184.0, y_px=212.0)),
        description="targets in time order; the first must start at t_s = 0", min_length=1)
    reach_px: float = param(10.0, "stop when the measured error norm is under this on the last "
                            "waypoint; 0 = never stop", "px", ge=0, ui=(0.0, 50.0, 0.5))

    @field_validator("waypoints")
    @classmethod
    def _ordered(cls, value: tuple[Waypoint, ...]) -> tuple[Waypoint, ...]:
        if value[0].t_s != 0.0:
            raise ValueError(f"the first waypoint must have t_s = 0 (got {value[0].t_s})")
        times = [w.t_s for w in value]
        if times != sorted(times):
            raise ValueError(f"t_s must not decrease (got {times})")
        return value


class Figure8Params(Section):
    """Target on a figure eight (Gerono lemniscate): x = A sin(w t), y = B sin(2 w t)."""

    amplitude_x_px: float = param(150.0, "half-width A", "px", gt=0, ui=(1.0, 250.0, 1.0))
    amplitude_y_px: float = param(100.0, "half-height B", "px", gt=0, ui=(1.0, 250.0, 1.0))
    rate_rad_s: float = param(0.2, "angular rate w", "rad/s", ui=(-2.0, 2.0, 0.01))
    centre_px: tuple[float, float] = param((0.0, 0.0), "centre", "px")


class SquareParams(Section):
    """Target running around a square at constant speed, with sharp corners."""

    side_px: float = param(240.0, "side length", "px", gt=0, ui=(1.0, 450.0, 1.0))
    speed_px_s: float = param(30.0, "speed along the sides", "px/s", gt=0, ui=(1.0, 300.0, 1.0))
    centre_px: tuple[float, float] = param((0.0, 0.0), "centre", "px")


class SineParams(Section):
    """Target on a sine along one image axis, the other axis still: the input of a frequency
    response (``bode``): p*_axis = centre + A sin(2 pi f t + phase)."""

    axis: Literal["x", "y"] = param("x", "the image axis the target moves along")
    amplitude_px: float = param(10.0, "amplitude A", "px", gt=0, ui=(0.1, 250.0, 0.1), log=True)
    frequency_hz: float = param(1.0, "frequency f", "Hz", gt=0, le=1.0e4,
                                ui=(0.01, 100.0, 0.01), log=True)
    centre_px: tuple[float, float] = param((0.0, 0.0), "centre", "px")
    phase_rad: float = param(0.0, "phase at t = 0", "rad", ui=(-math.pi, math.pi, 0.01))


#: Every scenario.kind (scenario_kinds.py's table): each names its table in ScenarioParams
#: (scenario_model).
SCENARIO_KINDS: tuple[str, ...] = scenario_kinds.KINDS
ScenarioKind = Literal[SCENARIO_KINDS]  # type: ignore[valid-type]


class ScenarioParams(Section):
    """What the target does and for how long; only the table named by kind is used."""

    kind: ScenarioKind = param(SCENARIO_KINDS[0], "target motion: " + laws.one_of(SCENARIO_KINDS))
    duration_s: float = param(60.0, "length of the run", "s", gt=0, le=36000.0,
                              ui=(1.0, 600.0, 1.0))
    circle: CircleParams = Field(default_factory=CircleParams, description="circle target")
    steps: StepsParams = Field(default_factory=StepsParams, description="step task")
    figure8: Figure8Params = Field(default_factory=Figure8Params, description="figure-eight target")
    square: SquareParams = Field(default_factory=SquareParams, description="square target")
    sine: SineParams = Field(default_factory=SineParams, description="sine target on one axis")


def scenario_model(kind: str) -> type[BaseModel]:
    """The parameter model of a scenario kind (its table in ScenarioParams)."""
    return ScenarioParams.model_fields[kind].annotation  # type: ignore[return-value]


class NoiseParams(Section):
    """Zero-mean Gaussian noise added to every measured image position, clipped."""

    sigma_px: float = param(5.0 / 3.0, "standard deviation of the image noise", "px", ge=0,
                            ui=(0.0, 10.0, 0.01))
    clip_px: float = param(5.0, "the noise is clipped to +-clip_px; 0 = no clip", "px", ge=0,
                           ui=(0.0, 30.0, 0.1))
    seed: int = param(0, "seed of the noise generator", "1", ge=0, le=2**63 - 1,
                      ui=(0, 9999, 1))


class SimParams(Section):
    """Integration of the hand's motion and the divergence guard."""

    dt_s: float = param(0.001, "integration step of the hand motion (and of the ADRC when the "
                        "camera runs every step)", "s", gt=0, le=0.5, ui=(0.0001, 0.05, 0.0001))
    diverge_px: float = param(5000.0, "a run whose image position or target error leaves +-this "
                              "is stopped as diverged", "px", gt=0)
    diverge_mm_s: float = param(1.0e6, "a run whose command leaves +-this is stopped as diverged",
                                "mm/s", gt=0)


#: Kinds of disturbance event ([[disturbance]] kind): what each does is in DisturbanceParams.
DISTURBANCE_KINDS: tuple[str, ...] = ("input", "camera_bump", "plant_gain", "dropout",
                                      "image_offset")
INPUT_SHAPES: tuple[str, ...] = ("step", "ramp", "sine")
MAX_DISTURBANCES = 8  # events of one run (the kernel holds them in each member's constants)
#: The fields each kind reads beside kind, t0_s (and t1_s where it has a span).
DISTURBANCE_FIELDS: dict[str, tuple[str, ...]] = {
    "input": ("t1_s", "shape", "amplitude_mm_s", "frequency_hz"),
    "camera_bump": ("rotation_deg", "translation_mm"),
    "plant_gain": ("factor",),
    "dropout": ("t1_s",),
    "image_offset": ("t1_s", "offset_px"),
}


class DisturbanceParams(Section):
    """One disturbance event of a run (a [[disturbance]] table): something the controller is not
    told of, from t0_s on (until t1_s where the kind has a span; t1_s = 0: to the run's end).

    input: a velocity added to the hand's own (robot x, y, z, mm/s) while t0 <= t < t1: a step of
    amplitude_mm_s, a ramp from 0 at t0 to amplitude_mm_s at t1, or a sine of that amplitude at
    frequency_hz (phase 0 at t0). camera_bump: from t0 the camera is turned by rotation_deg
    (about its own x, y, z axes, in that order) and moved by translation_mm (world), on top of
    every earlier bump. plant_gain: from t0 the hand moves factor times the velocity it is given
    (a payload, a Jacobian change); the latest applies. dropout: no new measurement while
    t0 <= t < t1, the law is given the last one (as image mode's lost frames). image_offset: the
    measured position is offset_px off while t0 <= t < t1 (a camera or detector fault).
    """

    kind: Literal[DISTURBANCE_KINDS] = param(  # type: ignore[valid-type]
        "input", "what the event does: " + laws.one_of(DISTURBANCE_KINDS))
    t0_s: float = param(0.0, "when the event starts", "s", ge=0, le=36000.0)
    t1_s: float = param(0.0, "when it ends (input, dropout, image_offset); 0 = at the run's end",
                        "s", ge=0, le=36000.0)
    shape: Literal[INPUT_SHAPES] = param(  # type: ignore[valid-type]
        "step", "input: " + laws.one_of(INPUT_SHAPES))
    amplitude_mm_s: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), "input: velocity on robot x, y, z (a sine's amplitude)", "mm/s")
    frequency_hz: float = param(1.0, "input: the sine's frequency", "Hz", gt=0, le=1000.0)
    rotation_deg: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), "camera_bump: turn about the camera's own x, y, z axes", "deg")
    translation_mm: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), "camera_bump: the camera's move in the world", "mm")
    factor: float = param(1.0, "plant_gain: the hand moves factor times its given velocity", "1",
                          ge=-10.0, le=10.0)
    offset_px: tuple[float, float] = param((0.0, 0.0), "image_offset: the measurement's offset",
                                           "px")

    @model_validator(mode="after")
    def _fields_of_its_kind(self) -> DisturbanceParams:
        uses = DISTURBANCE_FIELDS[self.kind]
        # a field of another kind set off its default is a mistake (a saved preset writes every
        # field at its default, so "set" alone cannot tell)
        stray = [n for n, info in type(self).model_fields.items()
                 if n not in ("kind", "t0_s", *uses) and getattr(self, n) != info.default]
        if stray:
            raise ValueError(f"{', '.join(stray)}: not read by a {self.kind} disturbance (it "
                             f"reads {', '.join(uses)})")
        if "t1_s" in uses and self.t1_s != 0.0 and self.t1_s <= self.t0_s:
            raise ValueError(f"t1_s = {self.t1_s:g} s must be after t0_s = {self.t0_s:g} s "
                             f"(or 0: to the run's end)")
        if self.kind == "input" and self.shape == "ramp" and self.t1_s == 0.0:
            raise ValueError("a ramp input needs t1_s, when it reaches amplitude_mm_s")
        if self.kind == "plant_gain" and self.factor == 0.0:
            raise ValueError("factor must not be 0 (the hand would not move at all)")
        bad = [v for v in (*self.amplitude_mm_s, *self.rotation_deg, *self.translation_mm,
                           *self.offset_px) if not (abs(v) <= 1e6)]
        if bad:
            raise ValueError(f"a value of {bad[0]!r} is out of range (|v| <= 1e6)")
        return self


class MetricsParams(Section):
    """How the metrics of a run are measured."""

    catch_px: float = param(10.0, "catch-up: first time both image errors are under this", "px",
                            gt=0)
    settle_s: float = param(10.0, "steady-state metrics use t >= settle_s", "s", ge=0)
    band_px: float = param(5.0, "a disturbance event is recovered from once the image error "
                           "|e| stays under this", "px", gt=0)


class Preset(Section):
    """A whole handeye run: the root of a TOML preset."""

    meta: MetaParams = Field(default_factory=MetaParams)
    controller: ControllerParams = Field(default_factory=ControllerParams)
    camera: CameraParams = Field(default_factory=CameraParams)
    marker: MarkerParams = Field(default_factory=MarkerParams)
    robot: RobotParams = Field(default_factory=RobotParams)
    arm: ArmParams = Field(default_factory=ArmParams)
    mujoco: MujocoParams = Field(default_factory=MujocoParams)
    scenario: ScenarioParams = Field(default_factory=ScenarioParams)
    noise: NoiseParams = Field(default_factory=NoiseParams)
    sim: SimParams = Field(default_factory=SimParams)
    metrics: MetricsParams = Field(default_factory=MetricsParams)
    expect: ExpectParams = Field(default_factory=ExpectParams)
    rig: RigParams = Field(default_factory=RigParams)
    disturbance: list[DisturbanceParams] = Field(
        default_factory=list, max_length=MAX_DISTURBANCES,
        description="disturbance events ([[disturbance]] tables), in the order they start")

    @model_validator(mode="after")
    def _events_inside_the_run(self) -> Preset:
        end = self.scenario.duration_s
        starts = [d.t0_s for d in self.disturbance]
        for i, d in enumerate(self.disturbance):
            if d.t0_s >= end:
                raise ValueError(f"disturbance.{i}.t0_s: {d.t0_s:g} s is not inside the run "
                                 f"(scenario.duration_s = {end:g} s)")
        if starts != sorted(starts):
            raise ValueError(f"disturbance: the events must be listed in the order they start "
                             f"(t0_s = {starts})")
        return self

    @model_validator(mode="after")
    def _marker_can_be_detected(self) -> Preset:
        # image mode: a blur whose window round even a point does not fit in the image, or a
        # smallest blob larger than the image, would have every frame lost
        if self.camera.measure != "image":
            return self
        m, (width, height) = self.marker, self.camera.image_size_px
        window = 2 * (math.ceil(4.0 * m.blur_px) + 2) + 1 if m.blur_px > 0 else 3
        if window > min(width, height):
            raise ValueError(f"marker.blur_px: the blur's window round the marker "
                             f"({window} px) is larger than the {width} x {height} px image")
        if m.min_area_px >= width * height:
            raise ValueError(f"marker.min_area_px: {m.min_area_px:g} px^2 is not less than the "
                             f"{width} x {height} px image: no blob could be detected")
        return self

    @model_validator(mode="after")
    def _frame_period_multiple_of_dt(self) -> Preset:
        period, dt = self.camera.frame_period_s, self.sim.dt_s
        if period > 0.0:
            n = round(period / dt)
            if n < 1 or abs(n * dt - period) > 1e-9 * max(period, 1.0):
                raise ValueError(f"camera.frame_period_s: must be 0 or a whole multiple of sim.dt_s "
                                 f"(got {period} with dt_s = {dt})")
        return self

    @model_validator(mode="after")
    def _mujoco_steps(self) -> Preset:
        uses = self.robot.kinematics == "mujoco" or self.camera.measure == "mujoco"
        if not uses:
            return self
        if self.camera.measure == "mujoco" and self.robot.kinematics == "point":
            raise ValueError("camera.measure = \"mujoco\" renders the arm: it needs "
                             "robot.kinematics = \"arm\" or \"mujoco\"")
        h, frame = self.mujoco.timestep_s, self.frame_dt_s
        n = round(frame / h)
        if n < 1 or abs(n * h - frame) > 1e-9 * frame:
            raise ValueError(f"mujoco.timestep_s: {h:g} s does not divide the camera frame "
                             f"({frame:g} s: sim.dt_s times the steps per frame)")
        d = round(self.mujoco.servo_delay_s / h)
        if abs(d * h - self.mujoco.servo_delay_s) > 1e-9:
            raise ValueError(f"mujoco.servo_delay_s: {self.mujoco.servo_delay_s:g} s is not a "
                             f"whole multiple of mujoco.timestep_s = {h:g} s")
        return self

    @property
    def steps_per_frame(self) -> int:
        """Integration steps of sim.dt_s per camera frame (1 when the camera runs every step)."""
        period = self.camera.frame_period_s
        return max(1, round(period / self.sim.dt_s)) if period > 0.0 else 1

    @property
    def frame_dt_s(self) -> float:
        """Time between two camera frames (= between two controller updates), s."""
        return self.steps_per_frame * self.sim.dt_s


# A table that names a model defined below it (a field `x: Later | None`) keeps a forward
# reference in its model_fields until pydantic rebuilds it, which validating a whole Preset from a file never does; code that reads the fields
# (the dashboard's generated controls) then saw a ForwardRef and failed on `serve --preset
# file.toml`. Resolve any once here.
for _model in [m for m in list(globals().values())
               if isinstance(m, type) and issubclass(m, Section) and m is not Section]:
    _model.model_rebuild()
del _model
