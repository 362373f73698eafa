"""Session playback and pacing state of the simulation thread (neither locks: the thread owns them).

:class:`Playback` is the queue of an uploaded session's changes still to apply, each at the step
it was recorded at. :class:`Pace` is the real-time bookkeeping: simulated time owed, whether the
last tick lagged, and recent (wall, simulated) marks from which the actual speed is measured.
Both are written by the simulation thread under the runner's state lock and read by
:meth:`~app.runtime.runner.Runner.view` under the same lock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

from handeye_core.session import Change, Session

_RATE_WINDOW_S = 2.0  # the actual speed is measured over about this much wall time
_RATE_MIN_S = 0.2  # and shown once the marks span at least this long


class Playback:
    """The changes of a session being played back that are not applied yet, oldest first."""

    def __init__(self) -> None:
        self._due: deque[Change] = deque()
        self.number = 0  # how many sessions were loaded for playback (names the latest one)

    def load(self, session: Session | None) -> None:
        """Schedule ``session``'s changes (None: nothing), replacing what was left."""
        self._due.clear()
        if session is not None:
            self.number += 1
            self._due.extend(session.changes)
            # End where the recording ended, so the user sees the state it was downloaded in.
            self._due.append(Change(session.steps, 0, 0, 0.0, "pause",
                                    note="end of the played-back session"))

    @property
    def active(self) -> bool:
        """Changes are still due."""
        return bool(self._due)

    def due(self, steps: int) -> bool:
        """A change is due before step ``steps``."""
        return bool(self._due) and self._due[0].step <= steps

    def pop_due(self, steps: int) -> Iterator[Change]:
        """The changes due before step ``steps``, removed one by one as they are taken."""
        while self.due(steps):
            yield self._due.popleft()

    def frames_to_next(self, steps: int, n: int) -> int:
        """How many of ``n`` frames may be stepped before the next change is due (at least 1)."""
        if not self._due:
            return n
        return min(n, max(self._due[0].step - steps, 1))


class Pace:
    """Simulated time owed to the clock, lag, and the marks the actual speed is measured from."""

    def __init__(self) -> None:
        self.owed_s = 0.0
        self.lagging = False
        self._marks: deque[tuple[float, float]] = deque()  # (wall, simulated t)

    def clear(self) -> None:
        self.owed_s = 0.0
        self._marks.clear()

    def mark(self, wall: float, sim_t: float, playing: bool) -> None:
        if not playing:
            self._marks.clear()
            return
        self._marks.append((wall, sim_t))
        while len(self._marks) > 2 and wall - self._marks[0][0] > _RATE_WINDOW_S:
            self._marks.popleft()

    def actual_speed(self) -> float | None:
        """Measured simulated seconds per wall second (None until measured)."""
        m = self._marks
        if len(m) >= 2 and m[-1][0] - m[0][0] > _RATE_MIN_S:
            return (m[-1][1] - m[0][1]) / (m[-1][0] - m[0][0])
        return None
