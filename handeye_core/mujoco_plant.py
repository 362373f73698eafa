"""The dynamic UR5 in MuJoCo: ur5_mjcf.py's model, its joint servos, and its rendered camera.

:class:`MujocoArm` holds one MuJoCo model and its data. :meth:`MujocoArm.frame` moves it over one
camera frame: at every MuJoCo step (``mujoco.timestep_s``) the hand's Cartesian command goes
through the kinematic arm's own chain (kernel.hand_advance's velocity lag, speed limit and
disturbance events, then kernel.arm_rate_step, the damped-least-squares resolved rate with its
joint speed and position limits) from the joint angles MuJoCo has now; the joint velocity that
step would take, ``(q_next - q) / h``, is the servos' target. The targets reach the servos
``mujoco.servo_delay_s`` late (a ring of whole steps), and each servo drives its joint's velocity
towards its target with ``kv = 2 pi f_b I_jj`` (f_b the servo bandwidth, I_jj the joint's inertia,
armature included, at the home pose), so a lone joint's velocity follows its target as a first
order lag of bandwidth f_b; coupling, Coriolis forces and the other poses' inertia make the arm
differ from that, as a real one does. MuJoCo's implicit-in-velocity integrator keeps a stiff
(ideal) servo stable.

The command chain is compiled (numba) and called once per MuJoCo step on MuJoCo's own arrays;
MuJoCo itself is stepped from Python, one ``mj_step`` per step (benchmarks/bench_mujoco.py
measures the cost against the kinematic arm).

:class:`MujocoCamera` renders the preset's camera view of the same model (arm, marker, floor,
lights) offscreen into an 8-bit grey frame for imaging.py's detector. MuJoCo picks its OpenGL
from ``MUJOCO_GL`` (``egl`` with a GPU, ``osmesa`` in software); without one
:func:`renderer_problem` says so in one line.

Imports MuJoCo on first use, so the rest of the core loads without it.
"""

from __future__ import annotations

import atexit
import functools
import math
import warnings
import weakref

import numpy as np

from . import kernel as K
from .camera import Camera
from .errors import PresetError
from .events import N_EV, hand_at
from .jit import njit
from .params import Preset
from .ur5_mjcf import mjcf

INSTALL = 'pip install "handeye[mujoco]"'
_OPEN: weakref.WeakSet = weakref.WeakSet()  # live renderers, closed at exit at the latest


@atexit.register
def _close_all() -> None:
    """Close what is still open before the interpreter tears MuJoCo's GL down (the renderer's
    own destructor raised then)."""
    for camera in list(_OPEN):
        camera.close()


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise PresetError([f"robot.kinematics / camera.measure = \"mujoco\" needs MuJoCo: "
                           f"{INSTALL}"]) from None
    except RuntimeError as exc:  # MuJoCo refuses a bad MUJOCO_GL as it is imported
        raise PresetError([f"MuJoCo does not load: {str(exc)[:160]}"]) from None
    return mujoco


def available() -> bool:
    """Whether the mujoco package imports."""
    try:
        _mujoco()
    except PresetError:
        return False
    return True


@functools.cache
def renderer_problem() -> str | None:
    """None when MuJoCo can render offscreen here, else the one line that says why not (tried
    once per process, on a one-pixel model)."""
    try:
        mujoco = _mujoco()
    except PresetError as exc:
        return exc.problems[0]
    try:
        with warnings.catch_warnings():  # GLFW warns as well as raising without a display
            warnings.simplefilter("ignore")
            model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
            renderer = mujoco.Renderer(model, 1, 1)
            renderer.close()
    except Exception as exc:  # no display, no EGL device, no libOSMesa: what MuJoCo raises varies
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return (f"camera.measure = \"mujoco\": MuJoCo cannot render here ({first[:120]}); set "
                f"MUJOCO_GL=egl (a GPU) or MUJOCO_GL=osmesa (apt install libosmesa6)")
    return None


@njit(cache=True)
def servo_targets(pf, pi, q, v, t, h, lag, n_ev, fr, jv, hand, W, qn, ring, k, ctrl):
    """The servos' velocity targets of MuJoCo step k (time t s, step h s) into ring, and the
    target ``len(ring) - 1`` steps old into ctrl (zero until that many steps were taken).

    v (3,) is the hand's velocity state mm/s: the frame's command, held in v[3:6] of the
    caller's array, goes through the lag (factor ``lag`` per step) and the speed limit as
    kernel.hand_advance does; the motion (v and the events in force) through arm_rate_step from
    the joint angles q MuJoCo has now, into qn; the target is (qn - q) / h rad/s."""
    limit = pf[K.PF_LIMIT]
    for r in range(3):
        v[r] += lag * (v[3 + r] - v[r])
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if speed > limit:
        for r in range(3):
            v[r] *= limit / speed
    mx, my, mz = v[0], v[1], v[2]
    if n_ev:
        g, dx, dy, dz = hand_at(pf[K.PF_EV:K.PF_EV + N_EV], n_ev, t)
        mx, my, mz = g * v[0] + dx, g * v[1] + dy, g * v[2] + dz
    for i in range(6):
        qn[i] = q[i]
    K._chain_hand(qn, fr, hand)
    K.arm_rate_step(pf, qn, mx, my, mz, h, fr, jv, hand, W)
    n = ring.shape[0]
    slot = k % n
    for i in range(6):
        ring[slot, i] = (qn[i] - q[i]) / h
    old = (k + 1) % n
    for i in range(6):
        ctrl[i] = ring[old, i] if k + 1 >= n else 0.0


class MujocoArm:
    """One member's UR5 in MuJoCo, built from a preset; joint angles carried over on a rebuild."""

    def __init__(self, preset: Preset, q: np.ndarray):
        self.mujoco = _mujoco()
        self._xml = ""
        self.build(preset, q)

    def build(self, preset: Preset, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """(Re)compile the model of ``preset`` at joint angles q rad (velocities qd rad/s)."""
        mj = self.mujoco
        xml = mjcf(preset)
        if xml != self._xml:
            self.model = mj.MjModel.from_xml_string(xml)
            self.data = mj.MjData(self.model)
            self._xml = xml
            self.flange = self.model.site("flange").id
            self.marker = self.model.geom("marker").id
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0 if qd is None else qd
        self.data.ctrl[:] = 0.0
        self.set_servo(preset)
        self.mujoco.mj_forward(self.model, self.data)
        self._scratch = (np.empty((7, 3, 4)), np.empty((3, 6)), np.empty(3), np.empty(3),
                         np.empty(6))
        self.v = np.zeros(6)  # the hand's velocity state (0:3) and the frame's command (3:6)

    def set_servo(self, preset: Preset) -> None:
        """The servos' gains and delay of ``preset`` (mujoco.servo_*), from the next step on."""
        mj, m = self.mujoco, self.model
        self.h = float(m.opt.timestep)
        d = mj.MjData(m)
        d.qpos[:] = np.radians(np.asarray(preset.arm.home_deg))
        mj.mj_forward(m, d)
        inertia = np.zeros((m.nv, m.nv))
        mj.mj_fullM(m, d, inertia)
        kv = 2.0 * math.pi * preset.mujoco.servo_bandwidth_hz * np.diag(inertia)
        m.actuator_gainprm[:, 0] = kv  # a velocity actuator: force = kv (ctrl - qdot)
        m.actuator_biasprm[:, 2] = -kv
        self.kv = kv
        steps = round(preset.mujoco.servo_delay_s / self.h)
        if not hasattr(self, "ring") or self.ring.shape[0] != steps + 1:
            self.ring = np.zeros((steps + 1, 6))
            self.k = 0  # steps taken into this ring
        tau = preset.robot.lag_tau_s
        self.lag = 1.0 if tau == 0.0 else -math.expm1(-self.h / tau)

    def set_q(self, q: np.ndarray) -> None:
        """Put the arm at rest at joint angles q rad (a kinematic arm's pose, for rendering)."""
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0
        self.mujoco.mj_kinematics(self.model, self.data)

    def frame(self, pf: np.ndarray, pi: np.ndarray, ux: float, uy: float, t: float,
              frame_dt: float) -> bool:
        """Hold the command (ux, uy) mm/s on the driven axes over one frame from t s; False when
        MuJoCo's state went non-finite (an unstable model)."""
        mj, m, d = self.mujoco, self.model, self.data
        c = [0.0, 0.0, 0.0]
        ix, iy = int(pi[K.PI_IX]), int(pi[K.PI_IY])
        c[ix], c[iy] = ux, uy  # distinct axes (robot.axis_map)
        self.v[3:] = c
        fr, jv, hand, W, qn = self._scratch
        n_ev = int(pi[K.PI_NEV])
        h = self.h
        steps = round(frame_dt / h)
        for j in range(steps):
            servo_targets(pf, pi, d.qpos, self.v, t + j * h, h, self.lag, n_ev, fr, jv, hand, W,
                          qn, self.ring, self.k, d.ctrl)
            self.k += 1
            mj.mj_step(m, d)
        # mj_step leaves the bodies (the flange) where its last step started: put them at qpos
        mj.mj_kinematics(m, d)
        return bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())

    def hand_mm(self) -> np.ndarray:
        """The flange origin in the world, mm."""
        return 1000.0 * self.data.site_xpos[self.flange]

    def q(self) -> np.ndarray:
        return self.data.qpos.copy()


class MujocoCamera:
    """Offscreen renders of a MujocoArm's scene from the preset's camera, 8-bit grey."""

    def __init__(self, plant: MujocoArm, preset: Preset):
        problem = renderer_problem()
        if problem is not None:
            raise PresetError([problem])
        self.plant = plant
        cam = Camera.from_params(preset.camera)
        self.size = (cam.width, cam.height)
        self.renderer = plant.mujoco.Renderer(plant.model, cam.height, cam.width)
        self._model = plant.model
        _OPEN.add(self)

    def set_pose(self, R: np.ndarray, t: np.ndarray) -> None:
        """The camera moved (a camera bump): render from pose (R, t mm) from now on."""
        m = self.plant.model
        cid = m.camera("eye").id
        m.cam_pos[cid] = -R.T @ t / 1000.0
        frame = np.column_stack([R[0], -R[1], -R[2]])  # MuJoCo's camera looks down -z, y up
        self.plant.mujoco.mju_mat2Quat(m.cam_quat[cid], frame.ravel())

    def render(self) -> np.ndarray:
        """The camera's current view (height, width) uint8."""
        if self.plant.model is not self._model:  # rebuilt: a new renderer for the new model
            self.close()
            self.renderer = self.plant.mujoco.Renderer(self.plant.model, self.size[1],
                                                       self.size[0])
            self._model = self.plant.model
        # the camera's world pose from the model's (set_pose): mj_kinematics (set_q) leaves it
        mj = self.plant.mujoco
        mj.mj_camlight(self.plant.model, self.plant.data)
        self.renderer.update_scene(self.plant.data, camera="eye")
        rgb = self.renderer.render()
        # ITU-R BT.601 luma, as OpenCV's RGB2GRAY
        grey = rgb @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
        return np.rint(grey).astype(np.uint8)

    def close(self) -> None:
        """Free the GL context now (its destructor raised at interpreter exit)."""
        renderer, self.renderer = getattr(self, "renderer", None), None
        if renderer is not None:
            renderer.close()
