"""The shown span of the full-run charts, shared by the pan callbacks and the render thread.

viser runs the Span, From and Pan callbacks in its worker pool, several at once, while the render
thread draws: every read and write of the range goes through one lock here, and a pan computes
its new start from the range and stores it in one step, so two quick clicks move the span twice
(neither is lost) and the render thread never sees a span from one click and a start from another.
"""

from __future__ import annotations

import threading

PAN_BUTTONS = ("⏮", "◀", "▶", "⏭")  # to the start, half a span back / on, to the end
_STEP_S = 0.1  # the From slider's step, s


class PanRange:
    """(span or None for the whole run, start) of the full-run charts, and whether to redraw."""

    def __init__(self) -> None:
        # Reentrant: a pan writes the From slider while holding it, and that slider's own
        # callback (run at once in the same thread by viser) takes it again.
        self.lock = threading.RLock()
        self._span: float | None = None
        self._start = 0.0
        self._t_end = 0.0  # the end of the run drawn last, s
        self._dirty = False

    def set_span(self, span: float | None) -> None:
        with self.lock:
            self._span, self._dirty = span, True

    def set_start(self, start: float) -> None:
        with self.lock:
            self._start, self._dirty = float(start), True

    def drawn_to(self, t_end: float) -> None:
        """(render thread) The charts now show a run that reached ``t_end``."""
        with self.lock:
            self._t_end = t_end

    @property
    def dirty(self) -> bool:
        """A change waits to be drawn."""
        with self.lock:
            return self._dirty

    def take_dirty(self) -> bool:
        """(render thread) Whether a change waits to be drawn; it is drawn from now on."""
        with self.lock:
            dirty, self._dirty = self._dirty, False
            return dirty

    def shown(self, t_end: float | None = None) -> tuple[float, float] | None:
        """The shown (lo, hi) for a run that reached ``t_end`` (default: the one drawn last);
        None: the whole run. A start within one slider step of the end (or past it) shows the
        last span up to t_end."""
        with self.lock:
            span, start = self._span, self._start
            t_end = self._t_end if t_end is None else t_end
        if span is None:
            return None
        last = max(t_end - span, 0.0)
        start = max(start, 0.0)
        if start > last - _STEP_S:
            start = last
        return start, start + span

    def pan(self, button: str, end_start: float) -> float | None:
        """Store and return the start after pressing ``button`` (None: nothing shown
        by span); ``end_start`` is the From slider's end (the span follows the run's end)."""
        with self.lock:
            shown = self.shown()
            if shown is None:
                return None
            span = shown[1] - shown[0]
            if button == "⏭":
                start = end_start
            elif button == "⏮":
                start = 0.0
            else:
                start = shown[0] + (span / 2 if button == "▶" else -span / 2)
                start = round(min(max(start, 0.0), max(self._t_end - span, 0.0)), 1)
            self.set_start(start)
            return start
