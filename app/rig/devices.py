"""The rig's camera sources and robots, behind two small interfaces.

Cameras (``read() -> 8-bit grey frame or None at the end``): ``sim`` renders what the preset's
camera sees of the robot's hand (handeye_core.imaging, the renderer of image mode); a device
index, a video file or an image-sequence pattern (``frames/%04d.png``) open through
``cv2.VideoCapture``; a folder reads its images in name order.

Robots (world frame of the preset, mm and mm/s): ``sim`` is the preset's simulated hand
(kernel.hand_step through plant.Plant: its lag, speed limit and kinematics), driven by the held
command; ``ur:HOST`` is a UR arm through ur-rtde (``pip install 'handeye[rig]'``):
``speedL`` with the tool speed in m/s in the robot's base frame (the preset's [arm] base pose
maps world to base), ``speedStop`` to stop, ``getActualTCPPose`` for the hand; its watchdog,
connect deadline and bounded calls are in app/rig/ur.py.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from handeye_core.camera import Camera
from handeye_core.imaging import Renderer
from handeye_core.params import Preset
from handeye_core.plant import Plant

from app.rig.ur import URRobot

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm")


class Robot(Protocol):
    def position(self) -> np.ndarray: ...  # the hand in the world, mm
    def speed(self, v_mm_s: np.ndarray) -> None: ...  # hold this hand velocity (world, mm/s)
    def stop(self) -> None: ...  # zero speed now
    def tick(self, elapsed_s: float) -> None: ...  # time passed since the last tick
    def close(self) -> None: ...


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
    """The preset's simulated hand, holding the last commanded velocity between ticks."""

    def __init__(self, preset: Preset):
        cam = Camera.from_params(preset.camera)
        start = cam.back_project(preset.robot.start_px, preset.robot.start_depth_mm)
        self.dt = preset.sim.dt_s
        self.plant = Plant(preset.robot, preset.arm, self.dt, start)
        self.axes = [("xyz".index(a)) for a in preset.robot.axis_map]
        self.command = np.zeros(3)
        self._owed = 0.0

    def position(self) -> np.ndarray:
        return np.array(self.plant.W)

    def speed(self, v_mm_s: np.ndarray) -> None:
        self.command = np.asarray(v_mm_s, dtype=float).copy()

    def stop(self) -> None:
        self.command = np.zeros(3)

    def tick(self, elapsed_s: float) -> None:
        """Integrate the held command over the elapsed time, in steps of sim.dt_s."""
        self._owed += max(elapsed_s, 0.0)
        n = int(self._owed / self.dt + 1e-9)
        if n:
            self._owed -= n * self.dt
            # the plant drives the two mapped axes: a command off them is never sent (loop.py)
            self.plant.advance(self.command[self.axes[0]], self.command[self.axes[1]], n)

    def close(self) -> None:
        self.stop()


class SimCamera:
    """Image mode's renderer looking at a robot's hand (normally the simulated one)."""

    def __init__(self, preset: Preset, robot: Robot):
        self.renderer = Renderer(Camera.from_params(preset.camera), preset.marker,
                                 preset.noise.seed)
        self.robot = robot

    def read(self) -> np.ndarray:
        return self.renderer.render(self.robot.position())[0]

    def true_px(self) -> tuple[float, float]:
        """The exact projection of the hand (what the detection should find)."""
        p = self.renderer.cam.project(self.robot.position())
        return float(p[0]), float(p[1])

    def close(self) -> None:
        pass


class VideoCamera:
    """A device index, a video file or an image-sequence pattern through cv2.VideoCapture."""

    def __init__(self, source: int | str):
        import cv2

        self.cap = cv2.VideoCapture(source)
        if not self.cap.isOpened():
            raise RuntimeError(f"--camera {source}: OpenCV cannot open it")

    def read(self) -> np.ndarray | None:
        ok, frame = self.cap.read()
        return grey(frame) if ok else None

    def close(self) -> None:
        self.cap.release()


class FolderCamera:
    """The images of a folder, in name order, one per frame."""

    def __init__(self, folder: Path):
        self.files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise RuntimeError(f"--camera {folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
        self.i = 0

    def read(self) -> np.ndarray | None:
        import cv2

        while self.i < len(self.files):
            frame = cv2.imread(str(self.files[self.i]), cv2.IMREAD_UNCHANGED)
            self.i += 1
            if frame is not None:
                return grey(frame)
        return None

    def close(self) -> None:
        pass


def open_robot(spec: str, preset: Preset) -> Robot:
    """``sim`` or ``ur:HOST``."""
    if spec == "sim":
        return SimRobot(preset)
    if spec.startswith("ur:") and len(spec) > 3:
        return URRobot(spec[3:], preset)
    raise ValueError(f"--robot {spec!r}: expected sim or ur:HOST")


def open_camera(spec: str, preset: Preset, robot: Robot) -> CameraSource:
    """``sim``, a device index, a video file, an image pattern (with %) or a folder of images."""
    if spec == "sim":
        return SimCamera(preset, robot)
    if spec.isdigit():
        return VideoCamera(int(spec))
    path = Path(spec)
    if path.is_dir():
        return FolderCamera(path)
    if "%" in spec or path.is_file():
        return VideoCamera(spec)
    raise ValueError(f"--camera {spec!r}: expected sim, a device index, a video file, an image "
                     f"pattern such as frames/%04d.png, or a folder of images")
