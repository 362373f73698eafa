"""The rig's dashboard page: armed state, what the limits do, timing, camera image, scene, charts.

Top of the panel, redrawn at the page's rate: a banner that says ARMED (red) or DISARMED (grey)
at a glance; Arm / Stop / Record; what the limits did to the last command (the law's speed
against the applied one and the speed clip; the workspace face that cut an axis, if any); the
loop's period and jitter (p50 / p99) against the frame period; where the loop is; every stop
with its reason. Then the camera frame in the dashboard's image-plane view
(app/gui/widgets/image_view.py: the detection's green cross, the true projection when the camera
is simulated, the target, both trails, lost frames in red), the measured error and command
charts, and the gains (the dashboard's Gains panel over a PresetEditor whose edits go to the
loop). The 3D view is the dashboard's scene (app/gui/widgets/scene.py: arm, hand, target,
camera with the live image) plus the workspace box, with the face that cuts in thick red.

Record writes the rig's rows from the press on (loop.RIG_COLUMNS: the trace columns with lost,
the law's command and the armed flag) to a CSV file and, beside it, the session: the preset at
the press, every live change since (time, key, old and new value) and every stop.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from handeye_core.files import atomic_write_text
from handeye_core.params import Preset
from handeye_core.presets import to_dict
from handeye_core.trace import INDEX, TraceWriter

from app.gui.panels.gains import GainsPanel
from app.gui.widgets.charts import scales, series
from app.gui.widgets.image_view import ImageView
from app.gui.widgets.notify import notify
from app.gui.widgets.scene import SceneView
from app.gui.widgets.scene_geometry import MM
from app.rig.loop import RIG_COLUMNS, RIG_INDEX, CommandInfo
from app.runtime.editor import PresetEditor

log = logging.getLogger(__name__)

_P = [INDEX["p_x"], INDEX["p_y"]]
_PM = [INDEX["pm_x"], INDEX["pm_y"]]
_REF = [INDEX["p_ref_x"], INDEX["p_ref_y"]]
TRAIL_S = 10.0  # seconds of trail drawn
BOX_COLOR, FACE_COLOR = (120, 120, 120), (230, 30, 30)
ARMED_HTML = ('<div style="background:#d62828;color:white;padding:10px;border-radius:6px;'
              'font-size:20px;font-weight:700;text-align:center">ARMED — the arm may move</div>')
DISARMED_HTML = ('<div style="background:#e9ecef;color:#343a40;padding:10px;border-radius:6px;'
                 'font-size:20px;font-weight:700;text-align:center;border:2px dashed #868e96">'
                 'DISARMED — zero speed</div>')


class _ToLoop:
    """What PresetEditor publishes to: the rig loop (a gain change applies at the next frame)."""

    def __init__(self, loop: Any):
        self.loop = loop

    def publish(self, preset: Preset, reset: bool = False, note: str = "") -> None:
        self.loop.set_preset(preset)


@dataclass
class _SceneRows:
    """What SceneView.update reads of a run view, for the rig's rows."""

    rows: np.ndarray
    preset: Preset
    generation: int = 0
    compared: None = None
    q: None = None


def limits_text(info: CommandInfo, armed: bool) -> str:
    """One or two lines: the law's speed against the applied one, and the faces that cut."""
    if not armed:
        return "Command: zero speed (disarmed)"
    law, applied = info.commanded_speed, info.applied_speed
    line = f"Command: law **{law:.0f} mm/s** → applied **{applied:.0f} mm/s**"
    if info.clipped:
        line += (f" — **clipped** to the {info.speed_limit:.0f} mm/s limit "
                 f"(cut by {law - min(law, info.speed_limit):.0f} mm/s)")
    else:
        line += f" (limit {info.speed_limit:.0f} mm/s)"
    faces = ("no axis cut by the workspace box" if not info.faces else
             "**cut at the workspace face " + ", ".join(f.label() for f in info.faces) + "**")
    return f"{line}  \nWorkspace: {faces}"


def timing_text(timing: dict[str, float] | None, frame_s: float) -> str:
    if timing is None:
        return f"Loop: no period measured yet (frame {1000 * frame_s:.0f} ms)"
    return (f"Loop period p50 **{1000 * timing['period_p50']:.1f}** / p99 "
            f"**{1000 * timing['period_p99']:.1f} ms** (frame {1000 * frame_s:.0f} ms) · "
            f"jitter p50 {1000 * timing['jitter_p50']:.1f} / p99 "
            f"{1000 * timing['jitter_p99']:.1f} ms")


class RigPage:
    """The page of one rig, shared by every tab; ``loop`` is a RigProcess (or a RigLoop)."""

    def __init__(self, server: viser.ViserServer, loop: Any, preset: Preset, name: str,
                 record_dir: Path):
        self.server, self.loop, self.record_dir = server, loop, record_dir
        self.view = ImageView(preset.camera.image_size_px, 560, 2)
        self.editor = PresetEditor(_ToLoop(loop), preset, name)  # type: ignore[arg-type]
        gui = server.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        gui.add_markdown(f"**Rig — {name}**")
        self.banner = gui.add_html(DISARMED_HTML)
        self.arm_button = gui.add_button("Arm", color="red",
                                         hint="allow the arm to move (it starts disarmed)")
        self.stop_button = gui.add_button("Stop (zero speed, disarm)", color="dark")
        self.record_button = gui.add_button("Record", hint=f"write the rows to {record_dir}")
        self.limits_md = gui.add_markdown(limits_text(CommandInfo(), False))
        self.timing_md = gui.add_markdown(timing_text(None, preset.frame_dt_s))
        self.status = gui.add_markdown("")
        self.stops_md = gui.add_markdown("")
        self.image = gui.add_image(self.view.render(None, None), label="camera")
        empty = (np.array([0.0, TRAIL_S]),) + (np.zeros(2),) * 3
        self.error_plot = gui.add_uplot(empty, series("px", None, False, ()), scales=scales(()),
                                        aspect=2.5, title="Measured image error pm − p*")
        self.u_plot = gui.add_uplot(empty, series("mm/s", None, False, ()), scales=scales(()),
                                    aspect=2.5, title="Command u (after the limits)")
        with gui.add_folder("Gains", expand_by_default=False):
            self.gains = GainsPanel(gui, self.editor)
        self.scene = SceneView(server, self.editor, self.view.render(None, None))
        g = self.scene.gizmo  # the rig's camera is where it is: no dragging it from the page
        g.disable_axes = g.disable_rotations = g.disable_sliders = True
        self._box_lo = np.asarray(preset.rig.workspace_min_mm, dtype=float)
        self._box_hi = np.asarray(preset.rig.workspace_max_mm, dtype=float)
        self.box = server.scene.add_line_segments(
            "/workspace", self._box_segments(), colors=BOX_COLOR, thickness=1.5,
            thickness_units="screen")
        self.face = server.scene.add_line_segments(
            "/workspace_face", self._box_segments(), colors=FACE_COLOR, thickness=5.0,
            thickness_units="screen", visible=False)
        self._faces_shown: tuple = ()
        self.arm_button.on_click(self._on_arm)
        self.stop_button.on_click(lambda e: loop.disarm())
        self.record_button.on_click(self._on_record)
        self._writer: TraceWriter | None = None
        self._written_t = -math.inf
        server.on_client_connect(
            lambda client: self.scene.follow_canvas(client, lambda: self.loop.preset))
        server.on_client_disconnect(self._on_disconnect)

    def _box_segments(self, faces: tuple = ()) -> np.ndarray:
        """The 12 edges of the workspace box (metres); with ``faces``, only those faces' edges."""
        lo, hi = self._box_lo, self._box_hi
        corners = np.array([[(lo, hi)[(k >> i) & 1][i] for i in range(3)] for k in range(8)])
        edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
        if faces:
            keep = []
            for a, b in edges:
                for f in faces:
                    i, v = "xyz".index(f.axis), (lo if f.side == "min" else hi)
                    if corners[a][i] == v[i] and corners[b][i] == v[i]:
                        keep.append((a, b))
            edges = keep
        return (corners[np.array(edges)] * MM).astype(np.float32)

    def _on_arm(self, event: viser.GuiEvent) -> None:
        why = self.loop.arm()
        if why:
            notify(event.client, "Not armed", why, ok=False)

    def _on_disconnect(self, client: viser.ClientHandle | None) -> None:
        if not self.server.get_clients() and self.loop.armed:  # the arm first
            self.loop.stop("the last browser tab closed")
        if client is not None:
            self.scene.forget_tab(client.client_id)

    def _on_record(self, event: viser.GuiEvent) -> None:
        if self._writer is None:
            try:
                path = self._start_recording()
            except OSError as exc:  # a folder gone read-only or full since the start: told
                reason = f"{self.record_dir}: cannot write: {exc.strerror or exc}"
                log.warning("Record refused: %s", reason)
                notify(event.client, "Not recording", reason, ok=False)
                return
            self.record_button.label = "Stop recording"
            notify(event.client, "Recording", str(path))
        else:
            try:
                self.stop_recording()
            except OSError as exc:
                self._recording_failed(exc)
            self.record_button.label = "Record"

    def _start_recording(self) -> Path:
        self.record_dir.mkdir(parents=True, exist_ok=True)
        path = self.record_dir / time.strftime("rig-%Y%m%d-%H%M%S.csv")
        rows = self.loop.snapshot()
        self._written_t = float(rows[-1, 0]) if len(rows) else -math.inf  # from the press on
        self._writer = TraceWriter(path, RIG_COLUMNS)
        self._start = (self.loop.preset, len(self.loop.changes), len(self.loop.stops.all()))
        return path

    def _recording_failed(self, exc: OSError) -> None:
        """A write of the recording failed (a full disk): the file is given up, every tab told."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.abort()
        self.record_button.label = "Record"
        reason = f"{exc.filename or self.record_dir}: cannot write: {exc.strerror or exc}"
        log.warning("recording stopped: %s", reason)
        for client in self.server.get_clients().values():
            notify(client, "Recording stopped", reason, ok=False)

    def stop_recording(self) -> None:
        if self._writer is not None:
            self._write_new(self.loop.snapshot())
            writer, self._writer = self._writer, None
            try:
                writer.close()
            except BaseException:
                writer.abort()
                raise
            preset, first, first_stop = self._start
            session = {"preset": to_dict(preset), "changes": self.loop.changes[first:],
                       "stops": [{"wall": s.wall, "t_s": s.t_s, "reason": s.reason}
                                 for s in self.loop.stops.all()[first_stop:]]}
            atomic_write_text(writer.path.with_suffix(".session.json"),
                              json.dumps(session, indent=1, default=str))

    def _write_new(self, rows: np.ndarray) -> None:
        if self._writer is not None and len(rows):
            new = rows[rows[:, 0] > self._written_t]
            if len(new):
                self._writer.write(new)
                self._written_t = float(new[-1, 0])

    def status_text(self) -> str:
        loop = self.loop
        det = loop.detection
        seen = "no frame yet" if det is None else ("marker found" if det.found else
                                                   f"marker lost ({det.why})")
        where = ""
        if hasattr(loop, "phase"):
            phase, for_s = loop.phase()
            where = f" · loop: {phase}" + (f" for {for_s:.1f} s" if for_s > 0.5 else "")
        return f"{'**ARMED**' if loop.armed else 'disarmed'} · {seen}{where}"

    def update(self) -> None:
        """Redraw everything from the loop's latest state (the page's own thread)."""
        loop = self.loop
        armed = loop.armed
        html = ARMED_HTML if armed else DISARMED_HTML
        if self.banner.content != html:
            self.banner.content = html
        self.status.content = self.status_text()
        info: CommandInfo = loop.info
        self.limits_md.content = limits_text(info, armed)
        self.timing_md.content = timing_text(loop.timing(), loop.preset.frame_dt_s)
        stops = loop.stops.all()
        self.stops_md.content = ("**Stops** (newest first)\n\n" + "\n".join(
            f"- {s.line()}" for s in reversed(stops[-8:]))) if stops else "No stop yet."
        faces = tuple(info.faces) if armed else ()
        if faces != self._faces_shown:
            self._faces_shown = faces
            if faces:
                points = self._box_segments(faces)
                self.face.points = points
                self.face.colors = np.broadcast_to(np.array(FACE_COLOR, np.uint8),
                                                   points.shape).copy()
            self.face.visible = bool(faces)
        rows = loop.snapshot()
        try:
            self._write_new(rows)
        except OSError as exc:
            self._recording_failed(exc)
        frame = loop.frame
        if not len(rows):
            self.image.image = self.view.render(None, None, frame=frame)
            return
        rows = rows[rows[:, 0] >= rows[-1, 0] - TRAIL_S]
        last = rows[-1]
        t, gap = rows[:, 0], np.full(len(rows), -1.0)  # -1: no change marker in view
        self.error_plot.data = (t, rows[:, _PM[0]] - rows[:, _REF[0]],
                                rows[:, _PM[1]] - rows[:, _REF[1]], gap)
        self.u_plot.data = (t, rows[:, INDEX["u_x"]], rows[:, INDEX["u_y"]], gap)
        det = loop.detection
        truth = tuple(last[_P]) if np.isfinite(last[_P]).all() else None
        lost = rows[rows[:, INDEX["lost"]] > 0][:, _PM]
        image = self.view.render(
            tuple(last[_REF]), truth, rows[:, _REF], rows[:, _PM], frame=frame,
            detection_px=(det.x_px, det.y_px) if det is not None and det.found else None,
            lost_px=lost if len(lost) else None)
        self.image.image = image
        scene_rows = _SceneRows(rows[:, :RIG_INDEX["lost"] + 1], loop.preset)
        self.scene.update(scene_rows, image)  # type: ignore[arg-type]
