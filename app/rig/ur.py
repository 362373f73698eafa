"""``--robot ur:HOST``: a UR arm through ur-rtde (``pip install 'handeye[rig]'``), safely.

World frame of the preset, mm and mm/s, as every rig robot (devices.Robot); to the arm, speedL
with the tool speed in m/s in the robot's base frame (the preset's [arm] base pose maps world to
base), speedStop to stop, getActualTCPPose for the hand.

What keeps a real arm safe beyond the loop's own stops (loop.py, safety.py):

- **Commands expire on the robot.** The first command arms ur-rtde's control-script watchdog
  (``setWatchdog``: the script calls ``rtde_set_watchdog(..., "stop")``) and every frame kicks
  it: when no kick arrives for :attr:`URRobot.expiry_s` (``rig.command_expiry_s``, the expiry
  of every robot's commands, at least two frames) the controller stops the program, and with it the arm, whatever happened to
  this process (killed, hung, unplugged). speedL's ``time`` argument would not do it: ur-rtde's
  script re-issues ``speedl`` with the last speed for ever.
- **A connect deadline.** Before ur-rtde's constructors run (they hold the GIL and some of their
  waits have no timeout), :func:`probe` walks their first steps itself on the dashboard, script
  and RTDE ports with one deadline of ``CONNECT_TIMEOUT_S``: an unreachable host or a port that
  accepts and never answers fails in one line. ur-rtde's own prints during the connect are
  captured (fd 1 and 2) and logged, not shown.
- **Bounded calls.** Every control call runs on a worker thread and is waited for at most
  ``CALL_TIMEOUT_S`` (speedStop waits up to 300 s for the script's answer, disconnect can block
  on a hung controller): the rig never hangs on the arm.
- **A lost connection is a stop, with why.** Each frame checks that both interfaces are
  connected, that the controller's timestamp moved within ``STALE_S`` and that the control
  script runs; otherwise position(), speed() or tick() raises, which the loop turns into a
  stop with that reason. Once lost, only a motion command raises again (so the stop log gets
  one entry per attempt to move, not one per frame); zero speed and kicks are not sent and
  position() gives the last known place. stop() and close() never raise: they say in the
  log what did not reach the arm (the watchdog stops it then).
"""

from __future__ import annotations

import logging
import socket
import struct
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from handeye_core.arm import Arm
from handeye_core.params import Preset

from app.rig.device_calls import BoundedCalls, captured_output

log = logging.getLogger("handeye.rig")

DASHBOARD_PORT, SCRIPT_PORT, RTDE_PORT = 29999, 30003, 30004  # fixed in ur-rtde
CONNECT_TIMEOUT_S = 4.0  # the probe's whole deadline (under a 5 s start, with room to spare)
CALL_TIMEOUT_S = 1.0  # the longest the rig waits on one control call
CLOSE_TIMEOUT_S = 3.0  # disconnect sleeps 0.5 s by itself
STALE_S = 0.5  # no new controller state for this long is a lost connection
RTDE_PROTOCOL = 2
RECEIVE_VARIABLES = ["timestamp", "actual_TCP_pose", "runtime_state", "safety_status_bits"]


def probe(host: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Check, within ``timeout_s`` in all, that a UR controller answers at ``host`` as ur-rtde
    will need: the dashboard's welcome line, the script port, and on RTDE the protocol version,
    the controller version, an output recipe and a first data package. RuntimeError (one line,
    saying which step failed) otherwise."""
    end = time.monotonic() + timeout_s
    step = f"connecting to the dashboard server (port {DASHBOARD_PORT})"

    def left() -> float:
        remaining = end - time.monotonic()
        if remaining <= 0.0:
            raise TimeoutError
        return remaining

    try:
        with socket.create_connection((host, DASHBOARD_PORT), timeout=left()) as s:
            step = f"waiting for the dashboard server's welcome (port {DASHBOARD_PORT})"
            _read_line(s, left)
        step = f"connecting to the script port {SCRIPT_PORT}"
        with socket.create_connection((host, SCRIPT_PORT), timeout=left()):
            pass
        step = f"connecting to RTDE (port {RTDE_PORT})"
        with socket.create_connection((host, RTDE_PORT), timeout=left()) as s:
            step = "RTDE: negotiating the protocol version"
            _send(s, b"V", struct.pack(">H", RTDE_PROTOCOL))
            if _expect(s, b"V", left)[:1] != b"\x01":
                raise RuntimeError(f"ur:{host}: the controller refused RTDE protocol version "
                                   f"{RTDE_PROTOCOL}")
            step = "RTDE: getting the controller version"
            _send(s, b"v")
            _expect(s, b"v", left)
            step = "RTDE: setting up an output recipe"
            _send(s, b"O", struct.pack(">d", 125.0) + b"timestamp")
            if _expect(s, b"O", left)[:1] == b"\x00":
                raise RuntimeError(f"ur:{host}: the controller refused an RTDE output recipe")
            step = "RTDE: starting and waiting for a first data package"
            _send(s, b"S")
            _expect(s, b"S", left)
            _expect(s, b"U", left)
            _send(s, b"P")
    except TimeoutError:
        raise RuntimeError(f"ur:{host}: no answer within {timeout_s:g} s while {step}") from None
    except OSError as exc:
        raise RuntimeError(f"ur:{host}: {step} failed: {exc.strerror or exc}") from None


def _read_line(s: socket.socket, left: Callable[[], float]) -> bytes:
    data = b""
    while b"\n" not in data:
        s.settimeout(left())
        chunk = s.recv(1024)
        if not chunk:
            raise ConnectionError("the connection was closed")
        data += chunk
    return data


def _send(s: socket.socket, kind: bytes, payload: bytes = b"") -> None:
    """One RTDE package: uint16 size (with the 3-byte header), uint8 type, payload."""
    s.sendall(struct.pack(">HB", 3 + len(payload), kind[0]) + payload)


def _recv_exact(s: socket.socket, n: int, left: Callable[[], float]) -> bytes:
    data = b""
    while len(data) < n:
        s.settimeout(left())
        chunk = s.recv(n - len(data))
        if not chunk:
            raise ConnectionError("the connection was closed")
        data += chunk
    return data


def _expect(s: socket.socket, kind: bytes, left: Callable[[], float]) -> bytes:
    """The payload of the next package of this type (text messages and others skipped)."""
    while True:
        size, got = struct.unpack(">HB", _recv_exact(s, 3, left))
        payload = _recv_exact(s, max(size - 3, 0), left)
        if got == kind[0]:
            return payload


class URRobot:
    """A UR arm through ur-rtde's RTDE control and receive interfaces (module docstring).

    ``control`` and ``receive`` replace the two ur-rtde constructors (called with the host);
    when both are given no probe is made and no output captured.
    """

    def __init__(self, host: str, preset: Preset,
                 control: Callable[[str], Any] | None = None,
                 receive: Callable[[str], Any] | None = None,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S):
        self.host = host
        arm = Arm.from_params(preset.arm)
        self.base_R = arm.base_rotation  # base -> world rotation
        self.base_p = arm.base_position_mm  # base origin in the world, mm
        self.acceleration = preset.rig.acceleration_m_s2  # m/s^2
        # the robot-side expiry of every command, s: the rig's one rule (rig.command_expiry_s,
        # which config.py keeps at two frames or more), as the simulated arm honours it
        self.expiry_s = preset.rig.command_expiry_s
        self.calls = BoundedCalls(f"ur-rtde {host}", "the UR")
        self.lost: str | None = None  # why the arm can no longer be commanded
        self.watchdog_armed = False
        self._last_stamp: float | None = None
        self._last_w: np.ndarray | None = None  # the hand's last known place, world mm
        self._fresh_at = time.monotonic()
        if control is not None and receive is not None:
            self.rtde_c, self.rtde_r = control(host), receive(host)
            return
        try:
            import rtde_control
            import rtde_receive
        except ImportError as exc:
            raise RuntimeError("--robot ur:HOST needs ur-rtde: pip install "
                               "'handeye[rig]'") from exc
        try:
            probe(host, connect_timeout_s)
            self.rtde_c = self._construct(lambda: rtde_control.RTDEControlInterface(host))
            try:
                self.rtde_r = self._construct(lambda: rtde_receive.RTDEReceiveInterface(
                    host, variables=RECEIVE_VARIABLES))
            except RuntimeError:
                self._quietly(CLOSE_TIMEOUT_S, self.rtde_c.disconnect)
                raise
        except BaseException:
            self.calls.close()  # no worker thread is left behind by a failed connect
            raise

    def _construct(self, make: Callable[[], Any]) -> Any:
        """A ur-rtde interface, its prints logged; a failure is one RuntimeError line."""
        with captured_output() as said:
            try:
                made, error = make(), None
            except Exception as exc:  # noqa: BLE001 (ur-rtde raises several kinds)
                made, error = None, exc
        for line in said:
            log.info("ur-rtde: %s", line)
        if error is not None:
            text = str(error).strip().splitlines()
            raise RuntimeError(f"ur:{self.host}: {text[0] if text else type(error).__name__}")
        self._fresh_at = time.monotonic()
        return made

    # -- the checks -------------------------------------------------------------------------------
    def _lose(self, why: str) -> RuntimeError:
        if self.lost is None:
            self.lost = f"ur:{self.host}: {why}"
        return RuntimeError(self.lost)

    def _check(self) -> None:
        """Raise (with why) unless the arm can be commanded now."""
        if self.lost is not None:
            raise RuntimeError(self.lost)
        if not (self.rtde_r.isConnected() and self.rtde_c.isConnected()):
            raise self._lose("the connection to the controller was lost")
        stamp = self.rtde_r.getTimestamp()
        now = time.monotonic()
        if stamp != self._last_stamp:
            self._last_stamp, self._fresh_at = stamp, now
        elif now - self._fresh_at > STALE_S:
            raise self._lose(f"no new state from the controller for {now - self._fresh_at:.1f} s")
        if not self.rtde_c.isProgramRunning():
            raise self._lose("the control script is not running on the controller (stopped by "
                             "its watchdog, the pendant or a safety stop): restart the rig")

    def _command(self, fn: Callable[..., Any], *args: Any) -> None:
        """A control call that must succeed, bounded; its refusal or failure loses the arm."""
        try:
            ok = self.calls(CALL_TIMEOUT_S, fn, *args)
        except Exception as exc:  # noqa: BLE001 (any failure to command the arm is a stop)
            raise self._lose(f"{getattr(fn, '__name__', 'a call')} failed: {exc}") from None
        if ok is False:
            self._check()  # the likelier reason first (the script stopped, the link went)
            raise self._lose(f"the controller refused {getattr(fn, '__name__', 'a call')}")

    def _arm_watchdog(self) -> None:
        if not self.watchdog_armed:
            self._command(self.rtde_c.setWatchdog, 1.0 / self.expiry_s)
            self.watchdog_armed = True

    def _quietly(self, timeout_s: float, fn: Callable[..., Any], *args: Any) -> bool:
        """A best-effort call: False (and a warning) when it failed or was refused."""
        name = getattr(fn, "__name__", "a call")
        try:
            ok = self.calls(timeout_s, fn, *args)
        except Exception as exc:  # noqa: BLE001 (stop and close never raise)
            log.warning("ur:%s: %s did not reach the arm (%s); the control script's watchdog "
                        "stops it within %.2f s of the last kick", self.host, name, exc,
                        self.expiry_s)
            return False
        return ok is not False

    # -- devices.Robot ----------------------------------------------------------------------------
    def position(self) -> np.ndarray:
        if self.lost is not None and self._last_w is not None:
            return self._last_w.copy()  # the loss was a stop already (once, not every frame)
        self._check()
        pose = self.rtde_r.getActualTCPPose()  # base frame: x, y, z m, then a rotation vector
        self._last_w = self.base_R @ (1000.0 * np.asarray(pose[:3], dtype=float)) + self.base_p
        return self._last_w.copy()

    def speed(self, v_mm_s: np.ndarray) -> None:
        v = np.asarray(v_mm_s, dtype=float)
        if self.lost is not None and not v.any():
            return  # zero speed to a lost arm: nothing to send, its watchdog has stopped it
        self._check()
        self._arm_watchdog()
        v_base = self.base_R.T @ v / 1000.0
        self._command(self.rtde_c.speedL, [*v_base.tolist(), 0.0, 0.0, 0.0],
                      self.acceleration, 0.0)

    def stop(self) -> None:
        """speedStop when it can reach the arm; never raises (the watchdog is the fallback)."""
        if self.lost is None:
            self._quietly(CALL_TIMEOUT_S, self.rtde_c.speedStop)
        else:
            log.warning("%s: speedStop not sent; the control script's watchdog stops the arm "
                        "within %.2f s of the last kick", self.lost, self.expiry_s)

    def tick(self, elapsed_s: float) -> None:
        """Kick the control script's watchdog (the arm moves on its own clock)."""
        if self.lost is not None:
            return  # reported once as a stop; any motion command raises it again
        self._check()
        self._arm_watchdog()
        self._command(self.rtde_c.kickWatchdog)

    def close(self) -> None:
        """speedStop, stopScript, both disconnects: each bounded, none raises."""
        try:
            if self.lost is None:
                self._quietly(CALL_TIMEOUT_S, self.rtde_c.speedStop)
                self._quietly(CALL_TIMEOUT_S, self.rtde_c.stopScript)
            for interface in (self.rtde_c, self.rtde_r):
                if self.calls.stuck is not None:  # a hung call must not keep the other open
                    self.calls.close()
                    self.calls = BoundedCalls(f"ur-rtde {self.host}", "the UR")
                self._quietly(CLOSE_TIMEOUT_S, interface.disconnect)
        finally:
            self.calls.close()
