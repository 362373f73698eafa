"""A track: one simulation with its chart window and its whole-run history.

The dashboard runs up to three tracks in lockstep: the live run (:class:`Track`), the comparison
run (:class:`ComparedTrack`: the live preset with another controller) and the pinned run's re-run
(:class:`ReplayTrack`: a pinned run stepped again from t = 0 with its changes at their frames).
Each is advanced and reset the same way, so the runner steps "every track" rather than three
parallel sets of fields.

A track does not lock: it belongs to the simulation thread, which advances it under the runner's
state lock; readers only ever get the frozen views it builds (:mod:`app.runtime.views`) under
that lock.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from handeye_core.params import ControllerParams, Preset
from handeye_core.sim import RUNNING, Simulation

from app.runtime.buffers import DecimatedHistory, RingBuffer
from app.runtime.views import ComparedView, Pinned, ReferenceView


def compared_preset(live: Preset, controller: ControllerParams) -> Preset:
    """The compared run's preset: the live one with only the controller section replaced."""
    # Only the controller changes; the preset's one cross-field rule (frame period vs dt) does
    # not involve it, and ``controller`` comes from a validated preset.
    return live.model_copy(update={"controller": controller})


class Track:
    """One Simulation, the last ``capacity`` rows it stepped and its whole run (decimated).

    With ``prepare`` (the dashboard's Preparation.ensure), the track never compiles the kernel
    in the simulation thread (seconds with the page frozen on a fresh install): before each step
    it asks ``prepare`` for its preset's kernel, which is compiled in the background, and steps
    with the interpreted twin (the same bits) until that kernel is loaded. Without it (tests,
    tools), the first step compiles.
    """

    def __init__(self, preset: Preset, capacity: int,
                 prepare: Callable[[Preset], None] | None = None):
        self._prepare = prepare
        self.sim = Simulation(preset, record=False, interpret=prepare is not None)
        self.buffer = RingBuffer(capacity)
        self.history = DecimatedHistory()

    @property
    def running(self) -> bool:
        return self.sim.status == RUNNING

    def reset(self, preset: Preset | None) -> None:
        """Back to t = 0 with ``preset`` (None: the simulation was reset already), rows emptied."""
        if preset is not None:
            self.sim.reset(preset)
        self.buffer.clear()
        self.history.clear()

    def advance(self, n: int) -> np.ndarray:
        """Step up to ``n`` frames (fewer if the run ends); the rows stepped, also kept here."""
        rows = self._step(n)
        self._keep(rows)
        return rows

    def _step(self, n: int) -> np.ndarray:
        if self._prepare is not None:
            self._prepare(self.sim.preset)
        return self.sim.advance(n)

    def _keep(self, rows: np.ndarray) -> None:
        self.buffer.extend(rows)
        self.history.extend(rows)

    def window(self, frames: int, max_rows: int) -> np.ndarray:
        """A copy of the last ``frames`` rows, decimated to about ``max_rows``."""
        return self.buffer.latest(frames, max_rows)


class ComparedTrack(Track):
    """The compared run: the live preset with ``controller`` in place of its own, so it
    shares the scenario, the noise sequence and every live edit but the controller."""

    def __init__(self, live: Preset, controller: ControllerParams, name: str, capacity: int,
                 prepare: Callable[[Preset], None] | None = None):
        super().__init__(compared_preset(live, controller), capacity, prepare)
        self.controller = controller
        self.name = name

    def follow(self, live: Preset) -> None:
        """Take a live edit (everything but the controller) from the next step on."""
        self.sim.set_params(compared_preset(live, self.controller))

    def restart(self, live: Preset) -> None:
        self.reset(compared_preset(live, self.controller))

    def view(self, frames: int, max_rows: int) -> ComparedView:
        g = self.sim
        return ComparedView(self.name, g.status, g.reason, g.t, g.preset,
                         self.window(frames, max_rows), g.summary(), self.history.rows())


class ReplayTrack(Track):
    """A pinned run stepped again from t = 0, each of its changes applied right before the frame
    it was applied at, so with the same seed it equals the pinned run point for point."""

    def __init__(self, pinned: Pinned, capacity: int,
                 prepare: Callable[[Preset], None] | None = None):
        super().__init__(pinned.start, capacity, prepare)
        self.pinned = pinned
        self._next = 0  # index of the next snapshot to apply

    def advance(self, n: int) -> np.ndarray:
        snaps, sim = self.pinned.snapshots, self.sim
        out: list[np.ndarray] = []
        left = n
        while left > 0 and sim.status == RUNNING:
            while self._next < len(snaps) and snaps[self._next][0] <= sim.frame:
                sim.set_params(snaps[self._next][1])
                self._next += 1
            k = left
            if self._next < len(snaps):
                k = min(k, snaps[self._next][0] - sim.frame)
            rows = self._step(k)
            if not len(rows):
                break
            self._keep(rows)
            out.append(rows)
            left -= len(rows)
        return np.concatenate(out) if out else np.zeros((0, self.buffer.data.shape[1]))

    def view(self, frames: int, max_rows: int) -> ReferenceView:
        pin, r = self.pinned, self.sim
        return ReferenceView(pin.t_s, True, r.status, self.window(frames, max_rows),
                             self.history.rows(), r.summary(), pin.changes, r.preset)


def recorded_reference(pin: Pinned, rows: np.ndarray) -> ReferenceView:
    """A pinned run not re-run yet: its recorded rows over the live window (the live run's past)."""
    h = pin.history
    lo = rows[0, 0] if len(rows) else 0.0
    end = pin.snapshots[-1][1] if pin.snapshots else pin.start
    return ReferenceView(pin.t_s, False, "pinned", h[h[:, 0] >= lo - 1e-9], h, pin.metrics,
                         pin.changes, end)
