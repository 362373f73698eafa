"""The runner's session record and playback, on the simulation thread under its state lock:
every change applied is recorded at its frame, and a played-back session's changes are applied
before the step they were recorded at (:class:`~app.runtime.runner.Runner` holds the state)."""

from __future__ import annotations

from handeye_core.params import Preset
from handeye_core.session import Session, SessionRecorder, apply_change


class SessionKeeping:
    """The runner's session record (:attr:`session`) and the playback of a session."""

    def _record(self, kind: str, preset: Preset | None = None, value: float | None = None,
                note: str = "") -> None:
        self.session.record(kind, self.live.sim.frame, self.live.sim.t, preset, value, note)

    def _record_pace(self, playing: bool, speed: float) -> None:
        was_playing, was_speed = self._rec_pace
        if speed != was_speed:
            self._record("speed", value=speed)
        if playing != was_playing:
            self._record("play" if playing else "pause")
        self._rec_pace = (playing, speed)

    def _start_session(self, session: Session | None, name: str, speed: float,
                       preset: Preset | None = None) -> None:
        """Begin a new record at a fresh run (of ``preset``, when given: a Load); with
        ``session``, play it back from its start."""
        self._playback.load(session)
        if preset is not None:
            self.preset = preset
            # A pinned run of another preset is no reference for this one (its task, camera
            # and robot differ): Load drops it rather than showing a Δ between two set-ups.
            self.pinned, self.replay = None, None
        if session is not None:
            self.preset = session.start
        self._restart(None)
        self.session = SessionRecorder(self.preset, session.name if session is not None else name)
        self._rec_pace = (False, speed)

    def _apply_scheduled(self) -> None:
        """Apply the played-back session's changes due before the next step."""
        rec = self.session
        for change in self._playback.pop_due(rec.steps):
            if change.kind in ("play", "pause", "speed"):
                if change.kind == "speed" and change.value is not None:
                    self._mail.set_speed(change.value)
                else:
                    self._mail.set_playing(change.kind == "play")
                continue
            sim = self.live.sim
            frame, t = sim.frame, sim.t  # where it applies (a reset zeroes them)
            preset = apply_change(sim, self.preset, change)
            self.preset = preset
            if change.kind == "reset":
                self.session.record("reset", frame, t, preset, note=change.note or "Reset")
                self._restart(None, already_reset=True)
            else:
                if self.compared is not None:
                    self.compared.follow(preset)
                self._record("set", preset=preset)
