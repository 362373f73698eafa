"""One closed-loop run: a thin driver over the compiled kernel with a batch of one.

``Simulation(preset)`` is ready at t = 0; ``step()`` advances one controller step (one camera
frame) and returns its trace row; ``advance(n)`` steps up to n frames and returns their rows
(what the dashboard's runner uses); ``run()`` steps to the end and returns the trace and metrics.
The step itself (its order, the stop rules) is described and written once in kernel.py.

Live changes: ``set_params(preset)`` swaps in new parameters between two frames and keeps the
state (members.Members.set_params says what applies live and what at the next reset()).
Invariant: a change applies at a frame boundary, after the last frame stepped and before the
next, whatever the chunking of the steps. So the same preset, with the same changes made after
the same frame numbers, gives the same trace bit for bit: a headless replay of a live session
reproduces it exactly.

Memory: with ``record=True`` the trace is kept (in chunks of rows); with ``record=False`` it is
not, and ``metrics()`` still holds for the whole run (they are computed online); ``sink`` is
called with every new chunk of rows instead, to stream a long trace to disk.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .controllers import controller_for
from .live_metrics import LiveSummary
from .members import Members, frame_looped
from .metrics import Metrics
from .params import Preset
from .status import RunStatus
from .trace import COLUMNS, IMAGE_COLUMNS, Trace, with_lost_column

# the words of a run's status (status.RunStatus), as Simulation.status and Metrics.status hold them
RUNNING, FINISHED, REACHED, DIVERGED, LOST = (s.word for s in (
    RunStatus.RUNNING, RunStatus.FINISHED, RunStatus.REACHED, RunStatus.DIVERGED, RunStatus.LOST))
_CHUNK = 4096  # frames per kernel call in run()


@dataclass(frozen=True)
class RunResult:
    """A finished run: its trace and metrics."""

    trace: Trace
    metrics: Metrics


class Simulation:
    """One closed-loop run of a preset; deterministic for a given preset (and its seed)."""

    def __init__(self, preset: Preset, record: bool = True,
                 sink: Callable[[np.ndarray], object] | None = None, interpret: bool = False):
        self.record = record
        self.sink = sink
        self.preset = preset
        # interpret: step with the kernel's interpreted twin (same bits) while this process has
        # not compiled the kernel yet, instead of compiling it (members.Members._advance_serial)
        self._m = Members([preset], interpret=interpret)
        self._chunks: list[np.ndarray] = []
        self._wide = frame_looped(preset)  # rows carry the lost column (sticky)

    # -- set-up -----------------------------------------------------------------------------------
    def reset(self, preset: Preset | None = None) -> None:
        """Start again at t = 0 (with a new preset if given): new noise, hand at its start."""
        if preset is not None:
            self.preset = preset
        self._m.reset([self.preset])
        self._chunks = []
        self._wide = frame_looped(self.preset)

    def set_params(self, preset: Preset) -> None:
        """Use new parameters from the next frame on, continuing from the current state."""
        self.preset = preset
        self._m.set_params(0, preset)
        # once image mode has been on in this run, every row keeps the lost column (0 for the
        # projection's rows), so the run's rows stay one array
        self._wide = self._wide or frame_looped(preset)

    # -- stepping ---------------------------------------------------------------------------------
    @property
    def waiting(self) -> bool:
        """With ``interpret``: the run waits for its compiled kernel (its interpreted twin cannot
        go on, members.Members._advance_interpreted) or for its MuJoCo loop's compiled pieces
        (mujoco_loop.MujocoLoop.loaded); advance steps nothing until this process has loaded
        them."""
        return self._m.waiting is not None or self._m.waiting_loop

    def advance(self, frames: int) -> np.ndarray:
        """Step up to ``frames`` frames (fewer if the run ends, or waits); return their rows
        (n, 18)."""
        out = []
        left = frames
        while left > 0 and self.status == RUNNING:
            n, (rows,) = self._m.advance(left, record=(0,))
            if n == 0:  # waiting for the compiled kernel
                break
            left -= n
            if self._wide:
                rows = with_lost_column(rows)
            if len(rows):
                out.append(rows)
                if self.record:
                    self._chunks.append(rows)
                if self.sink is not None:
                    self.sink(rows)
        if not out:
            return np.zeros((0, len(IMAGE_COLUMNS) if self._wide else len(COLUMNS)))
        return out[0] if len(out) == 1 else np.concatenate(out)

    def step(self) -> tuple[float, ...] | None:
        """Advance one camera frame; return its trace row, or None once the run has ended."""
        rows = self.advance(1)
        return tuple(rows[0].tolist()) if len(rows) else None

    def run(self, duration_s: float | None = None) -> RunResult:
        """Step until the run ends (or duration_s of simulated time more); return trace and metrics."""
        end = self.preset.scenario.duration_s if duration_s is None else self.t + duration_s
        keep = self.record or self.sink is not None  # else no row is copied out of the kernel
        while self.status == RUNNING and self.t < end - 1e-9:
            frames = int((end - 1e-9 - self.t) / self.frame_dt) if duration_s is not None else _CHUNK
            frames = min(max(frames, 1), _CHUNK)
            self._m.load_waiting()  # the whole run is wanted now: compiled here if need be
            if keep:
                self.advance(frames)
            else:
                self._m.advance(frames)
        return RunResult(self.trace(), self.metrics())

    # -- results ----------------------------------------------------------------------------------
    def trace(self) -> Trace:
        """The recorded trace so far (empty with record=False)."""
        if not self._chunks:
            return Trace(np.zeros((0, len(IMAGE_COLUMNS) if self._wide else len(COLUMNS))))
        if len(self._chunks) > 1:  # rows before image mode was switched on get its lost column
            wide = self._wide
            self._chunks = [np.concatenate([with_lost_column(c) if wide else c
                                            for c in self._chunks])]
        return Trace(self._chunks[0].copy())

    @property
    def rows(self) -> np.ndarray:
        """The recorded rows so far, (frames, 18) (trace().data)."""
        return self.trace().data

    def metrics(self) -> Metrics:
        """Metrics of the run so far (online: they need no recorded trace)."""
        return self._m.metrics(0)

    def summary(self) -> LiveSummary:
        """The live metrics so far (what the dashboard shows)."""
        return self._m.summary(0)

    @property
    def t(self) -> float:
        """Simulated time of the next frame, s."""
        return self._m.t(0)

    @property
    def frame(self) -> int:
        """Frames stepped (= trace rows)."""
        return self._m.steps(0)

    @property
    def status(self) -> str:
        return self._m.status(0)

    @property
    def event_t(self) -> float | None:
        """Time of the reach or divergence, s."""
        return self._m.event_t(0)

    @property
    def reason(self) -> str:
        """Why the run diverged ("" otherwise)."""
        return self._m.reason(0)

    @property
    def last_row(self) -> tuple[float, ...] | None:
        return self._m.last_row(0)

    @property
    def frame_dt(self) -> float:
        """Time between two camera frames, s."""
        return self.preset.frame_dt_s

    @property
    def hand_mm(self) -> np.ndarray:
        """Current hand position in the world, mm."""
        return self._m.hand_mm(0)

    @property
    def q(self) -> np.ndarray | None:
        """Arm joint angles, rad (None in point kinematics)."""
        return self._m.q(0)

    def controller_state(self) -> dict[str, float]:
        """The running law's state by name (laws/<kind>.py STATE)."""
        law = controller_for(self.preset.controller.kind)
        return dict(zip(law.STATE, self._m.c[0, :len(law.STATE)].tolist()))

    def camera_frame(self) -> tuple[np.ndarray, tuple[float, float] | None] | None:
        """Image mode: the frame the kernel sees of the hand now (8-bit, camera resolution,
        raster.draw) and the detection in it (px, image-centre origin; None when lost); None in
        projection mode. With a reference frame loop (frame_loop.py), its last OpenCV frame."""
        loop = self._m.loops.get(0)
        if loop is None:
            return self._m.camera_frame(0)
        image = getattr(loop.measure, "image", None)  # a reference loop's last OpenCV frame
        if image is None:
            return None
        det = loop.measure.detection
        return image, ((det.x_px, det.y_px) if det is not None and det.found else None)

    def place_hand(self, w_mm) -> None:
        """Put the hand at w_mm (a test hook: e.g. behind the camera)."""
        from . import kernel as K

        self._m.s[0, K.S_W:K.S_W + 3] = w_mm


def simulate(preset: Preset) -> RunResult:
    """Run a preset from start to end."""
    return Simulation(preset).run()
