"""What the page's process and the loop's process share without a lock: one block of doubles.

The block (a ``multiprocessing.RawArray``) holds the arm gate, the loop's heartbeat and, for the
simulated arm, its speed command, hand position and joint angles. No lock is shared: a process killed while
holding one would block the other forever. Instead each slot has one writer, and a group of slots
(a command, a position) is written under a sequence counter that is odd while it is being
written (a seqlock): a reader that sees it odd or changed reads again, and a writer that died
mid-write leaves a group that is never read as valid (so its command is zero speed).

The gate: the arm may move only while ``ARM_GEN == STOP_GEN``. Only the page's process writes
STOP_GEN (each stop, disarm or watchdog trip adds one); only the loop's process writes ARM_GEN,
with the generation an Arm request carried. A stop therefore disarms at once, whatever the loop
writes later: it can only write a generation that is already past.

Times are ``time.monotonic()`` (CLOCK_MONOTONIC: one clock for every process of the machine).
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import time
from typing import Any

import numpy as np

# slots of the block (float64 each)
STOP_GEN, ARM_GEN = 0, 1  # the gate (see the module docstring)
T0 = 2  # the loop's start, monotonic s (0: not started)
BEAT = 3  # the end of the loop's last completed frame, monotonic s
STEP_AT, PHASE = 4, 5  # when the loop entered its current phase, and which (PHASES)
CMD_SEQ, CMD_AT, CMD_V = 6, 7, 8  # the sim arm's command: seq, stamp (monotonic s), v (3, mm/s)
POS_SEQ, POS_AT, POS_W = 11, 12, 13  # the sim arm's hand: seq, stamp, W (3, mm)
Q_SEQ, Q_AT, Q = 16, 17, 18  # the sim arm's joint angles: seq, stamp, q (6, rad; NaN: none)
SIZE = 24

PHASES = ("idle", "camera.read()", "detect()", "the law", "the robot call", "waiting for the next "
          "frame")
IDLE, CAMERA, DETECT, LAW, ROBOT, WAIT = range(len(PHASES))
RETRIES = 1000  # a seqlock read gives up after this many torn reads (a writer died mid-write)


def new_block() -> Any:
    """A zeroed block for a spawned child (pass it in the Process's args)."""
    block = mp.get_context("spawn").RawArray(ctypes.c_double, SIZE)
    view(block)[STOP_GEN] = 1.0  # disarmed: ARM_GEN (0) != STOP_GEN
    return block


def view(block: Any) -> np.ndarray:
    return np.frombuffer(block, dtype=np.float64, count=SIZE)


def write_group(a: np.ndarray, seq: int, values: np.ndarray) -> None:
    """Write slots seq+1.. under the counter at ``seq`` (one writer per group)."""
    n = int(a[seq])
    a[seq] = n + 1  # odd: being written
    a[seq + 1:seq + 1 + len(values)] = values
    a[seq] = n + 2


def read_group(a: np.ndarray, seq: int, n: int) -> np.ndarray | None:
    """Slots seq+1..seq+n as one consistent group, None if no consistent read was possible."""
    for _ in range(RETRIES):
        before = a[seq]
        values = a[seq + 1:seq + 1 + n].copy()
        if before == a[seq] and int(before) % 2 == 0:
            return values
    return None


class Link:
    """Either side's view of the block; every method is a few loads and stores."""

    def __init__(self, block: Any):
        self.block = block
        self.a = view(block)

    # -- the gate ---------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.a[ARM_GEN] == self.a[STOP_GEN]

    def generation(self) -> int:
        """What an Arm request carries (page's side)."""
        return int(self.a[STOP_GEN])

    def arm(self, generation: int | None) -> None:
        """Arm at this generation (loop's side): no effect when a stop came since."""
        if generation is None:
            raise ValueError("arming across processes needs the generation of the Arm request")
        self.a[ARM_GEN] = float(generation)

    def drop(self) -> None:
        """Close the gate from the loop's side (its own stops)."""
        self.a[ARM_GEN] = 0.0

    def disarm(self) -> None:
        """Close the gate now (page's side only: it owns STOP_GEN)."""
        self.a[STOP_GEN] += 1.0

    # -- the loop's heartbeat (loop's side writes) ------------------------------------------------
    def phase(self, phase: int, now: float | None = None) -> None:
        self.a[STEP_AT] = time.monotonic() if now is None else now
        self.a[PHASE] = float(phase)

    def beat(self, now: float | None = None) -> None:
        self.a[BEAT] = time.monotonic() if now is None else now

    def started(self, t0: float) -> None:
        """The loop's start (loop's side), monotonic s: the run's t = 0, that of the events."""
        self.a[T0] = t0

    def start_time(self) -> float | None:
        """The loop's start, monotonic s, None before it has started."""
        t0 = float(self.a[T0])
        return t0 if t0 > 0.0 else None

    def where(self) -> tuple[str, float]:
        """(the loop's current phase, since when), for a watchdog's reason."""
        return PHASES[int(self.a[PHASE])], float(self.a[STEP_AT])

    # -- the simulated arm's command and hand -----------------------------------------------------
    def send_command(self, v_mm_s: np.ndarray, now: float | None = None) -> None:
        stamp = time.monotonic() if now is None else now
        write_group(self.a, CMD_SEQ, np.array([stamp, *np.asarray(v_mm_s, dtype=float)]))

    def command(self) -> tuple[float, np.ndarray] | None:
        """(stamp, v) of the last command, None when it cannot be read consistently."""
        g = read_group(self.a, CMD_SEQ, 4)
        return None if g is None else (float(g[0]), g[1:4])

    def send_position(self, w_mm: np.ndarray, now: float | None = None) -> None:
        stamp = time.monotonic() if now is None else now
        write_group(self.a, POS_SEQ, np.array([stamp, *np.asarray(w_mm, dtype=float)]))

    def position(self) -> np.ndarray:
        g = read_group(self.a, POS_SEQ, 4)
        if g is None or g[0] == 0.0:
            raise RuntimeError("the simulated arm's position cannot be read")
        if not np.isfinite(g[1:4]).all():
            raise RuntimeError("the simulated arm's hand is not finite: its MuJoCo model went "
                               "unstable (non-finite joint state)")
        return g[1:4]

    def send_joints(self, q: np.ndarray | None, now: float | None = None) -> None:
        stamp = time.monotonic() if now is None else now
        values = np.full(6, np.nan) if q is None else np.asarray(q, dtype=float)
        write_group(self.a, Q_SEQ, np.array([stamp, *values]))

    def joints(self) -> np.ndarray | None:
        """The simulated arm's joint angles, rad; None for a point hand or before the first."""
        g = read_group(self.a, Q_SEQ, 7)
        if g is None or g[0] == 0.0 or not np.isfinite(g[1:7]).all():
            return None
        return g[1:7]

    def send_failure(self) -> None:
        """The simulated arm failed: a non-finite hand (the loop's read is an error, so a stop)
        and no joint angles."""
        now = time.monotonic()
        write_group(self.a, POS_SEQ, np.array([now, np.nan, np.nan, np.nan]))
        self.send_joints(None, now)
