"""The status of a run: one vocabulary for the kernel, the frame loops, the members, the metrics
and the dashboard.

Lowest layer (imports nothing of handeye_core, and never numba). The compiled loops hold a
status as an int in their state arrays (kernel.S_STATUS), so the kernel keeps int constants
derived from this enum (``RUNNING = int(RunStatus.RUNNING)``: numba compiles plain ints); the
records (Metrics.status, the CSV and JSON files, the dashboard) carry its :attr:`word`.
"""

from __future__ import annotations

from enum import IntEnum


class RunStatus(IntEnum):
    """Where a run is: still running, or why it stopped."""

    RUNNING = 0  # not stopped yet (a job cut short keeps the metrics of what it ran)
    FINISHED = 1  # ran to scenario.duration_s
    REACHED = 2  # a step task reached its last target (scenario.steps.reach_px)
    DIVERGED = 3  # a value left its bound, or the hand left the front of the camera
    LOST = 4  # image mode: the marker was not detected for more than camera.max_lost_frames

    @property
    def word(self) -> str:
        """The status as records and people read it: "running", "finished", ..."""
        return self.name.lower()

    @classmethod
    def of(cls, word: str) -> RunStatus:
        """The status a record's word names (ValueError for a word that names none)."""
        try:
            return cls[word.upper()]
        except KeyError:
            raise ValueError(f"not a run status: {word!r} (one of "
                             f"{', '.join(s.word for s in cls)})") from None


#: Every status's word, in code order (``WORDS[int(code)]`` reads a state array's code).
WORDS: tuple[str, ...] = tuple(s.word for s in RunStatus)
#: The statuses that end a run before its length at a time of their own (an event time).
STOPPED_EARLY: tuple[str, ...] = (RunStatus.REACHED.word, RunStatus.DIVERGED.word,
                                  RunStatus.LOST.word)
#: The statuses of a run that went the whole way (or to its task's end) without failing.
COMPLETED: tuple[str, ...] = (RunStatus.FINISHED.word, RunStatus.REACHED.word)
