"""The rig's ``--camera`` and ``--robot`` words, checked (:func:`check_specs`, before anything
opens) and opened (:func:`open_camera`, :func:`open_robot`).

Cameras (cameras.py): ``sim``, ``mujoco``, a device index, a video file, an image-sequence
pattern (``frames/%04d.png``) or a folder of images. Robots: ``sim`` and ``mujoco``
(robots.py), ``ur:HOST`` (ur.py: ur-rtde's speed interface, its watchdog, connect deadline and
bounded calls).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from handeye_core.errors import clip
from handeye_core.params import Preset

from app.rig.cameras import (NO_JOINTS, CameraSource, FolderCamera, MujocoRigCamera, SimCamera,
                             VideoCamera)
from app.rig.robots import MujocoRobot, Robot, SimRobot, _mujoco_plant
from app.rig.ur import URRobot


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
