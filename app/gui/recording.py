"""3D recordings of a run: viser's scene serializer writes a ``.viser`` file and a static viewer.

The scene is the dashboard's own :class:`~app.gui.widgets.scene.SceneView` (arm, hand, target,
camera frustum with the image-plane view), built on a private, local-only viser server that no
browser ever connects to, and recorded with ``server.get_scene_serializer()``: every scene message
from then on is kept with its time; ``insert_sleep`` advances the recording clock by one frame.

Sizes, so that 60 s stay well under 20 MB: frames at 25 Hz of simulated time; the trails grow as
small pieces (one new node per 0.4 s) instead of being resent whole every frame; the frustum image
is redrawn at 5 Hz (the serializer stores a repeated image once).

Viewing offline (docs/reports-and-sessions.md, "Shareable 3D recordings"): ``FILE.html`` next to ``FILE.viser`` is viser's static
client (``viser/client/build/index.html`` of the pinned viser) with the recording embedded, as
viser's own ``StateSerializer.as_html`` builds it: it opens from disk in any browser, no server.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import viser

from handeye_core import session as ses
from handeye_core.files import atomic_write_text, atomic_writer
from handeye_core.params import Preset
from handeye_core.status import RunStatus
from handeye_core.trace import INDEX

from app.gui.widgets.image_view import ImageView
from app.gui.widgets.scene import HAND_COLOR, TARGET_COLOR, SceneView
from app.gui.widgets.scene_geometry import MM, segments
from app.server.viser_api import viewer_html
from app.runtime.editor import PresetEditor
from app.runtime.runner import Runner, RunView

FPS = 25.0  # recorded frames per second of simulated time
IMAGE_HZ = 5.0  # frustum image redraws per second
TRAIL_PIECE_S = 0.4  # simulated seconds per trail piece
MAX_FRAMES = 15_000  # 10 minutes at 25 Hz; a longer session is recorded at a lower rate
_W = [INDEX["w_x"], INDEX["w_y"], INDEX["w_z"]]
_P = [INDEX["p_x"], INDEX["p_y"]]
_REF = [INDEX["p_ref_x"], INDEX["p_ref_y"]]


def _frames(t: np.ndarray, run: np.ndarray, fps: float) -> np.ndarray:
    """Row indices to draw: the first row at or after each multiple of 1/fps, per run."""
    picks: list[np.ndarray] = []
    for r in np.unique(run):
        idx = np.flatnonzero(run == r)
        tr = t[idx]
        ticks = np.arange(0.0, tr[-1] + 1e-9, 1.0 / fps)
        at = np.unique(np.searchsorted(tr, ticks - 1e-9).clip(0, len(idx) - 1))
        picks.append(idx[at])
    return np.concatenate(picks) if picks else np.zeros(0, int)


def record_rows(rows: np.ndarray, run: np.ndarray, presets: list[tuple[int, Preset]],
                path: Path) -> int:
    """Record the scene of ``rows`` into ``path``; ``run[i]`` is the run of row i (a restart
    clears the trails) and ``presets`` lists (first row, preset in force) in order.

    Writes ``path`` (.viser) and ``path.with_suffix('.html')`` (the offline viewer); returns the
    size of the .viser file in bytes.
    """
    fps = FPS
    picks = _frames(rows[:, INDEX["t"]], run, fps)
    while len(picks) > MAX_FRAMES:
        fps /= 2.0
        picks = _frames(rows[:, INDEX["t"]], run, fps)
    first = presets[0][1]
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner whatever verbose says
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        data = _record(server, rows, run, presets, picks, first, fps)
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
    with atomic_writer(path, binary=True) as handle:  # the old file or the whole new one
        handle.write(data)
    atomic_write_text(path.with_suffix(".html"), viewer_html(data))
    return len(data)


def _record(server: viser.ViserServer, rows: np.ndarray, run: np.ndarray,
            presets: list[tuple[int, Preset]], picks: np.ndarray, first: Preset,
            fps: float) -> bytes:
    editor = PresetEditor(Runner(first), first, "recording")
    view_img = ImageView(first.camera.image_size_px)
    scene = SceneView(server, editor, view_img.render(None, None))
    scene.hand_trail.visible = scene.target_trail.visible = False  # drawn as pieces below
    serializer = server.get_scene_serializer()
    _frame_view(server, scene, first)
    image_every = max(1, int(round(fps / IMAGE_HZ)))
    piece_every = max(1, int(round(fps * TRAIL_PIECE_S)))
    pieces: list[viser.SceneNodeHandle] = []
    current_run, start_of_run, image = -1, 0, None
    starts = np.array([step for step, _ in presets])
    shown: Preset | None = None
    hand_pts: list[np.ndarray] = []
    target_pts: list[np.ndarray] = []
    for n, i in enumerate(picks):
        r = int(run[i])
        preset = presets[int(np.searchsorted(starts, i, side="right")) - 1][1]
        if preset is not shown:  # a live change: move the camera, resize the view
            if view_img.image_size_px != tuple(preset.camera.image_size_px):
                view_img = ImageView(preset.camera.image_size_px)
            scene._on_preset(preset)
            shown = preset
        if r != current_run:  # a restart: the trails start again
            for node in pieces:
                node.remove()
            pieces.clear()
            hand_pts, target_pts = [], []
            current_run, start_of_run = r, n
        row = rows[i]
        prev = max(int(i) - 1, 0)
        window = rows[prev: int(i) + 1] if run[prev] == r else rows[i:i + 1]
        if image is None or (n - start_of_run) % image_every == 0:
            lo = int(np.searchsorted(run, r))
            trail = rows[lo: int(i) + 1: max(1, (int(i) + 1 - lo) // 400)]
            image = view_img.render(tuple(row[_REF]), tuple(row[_P]), trail[:, _REF],
                                    trail[:, _P])
        with server.atomic():  # one wake-up of viser's event loop per frame
            view = RunView(t=float(row[INDEX["t"]]), frame=int(i), status=RunStatus.RUNNING.word,
                           reason="", playing=True, speed=1.0, actual_speed=None, lagging=False,
                           preset=preset, rows=window, metrics=None,  # type: ignore[arg-type]
                           q=None, error="", generation=r)
            scene.update(view, image)
            cam = scene.camera_of(preset)
            hand = row[_W]
            hand_pts.append(hand * MM)
            target_pts.append(
                cam.back_project_to_plane(row[_REF][None, :], hand, cam.R[2])[0] * MM)
            if (n - start_of_run) % piece_every == 0 and len(hand_pts) >= 2:
                k = len(pieces)
                pieces.append(server.scene.add_line_segments(
                    f"/recording/hand_trail/{r}_{k}", segments(np.array(hand_pts)),
                    colors=HAND_COLOR, thickness=2.0, thickness_units="screen"))
                pieces.append(server.scene.add_line_segments(
                    f"/recording/target_trail/{r}_{k}", segments(np.array(target_pts)),
                    colors=TARGET_COLOR, thickness=2.0, thickness_units="screen"))
                hand_pts, target_pts = hand_pts[-1:], target_pts[-1:]
        serializer.insert_sleep(1.0 / fps)
    return serializer.serialize()


def _frame_view(server: viser.ViserServer, scene: SceneView, preset: Preset) -> None:
    """Start the viewer looking at hand and camera from the front-left, as the dashboard does."""
    cam = scene.camera_of(preset)
    hand = cam.back_project(preset.robot.start_px, preset.robot.start_depth_mm) * MM
    centre = cam.centre_mm * MM
    mid = (hand + centre) / 2.0
    span = max(float(np.linalg.norm(hand - centre)), 0.8)
    initial = server.initial_camera
    initial.up = (0.0, 0.0, 1.0)
    initial.look_at = mid
    initial.position = mid + np.array([0.45, -1.0, 0.65]) * span * 0.85


def record_replay(session: ses.Session, result: ses.ReplayResult, path: Path) -> int:
    """Record a replayed session (every run of it, every change in place) into ``path``."""
    return record_rows(result.rows, result.run, presets_by_step(session), path)


def presets_by_step(session: ses.Session) -> list[tuple[int, Preset]]:
    """(first step, preset in force) of a session, following its changes."""

    class _Null:  # apply_change's simulation: the scene only needs the presets
        def set_params(self, p: Preset) -> None: ...
        def reset(self, p: Preset | None = None) -> None: ...

    out = [(0, session.start)]
    preset = session.start
    for change in session.changes:
        new = ses.apply_change(_Null(), preset, change)  # type: ignore[arg-type]
        if new is not preset:
            out.append((change.step, new))
        preset = new
    return out


def decode(recording: bytes) -> dict:
    """Decode a .viser file the way viser's client does (zstd, then msgpack); for checks."""
    import msgspec
    import zstandard

    inner = zstandard.ZstdDecompressor().decompress(recording[8:], max_output_size=1 << 31)
    size = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8:8 + size])
