"""The rig loop in a process of its own, and the stops that do not depend on it.

:class:`RigProcess` (the page's process) spawns a child that runs :class:`loop.RigLoop` at the
frame rate, away from the page's GIL. They talk through two pipes (commands and their replies one
way, the loop's state back at the page's redraw rate: new rows, stops, the frame, the detection,
what the limits did, the timing) and the shared block of link.py (the arm gate, the loop's
heartbeat and phase, the simulated arm's command and hand).

What stops the arm without the loop's help:
- **Stop / Disarm** close the gate in the shared block at once (the page's process owns the
  stop generation, link.py) and halt the simulated arm, then tell the child; they never wait on
  the child, so they answer while the loop hangs in a camera read or a robot call.
- **The watchdog** is a thread of the page's process with its own clock: while armed, a
  heartbeat older than the frame period plus rig.deadline_margin_s is a stop ("watchdog: ...",
  naming the phase the loop is stuck in), and so is the child's death.
- **Every command expires on the robot's side**: the simulated arm (devices.SimArm, a thread of
  the page's process) holds a command for rig.command_expiry_s at most, and only while the gate
  is open; a UR gets the same through ur-rtde's watchdog (devices.kick / set_expiry). A loop
  killed with SIGKILL therefore stops the simulated arm within the expiry.
- The child stops its robot and ends when the page's process goes (its command pipe closes).
"""

from __future__ import annotations

import logging
import math
import queue
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from enum import StrEnum
from typing import Any

import numpy as np

from handeye_core.params import Preset
from handeye_core.session import preset_changes

from app.rig import link as L
from app.rig.cameras import CameraSource
from app.rig.devices import open_camera, open_robot
from app.rig.robots import LinkedRobot, Robot, SimArm
from app.rig.loop import HISTORY, MIN_PERIOD_S, RIG_COLUMNS, CommandInfo, RigLoop, timing_of
from app.rig.safety import Stop, StopLog
from app.runtime.processes import SPAWN, ChildProcess

log = logging.getLogger("handeye.rig")
PUBLISH_S = 1.0 / 15.0  # the child sends its state this often (the page redraws at 15 Hz)
ANSWER_S = 1.0  # an Arm request waits this long for the loop's answer
START_S = 60.0  # the child must be ready within this (imports and the law's compilation)
#: A quitting child has this long to stop its robot and end; then it is killed (Ctrl-C's exit is
#: promised within 2 s, and the arm is already stopped: the gate is shut before the child is asked)
QUIT_S = 1.0
SIMULATED = ("sim", "mujoco")  # robots simulated in the page's process (devices.SimArm)
DevicesFactory = Callable[[Preset, L.Link, str, str], tuple[CameraSource, Robot]]


class ToLoop(StrEnum):
    """What the page's process sends the loop's (a message is ``(kind, *arguments)``)."""

    ARM = "arm"  # (generation, request id): arm at that gate generation; answered by a REPLY
    STOP = "stop"  # (reason,): stop the robot (the page has closed the gate already)
    PRESET = "preset"  # (preset,): the loop runs on with this preset
    QUIT = "quit"  # (): end the loop


class FromLoop(StrEnum):
    """What the loop's process sends the page's (a message is ``(kind, *arguments)``)."""

    READY = "ready"  # (monotonic s,): the devices are open and the law compiled
    FAILED = "failed"  # (line,): the devices or the law could not start
    STATE = "state"  # (state,): new rows, stops, the frame, the detection, the timing
    REPLY = "reply"  # (request id, answer): the answer to an ARM


def open_devices(preset: Preset, link: L.Link, camera: str, robot: str
                 ) -> tuple[CameraSource, Robot]:
    """The child's devices: ``sim`` and ``mujoco`` are the page's SimArm through the shared block
    (LinkedRobot); a UR is opened in the child (its connection lives with the loop)."""
    bot: Robot = LinkedRobot(link) if robot in SIMULATED else open_robot(robot, preset)
    return open_camera(camera, preset, bot), bot


# -- the child ------------------------------------------------------------------------------------
def warm_command(loop: RigLoop) -> None:
    """Compile (or load) the law's step with the command limits (frame.control) on a copy of the
    law's state, so the first armed frame does not wait for numba."""
    from handeye_core.command import unlimited
    from handeye_core.frame import control

    law = loop.law
    control(law.law.law_id, law.c.copy(), law.p, law.cam, unlimited(), False, 0.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, law.ix, law.iy, law.fdt, law.h, law.n, law.z.copy())


def child_main(preset: Preset, camera: str, robot: str, block: Any, commands: Any, states: Any,
               devices: DevicesFactory | None = None) -> None:
    """The loop's process: build the devices, run the loop until told to quit or orphaned."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the page's: it stops us in order
    link = L.Link(block)
    send_lock = threading.Lock()

    def send(msg: tuple) -> None:
        with send_lock:
            states.send(msg)

    try:
        cam, bot = (devices or open_devices)(preset, link, camera, robot)
        loop = RigLoop(preset, cam, bot, gate=link)
        loop.stops = StopLog(quiet=True)
        loop.law.reset(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # compile the law before "ready",
        warm_command(loop)  # and its step with the limits: a cold cache compiles for seconds
    except Exception as exc:  # noqa: BLE001 (reported to the page as one line)
        # a device's own refusal (ValueError, RuntimeError, OSError) is its one line as it is;
        # anything else is a bug of ours: its type says so
        said = isinstance(exc, (ValueError, RuntimeError, OSError)) and str(exc)
        send((FromLoop.FAILED, str(exc) if said else f"{type(exc).__name__}: {exc}"))
        return
    quit = threading.Event()
    threading.Thread(target=_serve_commands, args=(loop, commands, send, quit), daemon=True,
                     name="rig-commands").start()
    threading.Thread(target=_publish, args=(loop, send, quit), daemon=True,
                     name="rig-publish").start()
    send((FromLoop.READY, time.monotonic()))
    try:
        loop.run(quit)
    finally:
        quit.set()
        loop.close("the loop's process ended")


def _serve_commands(loop: RigLoop, commands: Any, send: Callable[[tuple], None],
                    quit: threading.Event) -> None:
    while not quit.is_set():
        try:
            if not commands.poll(0.1):
                continue
            msg = commands.recv()
        except (EOFError, OSError):  # the page's process is gone: stop the arm, end
            loop.stop("the page's process is gone")
            quit.set()
            return
        kind = msg[0]
        if kind == ToLoop.ARM:
            send((FromLoop.REPLY, msg[2], loop.arm(msg[1])))
        elif kind == ToLoop.STOP:  # already logged by the page; a robot call may hang: not here
            threading.Thread(target=loop.stop, args=(msg[1], False), daemon=True).start()
        elif kind == ToLoop.PRESET:
            try:
                loop.set_preset(msg[1])
            except ValueError as exc:
                loop.stop(f"a preset change was refused by the loop: {exc}")
        elif kind == ToLoop.QUIT:
            quit.set()


def _publish(loop: RigLoop, send: Callable[[tuple], None], quit: threading.Event) -> None:
    sent_t, sent_stops, frame = -math.inf, 0, None
    while not quit.wait(PUBLISH_S):
        rows = loop.snapshot()
        new = rows[rows[:, 0] > sent_t] if len(rows) else rows
        if len(new):
            sent_t = float(new[-1, 0])
        stops = loop.stops.all()
        with loop._lock:
            fresh = loop.frame is not frame
            frame = loop.frame
            state = {"rows": new, "stops": stops[sent_stops:], "info": loop.info,
                     "detection": loop.detection, "t0": loop.t0,
                     "periods": np.asarray(loop.periods), "frame": frame if fresh else None}
        sent_stops = len(stops)
        try:
            send((FromLoop.STATE, state))
        except (OSError, ValueError):
            return


# -- the page's side ------------------------------------------------------------------------------
class RigProcess:
    """The page's handle on a loop in its own process (the interface of RigLoop the page uses)."""

    def __init__(self, preset: Preset, camera: str = "sim", robot: str = "sim",
                 devices: DevicesFactory | None = None):
        if preset.frame_dt_s < MIN_PERIOD_S:
            raise ValueError(f"camera.frame_period_s must be at least {MIN_PERIOD_S} s")
        self.preset = preset
        self.changes: list[dict] = []
        self.stops = StopLog()
        self.block = L.new_block()
        self.link = L.Link(self.block)
        self.sim_arm = SimArm(preset, self.link, robot=robot) if robot in SIMULATED else None
        self._commands, child_commands = SPAWN.Pipe(duplex=False)[::-1]
        state_in, self._states_out = SPAWN.Pipe(duplex=False)
        self._state_in = state_in
        self.child = ChildProcess(child_main, (preset, camera, robot, self.block, child_commands,
                                               self._states_out, devices),
                                  name="handeye-rig-loop")
        self._child_commands = child_commands
        self.rows: deque[np.ndarray] = deque(maxlen=HISTORY)
        self.periods = np.zeros(0)
        self.frame: np.ndarray | None = None
        self.detection = None
        self.info = CommandInfo()
        self.t0: float | None = None
        self._lock = threading.Lock()
        self._outbox: queue.Queue[tuple | None] = queue.Queue()
        self._replies: dict[int, Any] = {}
        self._asked = threading.Condition(self._lock)
        self._next_id = 0
        self._ready = threading.Event()
        self._failed = ""
        self._quit = threading.Event()
        self._dead = ""  # why the child is gone, once it is
        self._closing = False
        self._threads: list[threading.Thread] = []

    # -- life -------------------------------------------------------------------------------------
    def start(self, timeout_s: float = START_S) -> None:
        """Spawn the loop and wait until it runs (RuntimeError with its one line if it fails)."""
        self.child.start()
        self._child_commands.close()
        self._states_out.close()
        for target, name in ((self._read, "rig-state"), (self._send, "rig-send"),
                             (self._watch, "rig-watchdog")):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)
        end = time.monotonic() + timeout_s
        while not self._ready.wait(0.05):
            if self._failed or not self.child.is_alive() or time.monotonic() > end:
                why = self._failed or (f"the loop's process ended (exit code "
                                       f"{self.child.exitcode})" if not self.child.is_alive()
                                       else f"the loop's process did not start within "
                                            f"{timeout_s:g} s")
                self.close(why, log_stop=False)
                raise RuntimeError(why)

    def close(self, reason: str = "the rig was shut down", log_stop: bool = True) -> None:
        """Stop the arm (with reason), end the child (killed if it does not end), the threads."""
        self._closing = True
        if log_stop:
            self.stop(reason)
        else:
            self._halt()
        # Killed when it does not end in QUIT_S (stuck in a device call): its robot's own expiry
        # stops the arm.
        self.child.stop(lambda: self._outbox.put((ToLoop.QUIT,)), deadline_s=QUIT_S)
        self._quit.set()
        self._outbox.put(None)
        for th in self._threads:
            th.join(timeout=0.5)  # daemons: none holds the arm, and the exit must stay in 2 s
        if self.sim_arm is not None:
            self.sim_arm.close()
        self._commands.close()
        self._state_in.close()

    # -- commands (any thread; none waits on the loop but Arm) ------------------------------------
    @property
    def armed(self) -> bool:
        return self.link.armed

    def arm(self) -> str:
        """Ask the loop to arm (it checks the marker and the workspace); '' or why not."""
        if self._dead:
            return self._dead
        age = time.monotonic() - self.link.a[L.BEAT]
        if age > 2 * self.preset.frame_dt_s:  # arm only a loop that is keeping its frame rate
            phase, _ = self.link.where()
            return f"the control loop has not finished a frame for {1000 * age:.0f} ms (in {phase})"
        generation = self.link.generation()
        answer = self._ask((ToLoop.ARM, generation), ANSWER_S)
        if answer is None:
            self.link.disarm()  # a late answer arms a generation already past
            return f"the control loop did not answer within {ANSWER_S:g} s"
        return answer

    def disarm(self, reason: str = "disarmed by the user") -> None:
        self.stop(reason)

    def stop(self, reason: str) -> None:
        """Zero speed now, disarm, log why (never waits on the loop)."""
        self._halt()
        self.stops.add(self.t(), reason)
        self._outbox.put((ToLoop.STOP, reason))

    def _halt(self) -> None:
        self.link.disarm()
        if self.sim_arm is not None:
            self.sim_arm.halt()

    def set_preset(self, preset: Preset) -> None:
        if preset.frame_dt_s < MIN_PERIOD_S:
            raise ValueError(f"camera.frame_period_s must stay at least {MIN_PERIOD_S} s")
        t = self.t()
        self.changes += [{"t_s": t, "key": k, "old": a, "new": b}
                         for k, a, b in preset_changes(self.preset, preset)]
        self.preset = preset
        if self.sim_arm is not None:
            self.sim_arm.sim.expiry_s = preset.rig.command_expiry_s
            self.sim_arm.set_events(preset)
        self._outbox.put((ToLoop.PRESET, preset))

    def t(self) -> float:
        return 0.0 if self.t0 is None else time.monotonic() - self.t0

    def _ask(self, msg: tuple, timeout_s: float) -> Any:
        with self._lock:
            self._next_id += 1
            ask = self._next_id
        self._outbox.put((*msg, ask))
        end = time.monotonic() + timeout_s
        with self._asked:
            while ask not in self._replies:
                left = end - time.monotonic()
                if left <= 0 or self._dead:
                    return None
                self._asked.wait(left)
            return self._replies.pop(ask)

    # -- what the page reads ----------------------------------------------------------------------
    def timing(self) -> dict[str, float] | None:
        with self._lock:
            periods = self.periods
        return timing_of(periods, self.preset.frame_dt_s) if len(periods) >= 2 else None

    def snapshot(self) -> np.ndarray:
        with self._lock:
            return np.array(self.rows) if self.rows else np.zeros((0, len(RIG_COLUMNS)))

    def phase(self) -> tuple[str, float]:
        """(the loop's current phase, for how long, s)."""
        phase, since = self.link.where()
        return phase, time.monotonic() - since if since else 0.0

    # -- threads ----------------------------------------------------------------------------------
    def _send(self) -> None:
        """Commands go out from here: a full pipe (a stuck child) never blocks a caller."""
        while True:
            msg = self._outbox.get()
            if msg is None:
                return
            try:
                self._commands.send(msg)
            except (OSError, ValueError):
                pass  # the child is gone: the watchdog says so

    def _read(self) -> None:
        while not self._quit.is_set():
            try:
                if not self._state_in.poll(0.1):
                    continue
                kind, *rest = self._state_in.recv()
            except (EOFError, OSError):
                return
            if kind == FromLoop.STATE:
                self._take(rest[0])
            elif kind == FromLoop.REPLY:
                with self._asked:
                    self._replies[rest[0]] = rest[1]
                    self._asked.notify_all()
            elif kind == FromLoop.READY:
                self._ready.set()
            elif kind == FromLoop.FAILED:
                self._failed = rest[0]

    def _take(self, state: dict) -> None:
        stops: list[Stop] = state["stops"]
        for s in stops:  # the loop's own stops (lost marker, its deadline, an exception, ...)
            self.stops.add(s.t_s, s.reason, wall=s.wall)
        with self._lock:
            self.rows.extend(state["rows"])
            self.periods = state["periods"]
            self.info, self.detection, self.t0 = state["info"], state["detection"], state["t0"]
            if state["frame"] is not None:
                self.frame = state["frame"]

    def _watch(self) -> None:
        """The watchdog: its own thread and clock; stops on a missed period or a dead child."""
        while not self._quit.is_set():
            p = self.preset
            period, margin = p.frame_dt_s, p.rig.deadline_margin_s
            self._quit.wait(min(period / 4.0, 0.01))
            if not self.child.is_alive():
                if not self._dead and not self._closing:
                    self._dead = (f"the control loop's process ended (exit code "
                                  f"{self.child.exitcode})")
                    self.stop(f"watchdog: {self._dead}")
                    with self._asked:
                        self._asked.notify_all()
                continue
            if not self.link.armed:
                continue
            now = time.monotonic()
            age = now - self.link.a[L.BEAT]
            if age > period + margin:
                phase, since = self.link.where()
                self.stop(f"watchdog: the control loop missed its period: no frame for "
                          f"{1000 * age:.0f} ms (frame {1000 * period:.0f} ms + margin "
                          f"{1000 * margin:.0f} ms); it is in {phase} for "
                          f"{1000 * (now - since):.0f} ms")
