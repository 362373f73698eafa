"""What the runner shows, for any thread: a frozen view of its state taken under its lock, and
the "since the last change" sums it folds on the simulation thread
(:class:`~app.runtime.runner.Runner` holds the state)."""

from __future__ import annotations

import numpy as np

from handeye_core.live_metrics import LiveSummary
from handeye_core.metrics import RunningMetrics
from handeye_core.session import Session

from app.runtime.track import recorded_reference
from app.runtime.views import ReferenceView, RunView, SessionInfo


class RunnerReading:
    """The runner's reading side: :meth:`view`, :meth:`session_snapshot` and the "since" sums."""

    def session_snapshot(self) -> Session:
        """The session recorded so far (start preset, applied changes, steps, digest)."""
        with self._state:
            return self.session.session()

    def view(self, window_s: float = 20.0, max_rows: int = 1000) -> RunView:
        """A copy of the current state with the trace rows of the last ``window_s`` (decimated)."""
        with self._state:
            sim = self.live.sim
            frames = int(np.ceil(window_s / max(sim.frame_dt, 1e-12))) + 1
            rows = self.live.window(frames, max_rows)
            compared = self.compared.view(frames, max_rows) if self.compared is not None else None
            playing, speed, error = self._mail.status()  # lock order: _state, then the mailbox
            rec = self.session
            info = SessionInfo(rec.name, len(rec.changes), rec.max_changes, rec.steps,
                               rec.truncated, self._playback.active, self._playback.number)
            frame = sim.camera_frame()
            return RunView(
                t=sim.t, frame=sim.frame, status=sim.status, reason=sim.reason,
                playing=playing, speed=speed, actual_speed=self._pace.actual_speed(),
                lagging=self._pace.lagging, preset=self.preset, rows=rows,
                metrics=sim.summary(), q=sim.q, error=error,
                generation=self.generation, compared=compared, event_t=sim.event_t,
                history=self.live.history.rows(), changes=tuple(self.changes),
                since=self._since(), reference=self._reference_view(rows, frames, max_rows),
                session=info, camera_frame=None if frame is None else frame[0].copy(),
                detection_px=None if frame is None else frame[1])

    def _since_key_now(self) -> tuple | None:
        """(state lock held) Which change the "since" sums start at (None: no change yet)."""
        changes = self.changes
        if not changes:
            return None
        return (self.generation, len(changes), changes[-1].frame, changes[-1].key)

    def _feed_since(self, rows: np.ndarray) -> None:
        """(state lock held) Fold the live rows just stepped into the "since" sums."""
        key = self._since_key_now()
        if key is None:
            self._since_sums, self._since_key = None, None
            return
        if key != self._since_key:  # a new change: the sums start again from it
            self._since_key, self._since_sums = key, RunningMetrics(self.preset.metrics)
        assert self._since_sums is not None
        t0 = self.changes[-1].t_s
        self._since_sums.add(rows[rows[:, 0] >= t0 - 1e-12])

    def _since(self) -> LiveSummary | None:
        """(state lock held) The metrics of every row since the last change (None before one).

        Running sums (handeye_core.metrics.RunningMetrics, the definitions of compute_metrics),
        so the column covers the whole time since the change, however long ago it was.
        """
        key = self._since_key_now()
        if key is None or key != self._since_key or self._since_sums is None:
            return None
        sim = self.live.sim
        return self._since_sums.summary(sim.status, sim.event_t, self.preset.scenario)

    def _reference_view(self, rows: np.ndarray, frames: int, max_rows: int
                        ) -> ReferenceView | None:
        """(state lock held) The pinned reference as it is drawn now."""
        if self.pinned is None:
            return None
        if self.replay is not None:
            return self.replay.view(frames, max_rows)
        return recorded_reference(self.pinned, rows)
