"""Every parameter of a handeye run, defined once.

Each field carries its unit, its valid range, its default and a one-line meaning. Validation,
the TOML preset format, the JSON Schema, the CLI ``--set`` overrides and the dashboard's controls
are all derived from these models; nothing else retypes a range or a default.

The defaults are the paper's section 4.1 simulation (see docs/model.md), so ``Preset()`` is
the built-in ``paper-simulation`` preset.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, Field, create_model, field_validator, model_validator

from . import laws, scenario_kinds
# The base of the models and what a preset says about itself, in modules of their own; their
# names are part of this module's interface (params.Section, params.ExpectParams, ...).
from .params_meta import (ExpectParams, MetaParams, RobustProvenance,  # noqa: F401
                          TuneProvenance)
from .section import (DELTA_MIN, GAIN_MAX, JACOBIAN_MAX, Section, field_info,  # noqa: F401
                      nonzero, param)

EULER_SEQUENCES = ("ZYX", "XYZ", "ZYZ", "ZXZ", "XYX", "YZY", "zyx", "xyz", "zyz", "zxz")
ROBOT_AXES = ("x", "y", "z")
#: Index of a robot axis in a position vector (x, y, z): how robot.axis_map is read.
AXIS_INDEX: dict[str, int] = {axis: i for i, axis in enumerate(ROBOT_AXES)}


#: Bounds on an image, counted before any is allocated (image mode renders one per frame, the rig
#: decodes one per frame, the dashboard draws the image plane at a fixed width).
IMAGE_MPX_MAX = 400.0  # the largest camera.max_image_mpx: 400 Mpx (a 400 MB grey frame)
IMAGE_ASPECT_MAX = 16  # width / height and height / width, at most


class AxisGains(Section):
    """The 13 gains of one per-axis ADRC (paper eq. 12-13). Defaults: reading T1 of Table 1."""

    r: float = param(30.0, "TD speed factor: how fast z1 follows the target", "px^(1-α0)/s",
                     gt=0, le=GAIN_MAX, ui=(0.1, 1000.0, 0.1), log=True)
    alpha0: float = param(0.5, "TD fal exponent", "1", gt=0, le=1, ui=(0.01, 1.0, 0.01))
    delta0: float = param(0.1, "TD fal linear zone half-width", "px", gt=0, le=GAIN_MAX,
                          ui=(0.001, 100.0, 0.001), log=True)
    b1: float = param(10.0, "ESO gain on the output error (z2 correction)", "px^(1-α1)/s",
                      gt=0, le=GAIN_MAX, ui=(0.1, 2000.0, 0.1), log=True)
    alpha1: float = param(0.1, "ESO z2 fal exponent", "1", gt=0, le=1, ui=(0.01, 1.0, 0.01))
    delta1: float = param(0.1, "ESO z2 fal linear zone half-width", "px", gt=0, le=GAIN_MAX,
                          ui=(0.001, 100.0, 0.001), log=True)
    b2: float = param(10.0, "ESO gain of the disturbance estimate z3", "px^(1-α2)/s^2",
                      gt=0, le=GAIN_MAX, ui=(0.1, 5000.0, 0.1), log=True)
    alpha2: float = param(0.1, "ESO z3 fal exponent", "1", gt=0, le=1, ui=(0.01, 1.0, 0.01))
    delta2: float = param(0.1, "ESO z3 fal linear zone half-width", "px", gt=0, le=GAIN_MAX,
                          ui=(0.001, 100.0, 0.001), log=True)
    k0: float = param(60.0, "NLSEF gain: velocity commanded per unit of fal(z1 - z2)",
                      "mm/s per px^α", gt=0, le=GAIN_MAX, ui=(0.1, 2000.0, 0.1), log=True)
    alpha: float = param(0.9, "NLSEF fal exponent", "1", gt=0, le=1, ui=(0.01, 1.0, 0.01))
    delta: float = param(10.0, "NLSEF fal linear zone half-width", "px", gt=0, le=GAIN_MAX,
                         ui=(0.001, 100.0, 0.001), log=True)
    j_hat: float = param(0.9, "estimate of the diagonal image Jacobian entry (J11 or J22)", "px/mm",
                         ge=-JACOBIAN_MAX, le=JACOBIAN_MAX, ui=(-3.0, 3.0, 0.01))

    _j_hat_not_zero = field_validator("j_hat")(nonzero("u = u0 - z3 / j_hat"))

    @field_validator("delta0", "delta1", "delta2", "delta")
    @classmethod
    def _zone_not_vanishing(cls, value: float) -> float:
        if value < DELTA_MIN:  # after gt=0: a positive zone so narrow its slope overflows
            raise ValueError(f"must be >= {DELTA_MIN:g} (got {value:g}): fal's linear-zone slope "
                             f"delta^(alpha - 1) reaches 1/delta, which must stay finite")
        return value


GAIN_NAMES: tuple[str, ...] = tuple(AxisGains.model_fields)


class _ImageLawParams(Section):
    """The IBVS law's own gains, shared by the calibrated and the Broyden IBVS."""

    gain: float = param(5.0, "convergence rate λ of the image error", "1/s", gt=0,
                        ui=(0.01, 100.0, 0.01), log=True)
    feedforward: bool = param(False, "add the target's image velocity v*, estimated by a finite "
                              "difference of the target samples")


class IbvsParams(_ImageLawParams):
    """Calibrated IBVS (kind = "ibvs"): u = -λ J⁻¹ (p_m - p*) [+ J⁻¹ v*], see baselines.py.

    J is the image Jacobian at the hand's current position, restricted to the two driven robot
    axes (robot.axis_map), so it is 2x2. It is computed from the camera the IBVS was calibrated
    on: ``calibration`` when given (a camera table; only its intrinsics and pose are used), else
    the true simulated camera (a perfect calibration that follows every camera move).
    """

    calibration: CameraParams | None = Field(
        default=None, description="the camera IBVS was calibrated on, a table with the keys of "
        "[camera] (its Jacobian comes from this model); absent = the true camera. The robustness "
        "study sets it to the nominal camera while it moves the true one")


class BroydenParams(_ImageLawParams):
    """Uncalibrated IBVS (kind = "broyden"): the IBVS law (gain, feedforward) on an online
    Broyden estimate of the Jacobian instead of the true one.

    The 2x2 estimate over the driven robot axes starts at j0 and is corrected from the measured
    image motion Δp and the hand's own motion Δq each time the hand has moved min_step_mm since
    the last correction. forgetting = 1 is the plain Broyden update with gain update_gain;
    forgetting < 1 is its recursive-least-squares form with that forgetting factor.
    """

    j0: tuple[float, float, float, float] = param(
        (0.9, 0.0, 0.0, 0.9), "initial Jacobian estimate (J11, J12, J21, J22) over the driven "
        "robot axes", "px/mm")
    update_gain: float = param(0.1, "Broyden update gain β (1 = the full secant correction)", "1",
                               gt=0, le=2.0, ui=(0.001, 2.0, 0.001), log=True)
    min_step_mm: float = param(5.0, "hand motion between two updates of the estimate; larger "
                               "rejects more image noise", "mm", ge=0, ui=(0.0, 50.0, 0.1))
    forgetting: float = param(1.0, "forgetting factor of the RLS form; 1 = plain Broyden", "1",
                              gt=0, le=1.0, ui=(0.5, 1.0, 0.001))
    rls_p0: float = param(1.0, "initial covariance of the RLS form (forgetting < 1), times I",
                          "1/mm^2", gt=0, ui=(0.001, 1000.0, 0.001), log=True)

    @field_validator("j0")
    @classmethod
    def _j0_invertible(cls, value: tuple[float, float, float, float]) -> tuple[float, ...]:
        a, b, c, d = value
        if a * d - b * c == 0.0:
            raise ValueError(f"must be invertible, J11 J22 - J12 J21 != 0 (got {list(value)})")
        return value


class LadrcAxisGains(Section):
    """Linear ADRC of one image axis, Gao's bandwidth parameterisation (see controllers/ladrc.py)."""

    omega_o: float = param(40.0, "observer bandwidth ω_o (gains 2 ω_o, ω_o²)", "rad/s", gt=0,
                           le=GAIN_MAX, ui=(0.1, 2000.0, 0.1), log=True)
    omega_c: float = param(10.0, "controller bandwidth ω_c", "rad/s", gt=0, le=GAIN_MAX,
                           ui=(0.1, 500.0, 0.1), log=True)
    b0: float = param(0.5, "input gain estimate b0 (the diagonal Jacobian entry)", "px/mm",
                      ge=-JACOBIAN_MAX, le=JACOBIAN_MAX, ui=(-3.0, 3.0, 0.01))

    _b0_not_zero = field_validator("b0")(nonzero("u = (...) / b0"))


class LadrcParams(Section):
    """Linear ADRC (kind = "ladrc"): a 2-state ESO and a P law per image axis."""

    discretisation: Literal["euler", "zoh"] = param(
        "euler", "how the ESO is stepped each substep h: euler = explicit Euler from the previous "
        "u (unstable from omega_o h of about 0.8); zoh = the exact zero-order-hold observer of "
        "pyadrc's StateSpace (double pole at exp(-omega_o h), stable at any omega_o h)")
    feedforward: bool = param(False, "add dp*/dt, estimated by a finite difference of the "
                              "target samples, to the control law")
    x: LadrcAxisGains = Field(default_factory=LadrcAxisGains, description="LADRC of image axis x")
    y: LadrcAxisGains = Field(default_factory=LadrcAxisGains, description="LADRC of image axis y")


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
    x: AxisGains = Field(default_factory=AxisGains, description="ADRC of image axis x")
    y: AxisGains = Field(default_factory=AxisGains, description="ADRC of image axis y")
    ibvs: IbvsParams = Field(default_factory=IbvsParams, description="calibrated IBVS baseline")
    broyden: BroydenParams = Field(default_factory=BroydenParams,
                                   description="uncalibrated (Broyden) IBVS baseline")
    ladrc: LadrcParams = Field(default_factory=LadrcParams, description="linear ADRC baseline")


def _with_law_tables(base: type[Section]) -> type[Section]:
    """``base`` with the table of every law written as one module (laws.MODULES): the field
    ``controller.<kind>``, of the model that module defines."""
    tables = {m.FACTS.table.split(".")[-1]: (m.MODEL, Field(default_factory=m.MODEL,
                                                            description=m.FACTS.label))
              for m in laws.MODULES.values()}
    if not tables:
        return base
    return create_model(base.__name__, __base__=base, __module__=__name__, __doc__=base.__doc__,
                        **tables)


ControllerParams = _with_law_tables(ControllerParams)  # type: ignore[misc]


class CameraParams(Section):
    """Pinhole camera fixed in the world; image origin at the image centre, x right, y down."""

    focal_mm: float = param(6.0, "focal length", "mm", gt=0, ui=(1.0, 50.0, 0.1))
    pixel_pitch_mm: tuple[float, float] = param(
        (4.9 / 582, 3.7 / 512), "size of one pixel along image x and y", "mm/px")
    fx_px: float | None = param(None, "focal length in pixels along x; overrides focal_mm / pitch",
                                "px", gt=0)
    fy_px: float | None = param(None, "focal length in pixels along y; overrides focal_mm / pitch",
                                "px", gt=0)
    image_size_px: tuple[int, int] = param(
        (582, 512), "image width and height; their product at most max_image_mpx, their ratio "
        f"at most {IMAGE_ASPECT_MAX}", "px")
    max_image_mpx: float = param(
        16.0, "the largest image (width x height) image mode renders and a rig camera may "
        "deliver, checked before any image is allocated; raise it for a larger sensor", "Mpx",
        gt=0, le=IMAGE_MPX_MAX)
    euler_seq: Literal[EULER_SEQUENCES] = param(  # type: ignore[valid-type]
        "ZYX", "Euler sequence of euler_deg, scipy convention (upper case intrinsic, lower extrinsic)")
    euler_deg: tuple[float, float, float] = param(
        (80.0, -70.0, -160.0), "camera rotation angles (psi, theta, phi) in euler_seq order", "deg")
    translation_mm: tuple[float, float, float] = param(
        (40.0, 10.0, 1500.0), "camera translation; its meaning follows pose_form", "mm")
    pose_form: Literal["world_to_camera", "camera_in_world"] = param(
        "world_to_camera",
        "world_to_camera: P_cam = R W + T; camera_in_world: R, T are the camera's orientation "
        "and position in the world (P_cam = R^T (W - T))")
    frame_period_s: float = param(0.0, "camera frame period; 0 = a new image every sim.dt_s", "s",
                                  ge=0, le=1.0, ui=(0.0, 0.2, 0.001))
    delay_frames: int = param(0, "measurement delay", "frames", ge=0, le=100, ui=(0, 20, 1))
    measure: Literal["projection", "image", "mujoco"] = param(
        "projection", "projection: pm is the exact projection (+ noise), in the compiled kernel; "
        "image: each frame is rendered with the [marker] and pm is what a blob detector finds in "
        "it (+ noise), also in the compiled kernel (raster.py: OpenCV's render and detector); "
        "mujoco: each frame is MuJoCo's rendering of the arm, the marker and the floor, measured "
        "by the same detector (needs the mujoco extra and an OpenGL: MUJOCO_GL=egl or osmesa)")
    max_lost_frames: int = param(10, "image mode: consecutive frames without a detection the run "
                                 "tolerates (the law keeps the last measurement); one more stops "
                                 "it as lost", "frames", ge=0, le=100000, ui=(0, 200, 1))

    @field_validator("pixel_pitch_mm", "image_size_px")
    @classmethod
    def _positive_pair(cls, value: tuple[float, float]) -> tuple[float, float]:
        if any(v <= 0 for v in value):
            raise ValueError(f"both entries must be > 0 (got {list(value)})")
        return value

    @field_validator("image_size_px")
    @classmethod
    def _aspect(cls, value: tuple[int, int]) -> tuple[int, int]:
        w, h = value
        if max(w, h) > IMAGE_ASPECT_MAX * min(w, h):
            raise ValueError(f"width / height must be between 1/{IMAGE_ASPECT_MAX} and "
                             f"{IMAGE_ASPECT_MAX} (got {list(value)})")
        return value

    @model_validator(mode="after")
    def _image_fits(self) -> CameraParams:
        w, h = self.image_size_px
        if w * h > self.max_image_mpx * 1e6:
            raise ValueError(f"image_size_px {[w, h]} is {w * h / 1e6:,.1f} Mpx, more than "
                             f"camera.max_image_mpx = {self.max_image_mpx:g} allows (raise it, "
                             f"up to {IMAGE_MPX_MAX:g}, for a larger sensor)")
        return self

    @property
    def fx(self) -> float:
        """Focal length along image x in pixels."""
        return self.fx_px if self.fx_px is not None else self.focal_mm / self.pixel_pitch_mm[0]

    @property
    def fy(self) -> float:
        """Focal length along image y in pixels."""
        return self.fy_px if self.fy_px is not None else self.focal_mm / self.pixel_pitch_mm[1]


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


# A table that names a model defined below it (IbvsParams.calibration: CameraParams | None) keeps a
# forward reference in its model_fields until pydantic rebuilds it, which validating a whole
# Preset from a file never does; code that reads the fields (the dashboard's generated controls)
# then saw a ForwardRef and failed on `serve --preset file.toml`. Resolve them all once here.
for _model in [m for m in list(globals().values())
               if isinstance(m, type) and issubclass(m, Section) and m is not Section]:
    _model.model_rebuild()
del _model
