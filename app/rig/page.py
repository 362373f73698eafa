"""The rig's dashboard page: camera image with the detection, safety controls, gains, recording.

The camera frame is drawn by the dashboard's image-plane view (app/gui/widgets/image_view.py:
the frame, the detection's green cross, the true projection when the camera is simulated, the
target, both trails and lost frames in red). The gains are the dashboard's own Gains panel
(app/gui/panels/gains.py) over a PresetEditor whose edits go to the rig loop. Arm / Disarm, the
measured period and jitter, and every stop with its reason are shown; Record writes the rig's
rows (trace columns with lost) to a CSV file and, beside it, the session: the preset at the
start, every live change (time, key, old and new value) and every stop.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import viser

from handeye_core.params import Preset
from handeye_core.files import atomic_write_text
from handeye_core.presets import to_dict
from handeye_core.trace import INDEX, IMAGE_COLUMNS, TraceWriter

from app.gui.panels.gains import GainsPanel
from app.gui.panels.live import _scales, _series
from app.gui.widgets.image_view import ImageView
from app.gui.widgets.notify import notify
from app.rig.loop import RigLoop
from app.runtime.editor import PresetEditor

_P = [INDEX["p_x"], INDEX["p_y"]]
_PM = [INDEX["pm_x"], INDEX["pm_y"]]
_REF = [INDEX["p_ref_x"], INDEX["p_ref_y"]]
TRAIL_S = 10.0  # seconds of trail drawn


class _ToLoop:
    """What PresetEditor publishes to: the rig loop (a gain change applies at the next frame)."""

    def __init__(self, loop: RigLoop):
        self.loop = loop

    def publish(self, preset: Preset, reset: bool = False, note: str = "") -> None:
        self.loop.set_preset(preset)


class RigPage:
    """The page of one rig, shared by every tab."""

    def __init__(self, server: viser.ViserServer, loop: RigLoop, preset: Preset, name: str,
                 record_dir: Path):
        self.server, self.loop, self.record_dir = server, loop, record_dir
        self.view = ImageView(preset.camera.image_size_px, 560, 2)
        self.editor = PresetEditor(_ToLoop(loop), preset, name)  # type: ignore[arg-type]
        gui = server.gui
        gui.configure_theme(control_width="large")
        gui.add_markdown(f"**Rig — {name}**")
        self.image = gui.add_image(self.view.render(None, None), label="camera")
        self.status = gui.add_markdown("")
        self.arm_button = gui.add_button("Arm", color="red",
                                         hint="allow the arm to move (it starts disarmed)")
        self.disarm_button = gui.add_button("Disarm (zero speed)")
        self.record_button = gui.add_button("Record", hint=f"write the rows to {record_dir}")
        self.stops_md = gui.add_markdown("")
        empty = (np.array([0.0, TRAIL_S]),) + (np.zeros(2),) * 3
        self.error_plot = gui.add_uplot(empty, _series("px", None, False, ()), scales=_scales(()),
                                        aspect=2.5, title="Measured image error pm − p*")
        self.u_plot = gui.add_uplot(empty, _series("mm/s", None, False, ()), scales=_scales(()),
                                    aspect=2.5, title="Command u (after the safety clip)")
        with gui.add_folder("Gains", expand_by_default=False):
            self.gains = GainsPanel(gui, self.editor)
        self.arm_button.on_click(self._on_arm)
        self.disarm_button.on_click(lambda e: loop.disarm())
        self.record_button.on_click(self._on_record)
        self._writer: TraceWriter | None = None
        self._written_t = -math.inf
        server.on_client_disconnect(self._on_disconnect)

    def _on_arm(self, event: viser.GuiEvent) -> None:
        why = self.loop.arm()
        if why:
            notify(event.client, "Not armed", why, ok=False)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        if not self.server.get_clients() and self.loop.armed:
            self.loop.stop("the last browser tab closed")

    def _on_record(self, event: viser.GuiEvent) -> None:
        if self._writer is None:
            self.record_dir.mkdir(parents=True, exist_ok=True)
            path = self.record_dir / time.strftime("rig-%Y%m%d-%H%M%S.csv")
            self._writer = TraceWriter(path, IMAGE_COLUMNS)
            self._start = (self.loop.preset, len(self.loop.changes))
            self.record_button.label = "Stop recording"
            notify(event.client, "Recording", str(path))
        else:
            self.stop_recording()
            self.record_button.label = "Record"

    def stop_recording(self) -> None:
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()
            preset, first = self._start
            session = {"preset": to_dict(preset), "changes": self.loop.changes[first:],
                       "stops": [{"wall": s.wall, "t_s": s.t_s, "reason": s.reason}
                                 for s in self.loop.stops.all()]}
            atomic_write_text(writer.path.with_suffix(".session.json"),
                              json.dumps(session, indent=1, default=str))

    def status_text(self) -> str:
        loop = self.loop
        period, jitter = loop.timing()
        timing = ("period -" if period is None else
                  f"period {1000 * period:.1f} ms (frame {1000 * loop.preset.frame_dt_s:.0f} ms), "
                  f"jitter {1000 * jitter:.1f} ms")
        state = "**ARMED**" if loop.armed else "disarmed"
        det = loop.detection
        seen = "no frame" if det is None else ("marker found" if det.found else
                                               f"marker lost ({det.why})")
        return f"{state} · {seen} · {timing}"

    def update(self) -> None:
        """Redraw the status, the stop log and the camera image (the page's own thread)."""
        self.status.content = self.status_text()
        stops = self.loop.stops.all()
        self.stops_md.content = ("**Stops** (newest first)\n\n" + "\n".join(
            f"- {s.line()}" for s in reversed(stops[-8:]))) if stops else "No stop yet."
        rows = self.loop.snapshot()
        if self._writer is not None and len(rows):
            new = rows[rows[:, 0] > self._written_t]
            if len(new):
                self._writer.write(new)
                self._written_t = float(new[-1, 0])
        frame = self.loop.frame
        if not len(rows):
            self.image.image = self.view.render(None, None, frame=frame)
            return
        rows = rows[rows[:, 0] >= rows[-1, 0] - TRAIL_S]
        last = rows[-1]
        t, gap = rows[:, 0], np.full(len(rows), -1.0)  # -1: no change marker in view
        self.error_plot.data = (t, rows[:, _PM[0]] - rows[:, _REF[0]],
                                rows[:, _PM[1]] - rows[:, _REF[1]], gap)
        self.u_plot.data = (t, rows[:, INDEX["u_x"]], rows[:, INDEX["u_y"]], gap)
        det = self.loop.detection
        truth = tuple(last[_P]) if np.isfinite(last[_P]).all() else None
        lost = rows[rows[:, INDEX["lost"]] > 0][:, _PM]
        self.image.image = self.view.render(
            tuple(last[_REF]), truth, rows[:, _REF], rows[:, _PM], frame=frame,
            detection_px=(det.x_px, det.y_px) if det is not None and det.found else None,
            lost_px=lost if len(lost) else None)
