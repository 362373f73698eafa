"""The rig's camera sources and robots, behind two small interfaces.

Cameras (``read() -> 8-bit grey frame or None at the end``): ``sim`` renders what the preset's
camera sees of the robot's hand (handeye_core.imaging, the renderer of image mode); ``mujoco``
is MuJoCo's rendering of the UR5 at the robot's joint angles, with the marker, floor and lights
(handeye_core.mujoco_plant.MujocoCamera, the simulation's camera.measure = "mujoco"); a device
index, a video file or an image-sequence pattern (``frames/%04d.png``) open through
``cv2.VideoCapture``; a folder reads its images in name order.

Robots (world frame of the preset, mm and mm/s): ``sim`` is the preset's simulated hand
(kernel.hand_step through plant.Plant: its lag, speed limit and kinematics), driven by the held
command; ``mujoco`` is the dynamic UR5 of handeye_core.mujoco_plant (its joint servos'
bandwidth and delay, [mujoco]) driven the same way; ``ur:HOST`` is a UR arm through ur-rtde (``pip install 'handeye[rig]'``):
``speedL`` with the tool speed in m/s in the robot's base frame (the preset's [arm] base pose
maps world to base), ``speedStop`` to stop, ``getActualTCPPose`` for the hand; its watchdog,
connect deadline and bounded calls are in app/rig/ur.py.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from handeye_core import kernel as K
from handeye_core.camera import Camera
from handeye_core.errors import clip
from handeye_core.events import (CAMERA_BUMP, EV_KIND, N_EV, N_EVF, camera_at, cameras,
                                 measurement_at, pack)
from handeye_core.errors import PresetError
from handeye_core.imaging import Renderer
from handeye_core.members import pack_hand
from handeye_core.params import Preset
from handeye_core.plant import Plant

from app.rig.link import Link
from app.rig.ur import URRobot

log = logging.getLogger(__name__)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm")


class Robot(Protocol):
    """A robot the loop drives. Two optional methods make its commands expire on its own side
    (called through :func:`kick` and :func:`set_expiry`, no-ops when a robot lacks them):
    ``set_expiry(seconds)`` once at start, then ``kick()`` every frame; a robot that misses a
    kick for longer than the expiry stops by itself (the simulated arm: a command older than the
    expiry is zero speed; a UR: ur-rtde's ``setWatchdog`` / ``kickWatchdog``)."""

    def position(self) -> np.ndarray: ...  # the hand in the world, mm
    def speed(self, v_mm_s: np.ndarray) -> None: ...  # hold this hand velocity (world, mm/s)
    def stop(self) -> None: ...  # zero speed now
    def tick(self, elapsed_s: float) -> None: ...  # time passed since the last tick
    def close(self) -> None: ...


def kick(robot: Robot) -> None:
    """Tell the robot the loop is alive (each frame); a no-op for a robot without ``kick``."""
    getattr(robot, "kick", lambda: None)()


def set_expiry(robot: Robot, seconds: float) -> None:
    """Ask the robot to stop by itself when no command or kick came for ``seconds`` (no-op for a
    robot without ``set_expiry``)."""
    getattr(robot, "set_expiry", lambda s: None)(seconds)


class CameraSource(Protocol):
    def read(self) -> np.ndarray | None: ...  # the next 8-bit grey frame, None at the end
    def close(self) -> None: ...


def grey(frame: np.ndarray) -> np.ndarray:
    """An 8-bit single-channel frame of any frame OpenCV reads."""
    import cv2

    if frame.ndim == 3:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY if frame.shape[2] == 3
                             else cv2.COLOR_BGRA2GRAY)
    if frame.dtype != np.uint8:
        frame = cv2.convertScaleAbs(frame)
    return frame


class SimRobot:
    """The preset's simulated hand, holding the last commanded velocity between ticks until the
    command expires (rig.command_expiry_s of simulated time: then it is zero speed)."""

    def __init__(self, preset: Preset):
        cam = Camera.from_params(preset.camera)
        start = cam.back_project(preset.robot.start_px, preset.robot.start_depth_mm)
        self.dt = preset.sim.dt_s
        self.plant = Plant(preset.robot, preset.arm, self.dt, start)
        self.axes = [("xyz".index(a)) for a in preset.robot.axis_map]
        self.command = np.zeros(3)
        self.expiry_s = preset.rig.command_expiry_s
        self.t = 0.0  # simulated time, s (the sum of the ticks)
        self.stamp = 0.0  # when the command was given, simulated s
        self._owed = 0.0
        # the preset's hand events (input velocities, plant gains: events.hand_at) from the run's
        # start on, a simulated time (None: not started, no event)
        self.plant.set_events(preset)
        self.run_t0: float | None = 0.0

    def position(self) -> np.ndarray:
        return np.array(self.plant.W)

    def joints(self) -> np.ndarray | None:
        """The arm's joint angles, rad (None for a point hand)."""
        return self.plant.q

    def speed(self, v_mm_s: np.ndarray) -> None:
        self.command = np.asarray(v_mm_s, dtype=float).copy()
        self.stamp = self.t

    def stop(self) -> None:
        self.command = np.zeros(3)

    def set_expiry(self, seconds: float) -> None:
        self.expiry_s = seconds

    def set_events(self, preset: Preset) -> None:
        """The hand's events of ``preset`` from the next step on (a live change of the preset)."""
        self.plant.set_events(preset)

    def kick(self) -> None:
        pass  # only a new command renews the expiry: a loop that kicks but commands nothing stops

    def tick(self, elapsed_s: float) -> None:
        """Integrate over the elapsed time, in steps of sim.dt_s: the command until it expires,
        zero speed after."""
        elapsed_s = max(elapsed_s, 0.0)
        live = min(max(self.stamp + self.expiry_s - self.t, 0.0), elapsed_s)
        end = self.t + elapsed_s
        self.t += live
        self._advance(live, self.command)
        if live < elapsed_s:
            self.command = np.zeros(3)  # expired
            self.t = end
            self._advance(elapsed_s - live, self.command)
        self.t = end

    def _advance(self, seconds: float, v: np.ndarray) -> None:
        start = self.t - (seconds + self._owed)  # simulated time of the first step to take
        self._owed += seconds
        n = int(self._owed / self.dt + 1e-9)
        if n:
            self._owed -= n * self.dt
            run_t = -math.inf if self.run_t0 is None else start - self.run_t0
            # the plant drives the two mapped axes: a command off them is never sent (loop.py)
            self.plant.advance(v[self.axes[0]], v[self.axes[1]], n, run_t)

    def close(self) -> None:
        self.stop()


def _mujoco_plant():
    """handeye_core.mujoco_plant, or the one line saying how to install MuJoCo."""
    from handeye_core import mujoco_plant

    if not mujoco_plant.available():
        raise RuntimeError(f"--robot mujoco / --camera mujoco need MuJoCo: {mujoco_plant.INSTALL}")
    return mujoco_plant


class MujocoRobot(SimRobot):
    """The dynamic UR5 in MuJoCo (handeye_core.mujoco_plant.MujocoArm) as the rig's robot: the
    held command goes through the kinematic arm's chain into the joint servos' targets at every
    mujoco.timestep_s, with the servos' bandwidth and delay; the command expires as
    :class:`SimRobot`'s does. It starts at rest on the preset's start (the arm's IK). A MuJoCo
    state that goes non-finite stops it for good: zero speed, and :meth:`position` raises."""

    def __init__(self, preset: Preset):
        mp = _mujoco_plant()
        arm_robot = preset.robot.model_copy(update={"kinematics": "arm"})
        super().__init__(preset.model_copy(update={"robot": arm_robot}))
        self.pf, self.pi = np.zeros(K.N_PF), np.zeros(K.N_PI, dtype=np.int64)
        s = np.zeros(K.N_S)
        s[K.S_W:K.S_W + 3] = self.plant.W
        pack_hand(self.pf, self.pi, s, arm_robot, preset.arm, preset.mujoco.timestep_s)
        try:
            self.arm = mp.MujocoArm(preset, self.plant.q)
        except PresetError as exc:
            raise RuntimeError(f"--robot mujoco: {exc.problems[0]}") from None
        self.dt = self.arm.h
        self.failed = ""

    def position(self) -> np.ndarray:
        if self.failed:
            raise RuntimeError(f"the MuJoCo arm stopped: {self.failed}")
        return self.arm.hand_mm().copy()

    def joints(self) -> np.ndarray | None:
        return self.arm.q()

    def stop(self) -> None:
        """Zero speed now: the servos' targets in flight (the delay) are dropped too, so they
        brake at once, as a UR's speedStop bypasses the servoJ lookahead."""
        self.command = np.zeros(3)
        self.arm.ring[:] = 0.0
        self.arm.v[:] = 0.0

    def _advance(self, seconds: float, v: np.ndarray) -> None:
        from handeye_core.mujoco_loop import UNSTABLE_REASON

        self._owed += seconds
        n = int(self._owed / self.dt + 1e-9)
        if not n or self.failed:
            return
        self._owed -= n * self.dt
        # the plant drives the two mapped axes: a command off them is never sent (loop.py)
        ok = self.arm.frame(self.pf, self.pi, float(v[self.axes[0]]), float(v[self.axes[1]]),
                            self.t, n * self.dt)
        if not ok:
            self.failed = UNSTABLE_REASON
            self.command = np.zeros(3)


class SimArm:
    """The simulated arm as a machine of its own: a thread of the page's process integrates a
    :class:`SimRobot` on the wall clock, driven by the command the loop's process writes into the
    shared block (link.py), and publishes the hand there. It honours the gate and the expiry
    itself, so a loop stuck in a camera read, or killed, cannot keep it moving: zero speed when
    the gate is closed, the command is older than rig.command_expiry_s or cannot be read."""

    def __init__(self, preset: Preset, link: Link, tick_s: float = 0.002, robot: str = "sim"):
        self.sim = MujocoRobot(preset) if robot == "mujoco" else SimRobot(preset)
        self.sim.run_t0 = None  # the events wait for the loop's start (link.start_time)
        self.link, self.tick_s = link, tick_s
        self._quit = threading.Event()
        self._lock = threading.Lock()  # the thread against halt()
        self.link.send_position(self.sim.position())
        self.link.send_joints(self.sim.joints())
        self._thread = threading.Thread(target=self._run, name="rig-sim-arm", daemon=True)
        self._thread.start()

    def applied(self, now: float) -> tuple[np.ndarray, float]:
        """(the speed the arm holds, its stamp), monotonic s: zero unless gated, fresh, readable."""
        got = self.link.command()
        if got is None or not self.link.armed:
            return np.zeros(3), now
        stamp, v = got
        if now - stamp > self.sim.expiry_s or not np.isfinite(v).all():
            return np.zeros(3), now
        return v, stamp

    def set_events(self, preset: Preset) -> None:
        """The hand's events of ``preset`` from the next tick on (a live change of the preset)."""
        with self._lock:
            self.sim.set_events(preset)

    def halt(self) -> None:
        """Zero speed now (the page's stop: it does not wait for the next tick)."""
        with self._lock:
            self.sim.stop()

    def _run(self) -> None:
        last = time.monotonic()
        while not self._quit.wait(self.tick_s):
            with self._lock:
                now = time.monotonic()
                v, stamp = self.applied(now)
                self.sim.command = v
                self.sim.stamp = self.sim.t - (last - stamp)  # the stamp on the simulated clock
                t0 = self.link.start_time()
                if self.sim.run_t0 is None and t0 is not None:
                    self.sim.run_t0 = self.sim.t - (last - t0)  # the loop's start, simulated
                self.sim.tick(now - last)
                last = now
                try:
                    w = self.sim.position()
                except RuntimeError:  # the MuJoCo arm went unstable: the loop's read stops it
                    self.link.send_failure()
                    continue
                self.link.send_joints(self.sim.joints(), now)
                self.link.send_position(w, now)

    def close(self) -> None:
        self._quit.set()
        self._thread.join(timeout=2.0)
        self.sim.stop()


class LinkedRobot:
    """The loop's side of a :class:`SimArm`: commands go into the shared block, the hand is read
    from it (the loop's process; the arm lives in the page's)."""

    def __init__(self, link: Link):
        self.link = link
        self._lock = threading.Lock()  # one writer of the command group (link.py) per process

    def position(self) -> np.ndarray:
        return self.link.position()

    def joints(self) -> np.ndarray | None:
        return self.link.joints()

    def speed(self, v_mm_s: np.ndarray) -> None:
        with self._lock:
            self.link.send_command(v_mm_s)

    def stop(self) -> None:
        with self._lock:
            self.link.send_command(np.zeros(3))

    def tick(self, elapsed_s: float) -> None:
        pass  # the arm moves on its own clock

    def close(self) -> None:
        self.stop()


class SimCamera:
    """Image mode's renderer looking at a robot's hand (normally the simulated one). The
    preset's camera bumps move it (events.camera_at at the run's time, :meth:`at`); its
    measurement events (dropouts, image offsets) are the loop's (loop.py)."""

    def __init__(self, preset: Preset, robot: Robot):
        self.nominal = Camera.from_params(preset.camera)
        self.renderer = Renderer(self.nominal, preset.marker, preset.noise.seed)
        self.robot = robot
        self._w = robot.position()
        self.ev = np.zeros(N_EV)
        self.set_events(preset)

    def set_events(self, preset: Preset) -> None:
        """The camera and measurement events of ``preset`` from the next frame on."""
        self.nev = pack(self.ev, preset)
        self.bumped = [cam for _, cam in cameras(preset)]
        self.bump = -2  # at() chooses the camera again

    def at(self, t_s: float) -> None:
        """The run's time of the next frame (s): the camera of the latest bump by then."""
        now = camera_at(self.ev, self.nev, t_s) if self.nev else -1
        if now != self.bump:
            self.bump = now
            k = sum(1 for i in range(now + 1)
                    if self.ev[i * N_EVF + EV_KIND] == CAMERA_BUMP) - 1
            self.renderer.cam = self.nominal if now < 0 else self.bumped[k]

    def measurement(self, t_s: float) -> tuple[bool, float, float]:
        """(in a dropout, image offset px x, y) at the run's time t_s: events.measurement_at."""
        return measurement_at(self.ev, self.nev, t_s) if self.nev else (False, 0.0, 0.0)

    def read(self) -> np.ndarray:
        self._w = self.robot.position()
        return self.renderer.render(self._w)[0]

    def true_px(self) -> tuple[float, float]:
        """The exact projection of the hand in the last frame (what the detection should find)."""
        p = self.renderer.cam.project(self._w)
        return float(p[0]), float(p[1])

    def close(self) -> None:
        pass


class MujocoRigCamera:
    """MuJoCo's rendering of the UR5 at a robot's joint angles (handeye_core.mujoco_plant's
    MujocoCamera: the preset's camera, the arm, the marker, the floor, the lights), so the arm
    can hide the marker. The robot must have joint angles (``joints()``): the MuJoCo arm, or the
    simulated hand with robot.kinematics = "arm"."""

    def __init__(self, preset: Preset, robot: Robot):
        mp = _mujoco_plant()
        problem = mp.renderer_problem()
        if problem is not None:
            raise RuntimeError(f"--camera mujoco: {problem}")
        q = getattr(robot, "joints", lambda: None)()
        if q is None:
            raise RuntimeError(NO_JOINTS)
        self.robot = robot
        self.arm = mp.MujocoArm(preset, q)
        self.camera = mp.MujocoCamera(self.arm, preset)
        self.cam = Camera.from_params(preset.camera)
        self._w = robot.position()

    def read(self) -> np.ndarray:
        q = self.robot.joints()
        if q is None:
            raise RuntimeError(f"--camera mujoco: {NO_JOINTS}")
        self.arm.set_q(q)
        self._w = self.robot.position()
        return self.camera.render()

    def true_px(self) -> tuple[float, float]:
        """The exact projection of the hand in the last frame."""
        p = self.cam.project(self._w)
        return float(p[0]), float(p[1])

    def close(self) -> None:
        self.camera.close()


NO_JOINTS = ("--camera mujoco renders the UR5 at the robot's joint angles: use --robot mujoco, "
             "or --robot sim with robot.kinematics = \"arm\"")


def frame_problem(width: int, height: int, preset: Preset) -> str | None:
    """Why a camera frame of ``width`` x ``height`` px is refused (camera.max_image_mpx), counted
    before it is decoded; None when it may be."""
    limit = preset.camera.max_image_mpx
    if width * height > limit * 1e6:
        return (f"its frames are {width} x {height} px = {width * height / 1e6:,.1f} Mpx, more "
                f"than camera.max_image_mpx = {limit:g} allows (raise it for a larger sensor)")
    return None


#: OpenCV's own deadlines for opening a source and reading a frame, ms (FFmpeg honours them).
OPEN_TIMEOUT_MS = 4000
READ_TIMEOUT_MS = 4000
#: The open's own deadline, whatever the backend, s (within the 5 s promised for every device).
OPEN_DEADLINE_S = 4.5


class VideoCamera:
    """A device index, a video file or an image-sequence pattern through cv2.VideoCapture, opened
    within OPEN_TIMEOUT_MS; OpenCV's own prints are logged, not shown (a refusal is one line)."""

    def __init__(self, source: int | str, preset: Preset):
        import cv2

        from app.rig.ur import BoundedCalls, captured_output

        def opened() -> tuple[Any, bool]:
            cap = cv2.VideoCapture(source, cv2.CAP_ANY,
                                   [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, OPEN_TIMEOUT_MS,
                                    cv2.CAP_PROP_READ_TIMEOUT_MSEC, READ_TIMEOUT_MS])
            return cap, cap.isOpened()

        # Only FFmpeg honours OpenCV's open timeout (V4L2, GStreamer and others may block), so
        # the open runs on a worker with a deadline of its own; one left hanging is abandoned.
        calls = BoundedCalls("rig-camera-open")
        with captured_output() as said:
            try:
                self.cap, ok = calls(OPEN_DEADLINE_S, opened)
            except TimeoutError:
                ok = None
            finally:
                calls.close()
        for line in said:
            log.debug("OpenCV: %s", line)  # kept out of the refusal's one line
        if ok is None:
            raise RuntimeError(f"--camera {clip(str(source))}: OpenCV did not open it within "
                               f"{OPEN_DEADLINE_S:g} s")
        if not ok:
            raise RuntimeError(f"--camera {clip(str(source))}: OpenCV cannot open it")
        w = int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self.preset = preset
        problem = frame_problem(w, h, preset)
        if problem:
            self.cap.release()
            raise RuntimeError(f"--camera {clip(str(source))}: {problem}")

    def read(self) -> np.ndarray | None:
        ok, frame = self.cap.read()
        if not ok:
            return None
        problem = frame_problem(frame.shape[1], frame.shape[0], self.preset)
        if problem:  # a stream whose frames grew after the open
            raise RuntimeError(f"the camera's frame: {problem}")
        return grey(frame)

    def close(self) -> None:
        self.cap.release()


def header_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of an image file from its header (PNG, JPEG, BMP, PNM, TIFF), read
    without decoding it; None when the header is not one of these or cannot be read."""
    try:
        with open(path, "rb") as f:
            head = f.read(64 * 1024)  # a JPEG's frame header may follow its metadata
    except OSError:
        return None
    if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24:
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if head[:2] == b"BM" and len(head) >= 26:
        return (abs(int.from_bytes(head[18:22], "little", signed=True)),
                abs(int.from_bytes(head[22:26], "little", signed=True)))
    if head[:2] == b"\xff\xd8":
        i = 2
        while i + 9 <= len(head) and head[i] == 0xFF:
            marker, size = head[i + 1], int.from_bytes(head[i + 2:i + 4], "big")
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # a frame header
                return int.from_bytes(head[i + 7:i + 9], "big"), \
                    int.from_bytes(head[i + 5:i + 7], "big")
            i += 2 + size
        return None
    if head[:1] == b"P" and head[1:2] in b"123456":
        fields = re.sub(rb"#[^\n]*", b" ", head[2:200]).split()
        if len(fields) >= 2 and fields[0].isdigit() and fields[1].isdigit():
            return int(fields[0]), int(fields[1])
        return None
    if head[:4] in (b"II*\x00", b"MM\x00*"):
        order = "little" if head[:2] == b"II" else "big"
        at = int.from_bytes(head[4:8], order)
        if at + 2 > len(head):
            return None
        dims: dict[int, int] = {}
        for k in range(int.from_bytes(head[at:at + 2], order)):
            e = at + 2 + 12 * k
            if e + 12 > len(head):
                break
            tag, kind = int.from_bytes(head[e:e + 2], order), int.from_bytes(head[e + 2:e + 4],
                                                                              order)
            if tag in (256, 257):
                width = 2 if kind == 3 else 4
                dims[tag] = int.from_bytes(head[e + 8:e + 8 + width], order)
        return (dims[256], dims[257]) if len(dims) == 2 else None
    return None


class FolderCamera:
    """The images of a folder, in name order, one per frame. Each file's size is read from its
    header, and a frame larger than camera.max_image_mpx (or one whose size cannot be read) is
    refused before it is decoded."""

    def __init__(self, folder: Path, preset: Preset):
        self.files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise RuntimeError(f"--camera {folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
        self.folder, self.preset = folder, preset
        self.i = 0
        self._check(self.files[0])

    def _check(self, path: Path) -> None:
        size = header_size(path)
        problem = ("its size cannot be read from its header" if size is None
                   else frame_problem(size[0], size[1], self.preset))
        if problem:
            raise RuntimeError(f"--camera {self.folder}: {path.name}: {problem}")

    def read(self) -> np.ndarray | None:
        import cv2

        while self.i < len(self.files):
            path = self.files[self.i]
            self._check(path)  # before any pixel of it is decoded
            frame = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            self.i += 1
            if frame is not None:
                return grey(frame)
        return None

    def close(self) -> None:
        pass


def check_specs(camera: str, robot: str, preset: Preset | None = None) -> None:
    """ValueError (one line) for a --camera or --robot that cannot be opened, without opening;
    with the preset, also a MuJoCo camera or robot this machine cannot run (no MuJoCo, no
    renderer) or a MuJoCo camera without joint angles to render."""
    if robot not in ("sim", "mujoco") and not (robot.startswith("ur:") and len(robot) > 3):
        raise ValueError(f"--robot {clip(robot)!r}: expected sim, mujoco or ur:HOST")
    if not (camera in ("sim", "mujoco") or camera.isdigit() or _exists(camera, Path.is_dir)
            or "%" in camera or _exists(camera, Path.is_file)):
        raise ValueError(f"--camera {clip(camera)!r}: expected sim, mujoco, a device index, a video "
                         f"file, an image pattern such as frames/%04d.png, or a folder of images")
    if "mujoco" in (camera, robot):
        try:
            mp = _mujoco_plant()
        except RuntimeError as exc:
            raise ValueError(str(exc)) from None
        if camera == "mujoco":
            problem = mp.renderer_problem()
            if problem is not None:
                raise ValueError(f"--camera mujoco: {problem}")
            if preset is not None and robot != "mujoco" and not (
                    robot == "sim" and preset.robot.kinematics in ("arm", "mujoco")):
                raise ValueError(NO_JOINTS)


def _exists(spec: str, test: Callable[[Path], bool]) -> bool:
    """``test(Path(spec))``, False for a name the system refuses (too long, NUL)."""
    try:
        return test(Path(spec))
    except (OSError, ValueError):
        return False


def open_robot(spec: str, preset: Preset) -> Robot:
    """``sim``, ``mujoco`` or ``ur:HOST``."""
    if spec == "sim":
        return SimRobot(preset)
    if spec == "mujoco":
        return MujocoRobot(preset)
    if spec.startswith("ur:") and len(spec) > 3:
        return URRobot(spec[3:], preset)
    raise ValueError(f"--robot {clip(spec)!r}: expected sim, mujoco or ur:HOST")


def open_camera(spec: str, preset: Preset, robot: Robot) -> CameraSource:
    """``sim``, ``mujoco``, a device index, a video file, an image pattern (with %) or a folder
    of images."""
    if spec == "sim":
        return SimCamera(preset, robot)
    if spec == "mujoco":
        return MujocoRigCamera(preset, robot)
    if spec.isdigit():
        return VideoCamera(int(spec), preset)
    if _exists(spec, Path.is_dir):
        return FolderCamera(Path(spec), preset)
    if "%" in spec or _exists(spec, Path.is_file):
        return VideoCamera(spec, preset)
    raise ValueError(f"--camera {clip(spec)!r}: expected sim, mujoco, a device index, a video file, "
                     f"an image pattern such as frames/%04d.png, or a folder of images")
