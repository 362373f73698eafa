"""N closed-loop runs held as the kernel's arrays: packing presets, stepping, reading results.

:class:`Members` owns the arrays of kernel.py for a list of presets and drives
:func:`kernel.advance` one noise block at a time. It is the one engine behind a single run
(sim.py: a batch of one), a batch (batch.py) and the dashboard (app/runtime/runner.py).

Live changes (``set_params``) write a member's constants between two calls of the kernel, so a
change always applies at a frame boundary: the frame after the last one stepped. Same presets,
same changes at the same frames, same trajectory, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from . import events
from . import kernel as K
from . import raster
from . import scenarios
from .arm import Arm
from .camera import Camera
from .controllers import N_PARAMS, N_STATE, controller_for
from .frame import LINE
from .frame_loop import FrameLoop
from .interpret import python_twin
from .live_metrics import LiveSummary
from .mujoco_loop import UNSTABLE_REASON, WHY_UNSTABLE, MujocoLoop, uses_mujoco
from .metrics import EventMetrics, Metrics, catch_up_by_rule, event_metrics
from .noise import BLOCK, normal_block
from .params import AXIS_INDEX, ArmParams, CameraParams, Preset, RobotParams
from .status import STOPPED_EARLY, WORDS, RunStatus

PARALLEL_MIN = 8  # members from which a batch is stepped on all cores
STATUS = WORDS  # the word of every status code (status.RunStatus)
_SKIP = -1.0  # status an image member wears while the kernel steps the others
ADVANCE_ONE_PY = python_twin(K.advance_one)  # kernel.advance_one, interpreted (interpret.py)


def _fin(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def frame_looped(p: Preset) -> bool:
    """Whether a member of preset p is stepped from Python (image mode, MuJoCo): its rows carry
    the lost column."""
    return p.camera.measure == "image" or uses_mujoco(p)


def pack_hand(pf: np.ndarray, pi: np.ndarray, s: np.ndarray, robot: RobotParams, arm: ArmParams,
              dt: float) -> Arm | None:
    """Write the hand's constants (lag, limit, axes, kinematics, arm) of one member; its state
    carries over. A switch to arm kinematics places the arm on the current hand by IK."""
    pf[K.PF_DT] = dt
    tau = robot.lag_tau_s
    pf[K.PF_LAG] = 1.0 if tau == 0.0 else -math.expm1(-dt / tau)  # exact ZOH of the lag
    pf[K.PF_LIMIT] = robot.speed_limit_mm_s if robot.speed_limit_mm_s > 0.0 else math.inf
    pi[K.PI_IX], pi[K.PI_IY] = (AXIS_INDEX[a] for a in robot.axis_map)
    if robot.kinematics == "point":
        pi[K.PI_KIN] = K.KIN_POINT
        return None
    model = Arm.from_params(arm)
    pf[K.PF_BASE:K.PF_BASE + 3] = model.base_position_mm
    pf[K.PF_JS:K.PF_JS + 9] = (1000.0 * model.base_rotation).ravel()
    pf[K.PF_DAMP2] = model.damping_mm**2
    pf[K.PF_QDOT] = model.joint_speed_limit_rad_s
    if pi[K.PI_KIN] != K.KIN_ARM:
        q, _ = model.solve(s[K.S_W:K.S_W + 3].copy(), np.radians(np.asarray(arm.home_deg)))
        s[K.S_Q:K.S_Q + 6] = q
        s[K.S_W:K.S_W + 3] = model.hand_mm(q)
        pi[K.PI_KIN] = K.KIN_ARM
    return model


class Members:
    """The state and constants of N runs, stepped together by the compiled kernel."""

    def __init__(self, presets: Sequence[Preset], interpret: bool = False):
        self.interpret = interpret  # see _advance_serial
        # (law, kin, image) of the kernel a member waits for: its interpreted twin cannot go on
        # (Python raised) and this process has not loaded the compiled one yet (see
        # _advance_interpreted); None when nothing waits
        self.waiting: tuple[int, int, int] | None = None
        # with interpret: a MuJoCo member waits for its loop's compiled pieces (MujocoLoop.loaded)
        # to be loaded by another thread; load_waiting lets the next call load them here
        self.waiting_loop = False
        self._load_loops_here = False
        n = len(presets)
        if n == 0:
            raise ValueError("no presets to run")
        self.n = n
        self.presets = list(presets)
        nwp = max(len(p.scenario.steps.waypoints) for p in presets)
        self.pf = np.zeros((n, K.N_PF))
        self.pi = np.zeros((n, K.N_PI), dtype=np.int64)
        self.cp = np.zeros((n, N_PARAMS))
        self.wp = np.zeros((n, nwp, 3))
        self.s = np.zeros((n, K.N_S))
        self.c = np.zeros((n, N_STATE))
        self.line = np.zeros((n, LINE, 2))
        self.m = np.zeros((n, K.N_M))
        self._arms: list[Arm | None] = [None] * n
        # (law, kin, image) -> compiled advance_one
        self._entries: dict[tuple[int, int, int], object] = {}
        # members stepped by a Python frame loop instead of the kernel: MuJoCo's (mujoco_loop.py)
        # and frame_loop.py's OpenCV reference loop (handed in by a test or a benchmark); image
        # mode runs in the kernel
        self.loops: dict[int, FrameLoop | MujocoLoop] = {}
        self._last_camera: tuple[CameraParams, Camera] | None = None
        self.reset()

    def _camera(self, params: CameraParams) -> Camera:
        """The camera of these parameters; the last one is kept, as the members of a sweep or a
        tune mostly share their camera (equal parameters, not the same object)."""
        if self._last_camera is None or self._last_camera[0] != params:
            self._last_camera = (params, Camera.from_params(params))
        return self._last_camera[1]

    # -- set-up -------------------------------------------------------------------------------------
    def reset(self, presets: Sequence[Preset] | None = None) -> None:
        """Every member back to t = 0 (with new presets if given): new noise, hand at its start."""
        if presets is not None:
            if len(presets) != self.n:
                raise ValueError(f"{len(presets)} presets for {self.n} members")
            self.presets = list(presets)
            nwp = max(len(p.scenario.steps.waypoints) for p in presets)
            if nwp > self.wp.shape[1]:
                self.wp = np.zeros((self.n, nwp, 3))
        self.s[:] = 0.0
        self.c[:] = 0.0
        self.line[:] = 0.0
        self.m[:] = 0.0
        self.m[:, K.M_CATCH] = np.nan
        self.s[:, K.S_FRESH] = 1.0
        self.pi[:, K.PI_KIN] = K.KIN_POINT
        self._arms = [None] * self.n
        self.loops = {}
        seeds = sorted({p.noise.seed for p in self.presets})
        self._rngs = [np.random.default_rng(seed) for seed in seeds]
        row = {seed: u for u, seed in enumerate(seeds)}
        self.seed_idx = np.array([row[p.noise.seed] for p in self.presets], dtype=np.int64)
        self._noise = np.zeros((len(seeds), BLOCK, 2))
        self._noise_at = -1  # the frame whose noise block was drawn (drawn once per block)
        self.frame = 0  # frames stepped by every running member
        self.waiting = None
        self.waiting_loop = False
        for i, p in enumerate(self.presets):
            cam = self._camera(p.camera)
            self.s[i, K.S_W:K.S_W + 3] = cam.back_project(p.robot.start_px, p.robot.start_depth_mm)
            self.set_params(i, p)

    def set_params(self, i: int, p: Preset) -> None:
        """Member i uses preset p from its next frame on, continuing from its state.

        Everything applies live except what only defines a start: the noise seed and the hand's
        start. The scenario (its kind too) is a function of t alone, so a new one shows its
        target at the current t from the next frame, the hand and the controller carrying on from
        their state (a step task's waypoints keep their absolute times). A new controller kind
        starts at rest on the next measurement; a change of the frame period
        keeps t continuous; a change of the delay refills the line from the next frame; a switch
        to arm kinematics places the arm on the current hand position by IK.
        """
        pf, pi, s = self.pf[i], self.pi[i], self.s[i]
        old = self.presets[i]
        self.presets[i] = p
        cam = self._camera(p.camera)
        pf[K.PF_CAM:K.PF_CAM + 9] = cam.R.ravel()
        pf[K.PF_CAM + 9:K.PF_CAM + 12] = cam.t
        pf[K.PF_CAM + 12], pf[K.PF_CAM + 13] = cam.fx, cam.fy
        pf[K.PF_SIGMA] = p.noise.sigma_px
        pf[K.PF_CLIP] = p.noise.clip_px if p.noise.clip_px > 0.0 else math.inf
        frame_dt = p.frame_dt_s
        if s[K.S_FRAME] > 0 and frame_dt != pf[K.PF_FDT]:
            s[K.S_T0], s[K.S_K] = s[K.S_T], 0.0  # t stays continuous: t = t0 + k frame_dt
        pf[K.PF_FDT] = frame_dt
        pf[K.PF_H] = frame_dt / p.controller.substeps
        pf[K.PF_BOUND_PX], pf[K.PF_BOUND_U] = p.sim.diverge_px, p.sim.diverge_mm_s
        pf[K.PF_BOX:K.PF_BOX + 3], pf[K.PF_BOX + 3:K.PF_BOX + 6] = -math.inf, math.inf  # no box
        pf[K.PF_FEED] = 1.0 if p.controller.feed_applied else 0.0
        pf[K.PF_BAND] = p.metrics.band_px
        pi[K.PI_NEV] = events.pack(pf[K.PF_EV:K.PF_EV + events.N_EV], p)
        pf[K.PF_DURATION] = p.scenario.duration_s
        pf[K.PF_CATCH], pf[K.PF_SETTLE] = p.metrics.catch_px, p.metrics.settle_s
        nwp = len(p.scenario.steps.waypoints)
        if nwp > self.wp.shape[1]:  # a live edit added waypoints
            grown = np.zeros((self.n, nwp, 3))
            grown[:, :self.wp.shape[1]] = self.wp
            self.wp = grown
        scenarios.pack(p.scenario, pf, pi, self.wp[i])
        law = controller_for(p.controller.kind)
        if s[K.S_FRAME] > 0 and p.controller.kind != old.controller.kind:
            s[K.S_FRESH] = 1.0  # a new law starts at rest on the next measurement
        packed = law.pack(p)
        self.cp[i, :] = 0.0
        self.cp[i, :len(packed)] = packed
        pi[K.PI_LAW] = law.law_id
        pi[K.PI_SUB] = p.controller.substeps
        pi[K.PI_SPF] = p.steps_per_frame
        if p.camera.delay_frames != pi[K.PI_DELAY]:
            s[K.S_LLEN] = s[K.S_LHEAD] = 0.0  # never hand over a frame of an earlier setting
        pi[K.PI_DELAY] = p.camera.delay_frames
        self._arms[i] = pack_hand(pf, pi, s, p.robot, p.arm, p.sim.dt_s)
        image = p.camera.measure == "image"
        raster.pack_marker(pf[K.PF_MK:K.PF_MK + raster.N_MK], p.marker, cam.width, cam.height,
                           p.noise.seed)
        if image and not pi[K.PI_IMAGE]:
            s[K.S_LOST_RUN] = 0.0  # image mode switched on: no lost frames in a row yet
        pi[K.PI_IMAGE] = 1 if image else 0
        pi[K.PI_MAX_LOST] = p.camera.max_lost_frames
        if uses_mujoco(p):  # the dynamic arm or the rendered camera (mujoco_loop.py)
            loop = self.loops.get(i)
            if isinstance(loop, MujocoLoop):
                loop.set_params(p, s[K.S_Q:K.S_Q + 6].copy())
            else:
                self.loops[i] = MujocoLoop(p, s[K.S_Q:K.S_Q + 6].copy())
        elif i in self.loops:
            if image and isinstance(self.loops[i], FrameLoop):
                self.loops[i].set_params(p)
            else:
                self.loops.pop(i)

    # -- stepping -----------------------------------------------------------------------------------
    def running(self) -> np.ndarray:
        """(N,) bool: the members still running."""
        return self.s[:, K.S_STATUS] == K.RUNNING

    def advance(self, frames: int, record: Sequence[int] = ()) -> tuple[int, list[np.ndarray]]:
        """Step every running member by up to ``frames`` frames (within one noise block).

        Returns the frames stepped and, for each member in ``record``, its new trace rows
        (rows, 18; image members (rows, 19), with the lost column). A member that stops before
        the end contributes fewer rows. A member handed a Python frame loop (``loops``) is
        stepped by it on the same arrays, while the kernel steps the others.
        """
        if frames <= 0 or not self.running().any():
            return 0, [np.zeros((0, K.N_COLUMNS)) for _ in record]
        base = self.frame % BLOCK
        if base == 0 and self._noise_at != self.frame:  # a call that waited draws no new block
            self._noise_at = self.frame
            for u, rng in enumerate(self._rngs):
                self._noise[u] = normal_block(rng)
        frames = min(frames, BLOCK - base)
        if self._loops_wait():
            return 0, [np.zeros((0, K.N_COLUMNS)) for _ in record]
        rec = np.empty((len(record), frames, K.N_IMAGE_COLUMNS) if record
                       else (1, 1, K.N_IMAGE_COLUMNS))
        rec_idx = np.full(self.n, -1, dtype=np.int64)
        for slot, i in enumerate(record):
            rec_idx[i] = slot
        rows = np.zeros(self.n, dtype=np.int64)
        image = [i for i in self.loops if self.s[i, K.S_STATUS] == K.RUNNING]
        if len(image) < self.n:
            self.s[image, K.S_STATUS] = _SKIP  # the kernel steps running members only
            args = (self.pf, self.pi, self.cp, self.wp, self.s, self.c, self.line, self.m,
                    self._noise, self.seed_idx, base, frames, rec, rec_idx, rows)
            try:
                if self.n - len(image) >= PARALLEL_MIN:
                    K.advance(*args)
                elif not self._advance_serial(args):
                    return 0, [np.zeros((0, K.N_COLUMNS)) for _ in record]  # waits (see above)
            finally:
                self.s[image, K.S_STATUS] = K.RUNNING
        width = [K.N_IMAGE_COLUMNS if self.pi[i, K.PI_IMAGE] else K.N_COLUMNS for i in record]
        out = [rec[slot, :rows[i], :width[slot]] for slot, i in enumerate(record)]
        for i in image:
            slot = record.index(i) if i in record else -1
            irec = np.empty((frames, K.N_IMAGE_COLUMNS)) if slot >= 0 else None
            n = self.loops[i].advance(self.pf[i], self.pi[i], self.cp[i], self.wp[i], self.s[i],
                                      self.c[i], self.line[i], self.m[i],
                                      self._noise[self.seed_idx[i]], base, frames, irec)
            if slot >= 0:
                out[slot] = irec[:n]
        self.frame += frames
        return frames, out

    def _loops_wait(self) -> bool:
        """With ``interpret``: True (``waiting_loop``) while a running MuJoCo member's loop would
        compile on this thread (its pieces are not loaded in this process yet), so nothing is
        stepped; the dashboard's preparation loads them in its own thread."""
        self.waiting_loop = self.interpret and not self._load_loops_here and any(
            isinstance(loop, MujocoLoop) and self.s[i, K.S_STATUS] == K.RUNNING
            and not loop.loaded(self.pi[i]) for i, loop in self.loops.items())
        self._load_loops_here = False
        return self.waiting_loop

    def _advance_serial(self, args: tuple) -> bool:
        """A few members on this thread: the kernel compiled for their law, kinematics and
        measurement when they share them (a single run always does), else the one compiled for
        every law. False when nothing was stepped: the members wait (``waiting``).

        With ``interpret`` set, a kernel this process has not compiled (or loaded from numba's
        cache) yet is never compiled here: its interpreted twin (interpret.py: the same source,
        the same bits) steps instead, until someone else has loaded the compiled one (the
        dashboard compiles it in the background meanwhile)."""
        law, kin, image = self.pi[:, K.PI_LAW], self.pi[:, K.PI_KIN], self.pi[:, K.PI_IMAGE]
        if (law != law[0]).any() or (kin != kin[0]).any() or (image != image[0]).any():
            K.advance_serial(*args)
            return True
        key = (int(law[0]), int(kin[0]), int(image[0]))
        step = self._entries.get(key)
        if step is None:
            step = K.loaded_one(*key, args)
            if step is None and self.interpret:
                return self._advance_interpreted(args, key)
            step = self._entries[key] = step or K.entry_one(*key, args)
        self.waiting = None
        step(*args, *key)
        return True

    def load_waiting(self) -> None:
        """Compile (or load from numba's cache) the kernel the members wait for, on this thread:
        for a caller that wants the whole run now (Simulation.run), never the dashboard's; so
        are a waiting MuJoCo member's pieces, by the next :meth:`advance`."""
        if self.waiting_loop:
            self.waiting_loop, self._load_loops_here = False, True
        if self.waiting is not None:
            key, self.waiting = self.waiting, None
            args = (self.pf, self.pi, self.cp, self.wp, self.s, self.c, self.line, self.m,
                    self._noise, self.seed_idx, 0, 1, np.empty((1, 1, K.N_IMAGE_COLUMNS)),
                    np.full(self.n, -1, dtype=np.int64), np.zeros(self.n, dtype=np.int64))
            self._entries[key] = K.entry_one(*key, args)

    def _advance_interpreted(self, args: tuple, key: tuple[int, int, int]) -> bool:
        """advance_one's interpreted twin on these arrays; False when it could not step. Python
        raises where compiled code gives inf or nan (a float division by zero, an overflowing
        power): then the arrays are put back as they were and the members wait (``waiting``)
        for the compiled kernel, which takes the call once this process has loaded it (the
        dashboard's preparation loads it in its own thread), so the result is the compiled one
        whatever happens and nothing is compiled on the stepping thread."""
        kept = [a.copy() for a in (self.s, self.c, self.line, self.m)]
        try:
            with np.errstate(all="ignore"):  # compiled code runs on silently (inf, nan)
                ADVANCE_ONE_PY(*args, *key)
        except ArithmeticError:
            for a, old in zip((self.s, self.c, self.line, self.m), kept):
                a[...] = old
            self.waiting = key
            return False
        self.waiting = None
        return True

    def run(self, frames: int | None = None, record: Sequence[int] = (),
            progress=None) -> tuple[list[list[np.ndarray]], bool]:
        """Step until every member has stopped (or ``frames`` frames); return the recorded chunks.

        ``progress(frames_done)`` is called after every noise block; when it returns True the run
        stops early (the second return value is then True).
        """
        chunks: list[list[np.ndarray]] = [[] for _ in record]
        done = 0
        while self.running().any() and (frames is None or done < frames):
            want = BLOCK if frames is None else frames - done
            n, new = self.advance(want, record)
            done += n
            for k, rows in enumerate(new):
                if len(rows):
                    chunks[k].append(rows)
            if progress is not None and progress(done):
                return chunks, True
        return chunks, False

    # -- reading ------------------------------------------------------------------------------------
    def status(self, i: int) -> str:
        return STATUS[int(self.s[i, K.S_STATUS])]

    def t(self, i: int) -> float:
        return float(self.s[i, K.S_T])

    def steps(self, i: int) -> int:
        return int(self.s[i, K.S_FRAME])

    def event_t(self, i: int) -> float | None:
        return (float(self.s[i, K.S_EVENT_T])
                if self.status(i) in STOPPED_EARLY else None)

    def reason(self, i: int) -> str:
        why = int(self.s[i, K.S_REASON])
        if self.status(i) == RunStatus.LOST.word:
            loop = self.loops.get(i)
            if loop is not None:
                first, run, most, last = loop.held is None, loop.lost_in_a_row, loop.max_lost, \
                    loop.why
            else:
                first, run = self.steps(i) == 0, int(self.s[i, K.S_LOST_RUN])
                most = int(self.pi[i, K.PI_MAX_LOST])
                last = raster.WHY[int(self.s[i, K.S_LOST_WHY])]
            if first:
                return f"the marker was not detected in the first frame ({last})"
            return (f"the marker was not detected for {run} frames in a row "
                    f"(camera.max_lost_frames = {most}; last: {last})")
        if self.status(i) != RunStatus.DIVERGED.word:
            return ""
        if why == K.WHY_BEHIND:
            return "the hand is not in front of the camera"
        if why == WHY_UNSTABLE:
            return UNSTABLE_REASON
        b, bu = self.pf[i, K.PF_BOUND_PX], self.pf[i, K.PF_BOUND_U]
        return ("the image position, its error or the command left the sane bound "
                f"(|p| < {b:g} px, |u| < {bu:g} mm/s)")

    def last_row(self, i: int) -> tuple[float, ...] | None:
        if self.steps(i) == 0:
            return None
        row = tuple(self.s[i, K.S_ROW:K.S_ROW + K.N_COLUMNS].tolist())
        if i in self.loops:
            return row + (self.loops[i].last_lost,)
        return row + (float(self.s[i, K.S_LOST]),) if self.pi[i, K.PI_IMAGE] else row

    def hand_mm(self, i: int) -> np.ndarray:
        return self.s[i, K.S_W:K.S_W + 3].copy()

    def q(self, i: int) -> np.ndarray | None:
        """Arm joint angles, rad (None in point kinematics)."""
        return self.s[i, K.S_Q:K.S_Q + 6].copy() if self._arms[i] is not None else None

    def metrics(self, i: int) -> Metrics:
        """The metrics of member i so far (metrics.py's definitions, from the online sums)."""
        m = self.m[i]
        n = int(m[K.M_N])
        status = self.status(i)
        span_rows = float(m[K.M_T_LAST] - m[K.M_T_FIRST]) if n > 1 else 0.0
        # duration_s: the simulated time covered, up to the clock when the run stopped (the event
        # for a reached or diverged run), not the t of the last row (a 60 s run covers 60.0 s);
        # the chatter's span stays that of the rows (n - 1 differences). See compute_metrics.
        event = self.event_t(i) if status in STOPPED_EARLY else None
        end = event if event is not None else self.t(i)
        duration = float(end - m[K.M_T_FIRST]) if n > 0 else 0.0
        if status == RunStatus.DIVERGED.word:
            return Metrics(status=status, duration_s=duration, steps=n, diverged=True,
                           diverged_at_s=self.event_t(i), diverge_reason=self.reason(i))
        if n == 0:
            return Metrics(status=status, duration_s=0.0, steps=0, **self._lost_metrics(i))
        s = self._summary_parts(i)
        span = span_rows if span_rows > 0 else math.nan
        catch = catch_up_by_rule(self.presets[i].scenario, s["catch"], status, event)
        return Metrics(
            status=status, duration_s=duration, steps=n, catch_up_s=catch,
            steady_rms_px=s["rms"], steady_max_px=s["max"],
            reach_s=self.event_t(i) if status == RunStatus.REACHED.word else None,
            final_error_px=s["final"], effort_rms_mm_s=s["urms"], effort_max_mm_s=s["umax"],
            chatter_mm_s2=(_fin(m[K.M_TV_U] / span), _fin(m[K.M_TV_U + 1] / span)),
            command_peak_mm_s=s["cpeak"], clipped_frames=int(m[K.M_CLIPPED]),
            image_peak_px=s["ppeak"], events=self._event_metrics(i), **self._lost_metrics(i))

    def _event_metrics(self, i: int) -> tuple[EventMetrics, ...]:
        """The metrics of member i's disturbance events so far (metrics.EventMetrics)."""
        p, m = self.presets[i], self.m[i]
        out = []
        for k, d in enumerate(p.disturbance):
            b = K.M_EV + K.N_EVM * k
            seen = m[b + K.EVM_PEAK] > 0.0 or m[b + K.EVM_IAE] > 0.0 or m[b + K.EVM_NOUT] > 0.0
            out.append(event_metrics(d.kind, d.t0_s, p.frame_dt_s, seen, m[b + K.EVM_PEAK],
                                     m[b + K.EVM_IAE], int(m[b + K.EVM_NOUT]),
                                     m[b + K.EVM_LAST_OUT], m[b + K.EVM_OUT_NOW] != 0.0))
        return tuple(out)

    def _lost_metrics(self, i: int) -> dict:
        """The lost-detection fields of member i's metrics (image mode only)."""
        loop = self.loops.get(i)
        lost = self.status(i) == RunStatus.LOST.word
        if loop is not None:
            frames = loop.lost_frames
        elif self.pi[i, K.PI_IMAGE] or lost or self.s[i, K.S_LOST_N] > 0:
            frames = int(self.s[i, K.S_LOST_N])
        else:
            return {}
        return {"lost_frames": frames, "lost_at_s": self.event_t(i) if lost else None,
                "lost_reason": self.reason(i) if lost else ""}

    def camera_frame(self, i: int) -> tuple[np.ndarray, tuple[float, float] | None] | None:
        """Image mode: the 8-bit frame (height, width) the kernel sees of member i's hand now,
        and the detection in it (px, image-centre origin; None when lost); None otherwise.
        Drawn again by raster.draw (the kernel keeps no frame); the sensor noise is that of the
        member's next frame, drawn in the marker's window."""
        if not self.pi[i, K.PI_IMAGE]:
            return None
        pf = self.pf[i]
        ev = pf[K.PF_EV:K.PF_EV + events.N_EV]
        pose = K._pose.py_func(pf[K.PF_CAM:K.PF_CAM + 14], ev,
                               events.camera_at.py_func(ev, int(self.pi[i, K.PI_NEV]), self.t(i)))
        R, t = np.array(pose[:9]).reshape(3, 3), np.array(pose[9:])
        img, det = raster.draw(pf[K.PF_MK:K.PF_MK + raster.N_MK], R, t, pf[K.PF_CAM + 12],
                               pf[K.PF_CAM + 13], self.hand_mm(i), self.steps(i))
        return img, ((det[1], det[2]) if det[0] == raster.FOUND else None)

    def summary(self, i: int) -> LiveSummary:
        """The live metrics of member i (what the dashboard shows)."""
        m = self.m[i]
        n = int(m[K.M_N])
        if n == 0:
            none = (None, None)
            return LiveSummary(0.0, 0, None, none, none, None, none, none, none)
        s = self._summary_parts(i)
        span = float(m[K.M_T_LAST] - m[K.M_T_FIRST])
        chatter = (None, None)
        if span > 0:
            chatter = (_fin(m[K.M_TV_U] / span), _fin(m[K.M_TV_U + 1] / span))
        status = self.status(i)
        catch = catch_up_by_rule(self.presets[i].scenario, s["catch"], status,
                                 self.event_t(i) if status == RunStatus.REACHED.word else None)
        return LiveSummary(t_s=float(m[K.M_T_LAST]), steps=n, catch_up_s=catch,
                           steady_rms_px=s["rms"], steady_max_px=s["max"],
                           final_error_px=s["final"], effort_rms_mm_s=s["urms"],
                           effort_max_mm_s=s["umax"], chatter_mm_s2=chatter,
                           command_peak_mm_s=s["cpeak"], clipped_frames=int(m[K.M_CLIPPED]))

    def _summary_parts(self, i: int) -> dict:
        m = self.m[i]
        n, ns = m[K.M_N], m[K.M_NSTEADY]
        catch = float(m[K.M_CATCH])
        rms = mx = (None, None)
        if ns:
            rms = (_fin(math.sqrt(m[K.M_SQ_E] / ns)), _fin(math.sqrt(m[K.M_SQ_E + 1] / ns)))
            mx = (_fin(m[K.M_MAX_E]), _fin(m[K.M_MAX_E + 1]))
        return {
            "catch": catch if math.isfinite(catch) else None, "rms": rms, "max": mx,
            "final": _fin(math.hypot(m[K.M_LAST_E], m[K.M_LAST_E + 1])),
            "urms": (_fin(math.sqrt(m[K.M_SQ_U] / n)), _fin(math.sqrt(m[K.M_SQ_U + 1] / n))),
            "umax": (_fin(m[K.M_MAX_U]), _fin(m[K.M_MAX_U + 1])),
            "cpeak": _fin(m[K.M_PEAK_LAW]),
            "ppeak": (_fin(m[K.M_MAX_P]), _fin(m[K.M_MAX_P + 1])),
        }
