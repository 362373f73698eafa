"""The Session folder of the Presets tab: download, upload (play back) and 3D-export a tuning session.

The runner records every change it applies (handeye_core.session). "Download session" saves that
record as TOML; "Upload session" validates a session file and plays it back live (the GUI follows
the played-back parameters); "Export 3D recording" replays the session headless in a background
job and sends a viser recording (.viser) and its offline viewer (.html); "New session" restarts the
run and the record.
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import viser

from handeye_core import session as ses

from app.runtime.editor import PresetEditor
from app.gui.widgets.notify import notify, notify_all, unexpected
from app.server.upload_toast import UploadToasts
from app.server import wire_guard
from app.runtime.jobs import Job
from app.runtime.runner import Runner, RunView

log = logging.getLogger(__name__)
MAX_EXPORT_STEPS = 1_000_000  # rows replayed for one 3D export (about 17 min at 1 ms frames)


class SessionPanel:
    """Buttons and a status line; methods taking ``client`` are what the buttons call."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, runner: Runner,
                 server: viser.ViserServer, show_speed: Callable[[float], None]):
        self.editor, self.runner, self.server = editor, runner, server
        self.show_speed = show_speed  # the speed control, following a playback like the gains
        self.status = gui.add_markdown("")
        self.download_button = gui.add_button(
            "Download session", hint="the start preset and every live change, at the frame it "
            "applied (TOML); replay: handeye-dashboard replay FILE")
        self.upload_button = gui.add_upload_button(
            "Upload session", mime_type=".toml", hint="a session file: restarts and plays it back")
        self.export_button = gui.add_button(
            "Export 3D recording", hint="replays the session and sends a viser recording and "
            "its offline viewer (.html opens from disk)")
        self.new_button = gui.add_button("New session", hint="restart the run and the record")
        self.download_button.on_click(lambda e: self.download(e.client))
        self.export_button.on_click(lambda e: self.export(e.client))
        self.new_button.on_click(lambda e: self.new_session(e.client))

        self._upload_toasts = UploadToasts(gui, self.upload_button)
        wire_guard.bound_upload(  # counted as it arrives: refused at the first byte too many
            self.upload_button, ses.MAX_SESSION_BYTES, "a session file",
            lambda client, name, why: notify(client, f"Upload refused: {name[:80]}", why,
                                             ok=False))

        @self.upload_button.on_upload
        def _(event: viser.GuiEvent) -> None:
            f = event.target.value
            self._upload_toasts.remove(event)  # the tab sees only our verdict
            self.upload(f.name, f.content, event.client)

        self.job = Job("export", self._export_done, self._export_failed)
        self._export_client: Any = None
        self._export_stem = "handeye"
        self._shown = ""
        self._followed = 0  # the played-back session whose end the controls have shown

    # -- actions ----------------------------------------------------------------------------------
    def _stem(self, session_name: str) -> str:
        name = session_name or self.editor.loaded_name or "handeye"
        return "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in name) or "handeye"

    def download(self, client: Any) -> bytes:
        """Send the session recorded so far as TOML; returns its bytes."""
        session = self.runner.session_snapshot()
        text = ses.dumps(session).encode()
        if client is not None:
            client.send_file_download(f"{self._stem(session.name)}-session.toml", text,
                                      save_immediately=True)
        return text

    def upload(self, filename: str, content: bytes, client: Any) -> bool:
        """Validate a session file and play it back live; refused files change nothing."""
        source = Path(filename).name or "upload"
        try:  # the one bounded parse: size, UTF-8 and nesting before the TOML
            session = ses.loads(content, source)
        except ses.SessionError as exc:
            notify(client, f"Session refused: {source}", "\n".join(exc.problems), ok=False)
            return False
        except Exception as exc:  # noqa: BLE001  # a refusal the checks missed: said, not lost
            log.exception("session upload of %s failed", source)
            notify(client, f"Session refused: {source}", unexpected(exc), ok=False)
            return False
        self.runner.play_session(session)
        self.editor.show(session.start, f"{session.name or Path(source).stem} (session)")
        self.runner.play()
        notify(client, "Session playing back",
                f"{source}: {len(session.changes)} changes over {session.steps} steps; the run "
                "pauses where the recording ended.")
        return True

    def new_session(self, client: Any) -> None:
        self.runner.new_session(self.editor.loaded_name)
        notify(client, "New session", "The run restarted; the record starts again from here.")

    def export(self, client: Any) -> bool:
        """Start the 3D export of the session so far (a background job); False if one runs."""
        session = self.runner.session_snapshot()
        if session.steps == 0:
            notify(client, "Nothing to export", "The run has not stepped yet: press Play.", False)
            return False
        if session.steps > MAX_EXPORT_STEPS:
            notify(client, "Session too long to export", f"{session.steps} steps; the dashboard "
                    f"exports up to {MAX_EXPORT_STEPS}. Download the session and run "
                    "handeye-dashboard replay SESSION --viser FILE.viser --max-steps "
                    f"{session.steps}.", ok=False)
            return False
        self._export_client, self._export_stem = client, self._stem(session.name)
        started = self.job.start(lambda job: self._export_work(session),
                                 on_start=lambda: notify(client, "Exporting the 3D recording",
                                                          "replaying the session headless..."))
        if not started:
            notify(client, "Export already running", "Wait for it to finish.", ok=False)
        return started

    def _export_work(self, session: ses.Session) -> tuple[bytes, bytes, int]:
        from app.gui.recording import record_replay  # builds a private viser scene

        result = ses.replay(session, max_steps=MAX_EXPORT_STEPS)
        with tempfile.TemporaryDirectory(prefix="handeye-export-") as tmp:
            path = Path(tmp) / "recording.viser"
            size = record_replay(session, result, path)
            return path.read_bytes(), path.with_suffix(".html").read_bytes(), size

    def _export_done(self, result: tuple[bytes, bytes, int]) -> None:
        viser_bytes, html_bytes, size = result
        stem = self._export_stem
        self.last_export = result
        client = self._export_client
        if client is None:
            return
        client.send_file_download(f"{stem}-3d.html", html_bytes, save_immediately=True)
        client.send_file_download(f"{stem}-3d.viser", viser_bytes, save_immediately=True)
        notify(client, "3D recording exported", f"{stem}-3d.html opens from disk in a browser "
                f"(viser {viser.__version__} viewer, recording embedded); {stem}-3d.viser is the "
                f"recording itself ({size / 1e6:.1f} MB).")

    def _export_failed(self, error: str) -> None:
        if self._export_client is not None:
            notify(self._export_client, "3D export failed", error, ok=False)
        else:
            notify_all(self.server, "3D export failed", error, ok=False)

    # -- display (render thread) ------------------------------------------------------------------
    def update(self, view: RunView) -> None:
        """Status line; while a session plays back, the controls follow its parameters and speed,
        and once it has ended they show where it ended (even if no frame was drawn in its last
        changes)."""
        rec = view.session
        if rec is None:
            return
        following = rec.playing_back or rec.playback != self._followed
        if following and view.preset != self.editor.preset:
            self.editor.show(view.preset)
        if following:
            self.show_speed(view.speed)
        if not rec.playing_back:
            self._followed = rec.playback
        n, cap = rec.changes, rec.max_changes
        text = (f"Session: **{n}** change(s), {rec.steps} steps recorded"
                + (" · playing back" if rec.playing_back else ""))
        if rec.truncated:
            text += f" · **full** ({cap} changes): the record ended; press New session"
        elif n > cap * 0.9:
            text += f" · {cap - n} changes left before the record ends"
        if text != self._shown:
            self.status.content = text
            self._shown = text
