"""The rig's camera sources, behind one small interface (:class:`CameraSource`: ``read() ->``
an 8-bit grey frame, or None at the end): ``sim`` renders what the preset's camera sees of the
robot's hand (handeye_core.imaging, image mode's renderer, with the preset's camera and
measurement disturbances); ``mujoco`` is MuJoCo's rendering of the UR5 at the robot's joint
angles (handeye_core.mujoco_plant.MujocoCamera); a device index, a video file or an
image-sequence pattern (``frames/%04d.png``) open through ``cv2.VideoCapture`` within a deadline;
a folder reads its images in name order. Every frame's size is bounded (camera.max_image_mpx)
before it is decoded."""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from handeye_core.camera import Camera
from handeye_core.errors import clip
from handeye_core.events import (CAMERA_BUMP, EV_KIND, N_EV, N_EVF, camera_at, cameras,
                                 measurement_at, pack)
from handeye_core.imaging import Renderer
from handeye_core.params import Preset

from app.rig.robots import Robot, _mujoco_plant

log = logging.getLogger(__name__)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm")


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

        from app.rig.device_calls import BoundedCalls, captured_output

        def opened() -> tuple[Any, bool]:
            cap = cv2.VideoCapture(source, cv2.CAP_ANY,
                                   [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, OPEN_TIMEOUT_MS,
                                    cv2.CAP_PROP_READ_TIMEOUT_MSEC, READ_TIMEOUT_MS])
            return cap, cap.isOpened()

        # Only FFmpeg honours OpenCV's open timeout (V4L2, GStreamer and others may block), so
        # the open runs on a worker with a deadline of its own; one left hanging is abandoned.
        calls = BoundedCalls("rig-camera-open", "OpenCV")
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
