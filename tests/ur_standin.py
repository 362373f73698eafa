"""A loopback stand-in of a UR controller, for the tests only (nothing here ships).

It speaks what the real ``ur-rtde`` client needs of a CB3 controller, on the controller's own
ports (ur-rtde's interfaces take no port: RTDE is always 30004):

- **RTDE, port 30004**, from UR's published "Real-Time Data Exchange (RTDE) Guide": packages of
  a big-endian header (uint16 size including the header, uint8 type) and a payload; request
  protocol version (V), get controller version (v), setup outputs (O: frequency, then names;
  answered with the recipe id and the types, NOT_FOUND for an unknown name), setup inputs (I:
  answered with the recipe id and the types, IN_USE for a field another client holds), start (S),
  pause (P), data packages (U) both ways. Output packages go out at the controller's 125 Hz (or
  the recipe's lower frequency).
- **Dashboard, port 29999**: the welcome line, then one answer line per command line
  (PolyscopeVersion, robotmode, safetystatus, programState, running, stop, play, quit, ...).
- **Script, ports 30002 and 30003** (ur-rtde's control interface uploads to 30003): a program
  ``def name(): ... end`` received there starts running, as the controller's secondary interface
  does.
- **The uploaded control script**, emulated from what ur-rtde's ``rtde_control.script`` does with
  the registers: its main loop reads the command from input_int_register_0 once per controller
  cycle and answers on output_int_register_0 (1 ready, 2 done with a command); speedL (10) sets
  the tool speed its speed thread holds (``speedl`` re-issued for ever, so the speedL ``time``
  does not end it), speedStop (15) decelerates to rest, setWatchdog (35) arms
  ``rtde_set_watchdog("input_int_register_0", f, "stop")``: when that input is not updated at f,
  the program stops (and a stopped program commands zero speed); stopScript (255) ends it.
  The register offset is read from the uploaded script.
- The tool pose integrates the tool speed (base frame, m and rad), and is what
  ``actual_TCP_pose`` reports.
- :meth:`URStandin.drop` closes every socket and stops listening (the controller went away);
  :meth:`URStandin.mute` stops reading and writing but keeps the sockets (a hung controller).
"""

from __future__ import annotations

import math
import re
import selectors
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

HOST = "127.0.0.1"
RTDE_PORT = 30004
DASHBOARD_PORT = 29999
SCRIPT_PORTS = (30002, 30003)
PORTS = (DASHBOARD_PORT, *SCRIPT_PORTS, RTDE_PORT)
RATE_HZ = 125.0  # a CB3 controller's cycle
VERSION = (3, 15, 7, 106331)  # PolyScope 3.15: CB3, so ur-rtde runs at 125 Hz
STOP_DECEL_M_S2 = 10.0  # a stopped program brings the tool to rest this fast

# RTDE package types (the guide's table), as their ASCII letters
PKG_VERSION, PKG_URCONTROL, PKG_TEXT, PKG_DATA = b"V"[0], b"v"[0], b"M"[0], b"U"[0]
PKG_OUTPUTS, PKG_INPUTS, PKG_START, PKG_PAUSE = b"O"[0], b"I"[0], b"S"[0], b"P"[0]

# struct codes of the guide's data types (big-endian)
FORMATS = {"BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i",
           "DOUBLE": "d", "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i",
           "VECTOR6UINT32": "6I"}

# controller outputs (the guide's field list, the ones ur-rtde's interfaces ask for)
OUTPUTS = {
    "timestamp": "DOUBLE", "actual_execution_time": "DOUBLE", "speed_scaling": "DOUBLE",
    "target_speed_fraction": "DOUBLE", "actual_momentum": "DOUBLE",
    "actual_main_voltage": "DOUBLE", "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE", "standard_analog_input0": "DOUBLE",
    "standard_analog_input1": "DOUBLE", "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE", "payload": "DOUBLE",
    "robot_mode": "INT32", "safety_mode": "INT32", "joint_mode": "VECTOR6INT32",
    "runtime_state": "UINT32", "robot_status_bits": "UINT32", "safety_status_bits": "UINT32",
    "actual_digital_input_bits": "UINT64", "actual_digital_output_bits": "UINT64",
    "actual_tool_accelerometer": "VECTOR3D", "payload_cog": "VECTOR3D",
    **{name: "VECTOR6D" for name in (
        "target_q", "target_qd", "target_qdd", "target_current", "target_moment", "actual_q",
        "actual_qd", "actual_current", "joint_control_output", "actual_TCP_pose",
        "actual_TCP_speed", "actual_TCP_force", "target_TCP_pose", "target_TCP_speed",
        "joint_temperatures", "actual_joint_voltage", "payload_inertia")},
}
OUT_INT = re.compile(r"output_int_register_(\d+)$")
OUT_DOUBLE = re.compile(r"output_double_register_(\d+)$")
IN_INT = re.compile(r"input_int_register_(\d+)$")
IN_DOUBLE = re.compile(r"input_double_register_(\d+)$")
INPUTS = {"external_force_torque": "VECTOR6D", "speed_slider_mask": "UINT32",
          "speed_slider_fraction": "DOUBLE", "standard_digital_output_mask": "UINT8",
          "standard_digital_output": "UINT8"}

# the runtime_state values (the guide) and the control script's registers protocol
STOPPED, PLAYING = 1, 2
READY, DONE = 1, 2  # output_int_register_0 as the control script writes it
SPEEDL, SPEED_STOP, SET_WATCHDOG, STOP_SCRIPT = 10, 15, 35, 255
REALTIME = {24, 11, 9, 10, 6, 25, 26, 27, 38, 58}  # processed every cycle, answered "ready"


def output_type(name: str) -> str:
    if OUT_INT.match(name):
        return "INT32"
    if OUT_DOUBLE.match(name):
        return "DOUBLE"
    return OUTPUTS.get(name, "NOT_FOUND")


def input_type(name: str) -> str:
    if IN_INT.match(name):
        return "INT32"
    if IN_DOUBLE.match(name):
        return "DOUBLE"
    return INPUTS.get(name, "NOT_FOUND")


def package(kind: int, payload: bytes = b"") -> bytes:
    """One RTDE package: the guide's header (uint16 size with the header, uint8 type)."""
    return struct.pack(">HB", 3 + len(payload), kind) + payload


class _Client:
    """One accepted connection and what it has set up."""

    def __init__(self, sock: socket.socket, port: int):
        self.sock, self.port = sock, port
        self.inbuf, self.outbuf = bytearray(), bytearray()
        self.outputs: list[str] = []
        self.output_every = 1  # send an output package every this many cycles
        self.inputs: dict[int, tuple[list[str], str]] = {}  # recipe id: names, struct format
        self.started = False
        self.protocol = 0


class URStandin:
    """The loopback controller (module docstring). Use as a context manager; state is read
    under :attr:`lock`."""

    def __init__(self, host: str = HOST, rate_hz: float = RATE_HZ,
                 version: tuple[int, int, int, int] = VERSION,
                 pose: tuple[float, ...] = (0.3, -0.1, 0.4, 0.0, math.pi, 0.0)):
        self.host, self.period, self.version = host, 1.0 / rate_hz, version
        self.lock = threading.RLock()
        self.pose = np.array(pose, dtype=float)  # the tool in the base frame: m, rotation vector
        self.speed = np.zeros(6)  # tool speed now (m/s, rad/s)
        self.target = np.zeros(6)  # what the script's speed thread holds
        self.accel = STOP_DECEL_M_S2
        self.running = False  # the control program
        self.executing = False
        self.new_package = False
        self.reg_offset = 0
        self.in_int: dict[int, int] = {}
        self.in_double: dict[int, float] = {}
        self.out_int: dict[int, int] = {}
        self.out_double: dict[int, float] = {}
        self.updated: dict[str, float] = {}  # input field: when a client last wrote it
        self.fresh: set[int] = set()  # int registers written since the script last read them
        self.holder: dict[str, _Client] = {}  # input field: the client that set it up
        self.watchdog: tuple[str, float] | None = None  # input field, min frequency (Hz)
        self.events: deque[tuple[float, str]] = deque(maxlen=20000)  # (t, what) for the tests
        self.scripts: list[str] = []
        self.dashboard: list[str] = []
        self.muted = False
        self._dropping = False
        self._listeners: list[socket.socket] = []
        self._clients: list[_Client] = []
        self._sel = selectors.DefaultSelector()
        self._quit = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = time.monotonic()

    # -- life -------------------------------------------------------------------------------------
    def start(self) -> URStandin:
        """Listen on every port (OSError when one is taken: nothing is left open then)."""
        try:
            for port in PORTS:
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self._listeners.append(s)
                s.bind((self.host, port))
                s.listen(8)
                s.setblocking(False)
                self._sel.register(s, selectors.EVENT_READ, ("listen", port))
        except OSError:
            self._close_all()
            raise
        self._thread = threading.Thread(target=self._run, name="ur-standin", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._quit.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._close_all()

    def __enter__(self) -> URStandin:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def drop(self) -> None:
        """The controller goes away: every connection closed, nothing listening any more."""
        self._dropping = True

    def mute(self) -> None:
        """The controller hangs: nothing read or written any more, the sockets stay open."""
        self.muted = True

    # -- for the tests ----------------------------------------------------------------------------
    def t(self) -> float:
        return time.monotonic() - self.t0

    def state(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The tool pose (m, rotation vector), its speed, and whether the program runs."""
        with self.lock:
            return self.pose.copy(), self.speed.copy(), self.running

    def seen(self, what: str) -> list[float]:
        """When an event (``speedL``, ``speedStop``, ``setWatchdog``, ``watchdog stop`` ...)
        happened, stand-in time."""
        with self.lock:
            return [t for t, e in self.events if e == what]

    def wait(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Poll ``condition`` (under the lock) until it holds or the timeout passes."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self.lock:
                if condition():
                    return True
            time.sleep(0.005)
        with self.lock:
            return condition()

    # -- the loop ---------------------------------------------------------------------------------
    def _run(self) -> None:
        next_t = time.monotonic()
        last = next_t
        cycle = 0
        while not self._quit.is_set():
            if self._dropping:
                self._close_all()
                return
            timeout = max(next_t - time.monotonic(), 0.0)
            for key, mask in self._sel.select(timeout):
                if self.muted:
                    break
                kind = key.data[0]
                if kind == "listen":
                    self._accept(key.fileobj, key.data[1])
                elif mask & selectors.EVENT_READ:
                    self._read(key.data[1])
                if kind == "client" and mask & selectors.EVENT_WRITE:
                    self._flush(key.data[1])
            now = time.monotonic()
            if now >= next_t:
                with self.lock:
                    self._cycle(min(now - last, 0.1))
                last = now
                cycle += 1
                if not self.muted:
                    self._send_outputs(cycle)
                next_t += self.period
                if next_t < now - 0.1:
                    next_t = now  # far behind (a loaded machine): do not race
            if self.muted:
                time.sleep(0.005)

    def _close_all(self) -> None:
        for c in self._clients:
            self._forget(c)
        for s in self._listeners:
            try:
                self._sel.unregister(s)
            except (KeyError, ValueError):
                pass
            s.close()
        self._listeners = []

    def _accept(self, listener: socket.socket, port: int) -> None:
        try:
            sock, _ = listener.accept()
        except BlockingIOError:
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        c = _Client(sock, port)
        self._clients.append(c)
        self._sel.register(sock, selectors.EVENT_READ, ("client", c))
        with self.lock:
            self.events.append((self.t(), f"connect {port}"))
        if port == DASHBOARD_PORT:
            self._write(c, b"Connected: Universal Robots Dashboard Server\n")

    def _forget(self, c: _Client) -> None:
        if c in self._clients:
            self._clients.remove(c)
        try:
            self._sel.unregister(c.sock)
        except (KeyError, ValueError):
            pass
        c.sock.close()
        with self.lock:
            for name in [n for n, holder in self.holder.items() if holder is c]:
                del self.holder[name]

    def _write(self, c: _Client, data: bytes) -> None:
        c.outbuf += data
        self._flush(c)

    def _flush(self, c: _Client) -> None:
        try:
            n = c.sock.send(c.outbuf)
            del c.outbuf[:n]
        except BlockingIOError:
            pass
        except OSError:
            self._forget(c)
            return
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if c.outbuf else 0)
        try:
            self._sel.modify(c.sock, events, ("client", c))
        except (KeyError, ValueError):
            pass

    def _read(self, c: _Client) -> None:
        try:
            data = c.sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            if c.port in SCRIPT_PORTS and c.inbuf:
                self._program(c.inbuf.decode(errors="replace"))
            self._forget(c)
            return
        c.inbuf += data
        if c.port == RTDE_PORT:
            self._rtde(c)
        elif c.port == DASHBOARD_PORT:
            while b"\n" in c.inbuf:
                line, _, rest = c.inbuf.partition(b"\n")
                c.inbuf = bytearray(rest)
                self._dashboard(c, line.decode(errors="replace").strip())
        else:
            text = c.inbuf.decode(errors="replace")
            if re.match(r"\s*def \w+\(\):", text) and re.search(r"\nend\s*$", text):
                c.inbuf.clear()
                self._program(text)

    # -- RTDE -------------------------------------------------------------------------------------
    def _rtde(self, c: _Client) -> None:
        while len(c.inbuf) >= 3:
            size, kind = struct.unpack_from(">HB", c.inbuf)
            if size < 3 or len(c.inbuf) < size:
                return
            payload = bytes(c.inbuf[3:size])
            del c.inbuf[:size]
            self._rtde_package(c, kind, payload)

    def _rtde_package(self, c: _Client, kind: int, payload: bytes) -> None:
        if kind == PKG_VERSION:
            (c.protocol,) = struct.unpack(">H", payload[:2])
            self._write(c, package(PKG_VERSION, struct.pack(">B", c.protocol in (1, 2))))
        elif kind == PKG_URCONTROL:
            self._write(c, package(PKG_URCONTROL, struct.pack(">4I", *self.version)))
        elif kind == PKG_OUTPUTS:
            if c.protocol == 2:
                (freq,) = struct.unpack(">d", payload[:8])
                names_raw = payload[8:]
            else:
                freq, names_raw = 1.0 / self.period, payload
            names = [n for n in names_raw.decode().split(",") if n]
            types = [output_type(n) for n in names]
            ok = "NOT_FOUND" not in types and 0 < freq <= 1.0 / self.period + 1e-9
            if ok:
                c.outputs = names
                c.output_every = max(1, round(1.0 / (self.period * freq)))
            self._write(c, package(PKG_OUTPUTS, bytes([1 if ok else 0]) + ",".join(types).encode()))
        elif kind == PKG_INPUTS:
            names = [n for n in payload.decode().split(",") if n]
            with self.lock:
                types = [("IN_USE" if self.holder.get(n, c) is not c else input_type(n))
                         for n in names]
                ok = not {"NOT_FOUND", "IN_USE"} & set(types)
                rid = 0
                if ok:
                    rid = len(c.inputs) + 1
                    c.inputs[rid] = (names, ">" + "".join(FORMATS[t] for t in types))
                    for n in names:
                        self.holder[n] = c
            self._write(c, package(PKG_INPUTS, bytes([rid]) + ",".join(types).encode()))
        elif kind == PKG_START:
            c.started = bool(c.outputs or c.inputs)
            self._write(c, package(PKG_START, bytes([c.started])))
        elif kind == PKG_PAUSE:
            c.started = False
            self._write(c, package(PKG_PAUSE, b"\x01"))
        elif kind == PKG_DATA and c.started and payload and payload[0] in c.inputs:
            names, fmt = c.inputs[payload[0]]
            try:
                values = struct.unpack(fmt, payload[1:])
            except struct.error:
                return  # a package that does not match its recipe is dropped
            with self.lock:
                self._write_inputs(names, fmt, values)

    def _write_inputs(self, names: list[str], fmt: str, values: tuple) -> None:
        now, i = self.t(), 0
        for name, code in zip(names, re.findall(r"\d?[a-zA-Z?]", fmt[1:])):
            n = int(code[0]) if code[0].isdigit() else 1
            value = values[i:i + n]
            i += n
            if m := IN_INT.match(name):
                self.in_int[int(m.group(1))] = int(value[0])
                self.fresh.add(int(m.group(1)))
                self.events.append((now, f"update {name}"))
            elif m := IN_DOUBLE.match(name):
                self.in_double[int(m.group(1))] = float(value[0])
            self.updated[name] = now

    def _send_outputs(self, cycle: int) -> None:
        with self.lock:
            packages = [(c, package(PKG_DATA, b"\x01" + self._pack(c.outputs)))
                        for c in list(self._clients)
                        if c.port == RTDE_PORT and c.started and c.outputs
                        and cycle % c.output_every == 0]
        for c, data in packages:
            self._write(c, data)

    def _pack(self, names: list[str]) -> bytes:
        out = b""
        for name in names:
            kind = output_type(name)
            value = self._value(name, kind)
            out += struct.pack(">" + FORMATS[kind], *np.atleast_1d(value).tolist())
        return out

    def _value(self, name: str, kind: str):
        if m := OUT_INT.match(name):
            return self.out_int.get(int(m.group(1)), 0)
        if m := OUT_DOUBLE.match(name):
            return self.out_double.get(int(m.group(1)), 0.0)
        values = {
            "timestamp": self.t(),
            "actual_TCP_pose": self.pose, "target_TCP_pose": self.pose,
            "actual_TCP_speed": self.speed, "target_TCP_speed": self.target,
            "runtime_state": PLAYING if self.running else STOPPED,
            "robot_mode": 7,  # RUNNING
            "safety_mode": 1,  # NORMAL
            "robot_status_bits": 1 | (2 if self.running else 0),  # power on, program running
            "safety_status_bits": 1,  # normal mode
            "speed_scaling": 1.0, "target_speed_fraction": 1.0,
            "actual_main_voltage": 48.0, "actual_robot_voltage": 48.0,
        }
        if name in values:
            return values[name]
        size = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}.get(kind, 1)
        return [0] * size if kind in ("VECTOR6INT32", "VECTOR6UINT32", "UINT32", "UINT64",
                                      "INT32", "UINT8", "BOOL") else [0.0] * size

    # -- the dashboard server ---------------------------------------------------------------------
    def _dashboard(self, c: _Client, line: str) -> None:
        with self.lock:
            self.dashboard.append(line)
            version = ".".join(map(str, self.version))
            state = "PLAYING" if self.running else "STOPPED"
            cmd = line.lower()
            if cmd == "polyscopeversion":
                answer = f"URSoftware {version} (Jul 01 2021)"
            elif cmd == "robotmode":
                answer = "Robotmode: RUNNING"
            elif cmd == "safetystatus":
                answer = "Safetystatus: NORMAL"
            elif cmd == "safetymode":
                answer = "Safetymode: NORMAL"
            elif cmd == "programstate":
                answer = f"{state} rtde_control"
            elif cmd == "running":
                answer = f"Program running: {str(self.running).lower()}"
            elif cmd == "is in remote control":
                answer = "true"
            elif cmd == "get serial number":
                answer = "20185500000"
            elif cmd == "stop":
                if self.running:
                    self._stop_program("dashboard stop")
                    answer = "Stopped"
                else:
                    answer = "Failed to execute: stop"
            elif cmd == "play":
                answer = "Failed to execute: play"  # no program is loaded on the pendant
            elif cmd == "pause":
                answer = "Failed to execute: pause"
            elif cmd == "quit":
                self._write(c, b"Disconnected\n")
                self._forget(c)
                return
            else:
                answer = f"could not understand: '{line}'"
        self._write(c, answer.encode() + b"\n")

    # -- the control program ----------------------------------------------------------------------
    def _program(self, text: str) -> None:
        """A program arrived on a script port: it replaces the one running and starts."""
        with self.lock:
            self.scripts.append(text)
            m = re.search(r"global reg_offset_int = (\d+)", text)
            self.reg_offset = int(m.group(1)) if m else 0
            self.running, self.executing, self.watchdog = True, False, None
            self.target[:] = 0.0
            self.out_int[self.reg_offset] = READY  # the main loop's first signal_ready()
            self.events.append((self.t(), "program started"))

    def _stop_program(self, why: str) -> None:
        self.running, self.watchdog = False, None  # every watchdog goes with the program
        self.target[:] = 0.0
        self.accel = STOP_DECEL_M_S2
        self.events.append((self.t(), why))

    def _cycle(self, dt: float) -> None:
        """One controller cycle: the watchdog, one pass of the script's main loop, motion."""
        if self.running and self.watchdog is not None:
            field, min_hz = self.watchdog
            if self.t() - self.updated.get(field, -math.inf) > 1.0 / min_hz:
                self._stop_program("watchdog stop")
        if self.running:
            off = self.reg_offset
            cmd = self.in_int.get(off, 0)
            self.new_package = off in self.fresh
            self.fresh.discard(off)
            if cmd in REALTIME:
                self._process(cmd)
                self.out_int[off] = READY
            elif cmd == 0:
                self.executing = False
                self.out_int[off] = READY
            elif not self.executing:
                self.executing = True
                if self._process(cmd):
                    self.out_int[off] = DONE
        self._move(dt)

    def _process(self, cmd: int) -> bool:
        """The script's process_cmd for what the rig uses; False when the program ends."""
        off = self.reg_offset
        d = [self.in_double.get(off + i, 0.0) for i in range(8)]
        if cmd == SPEEDL:
            self.target[:] = d[:6]
            self.accel = d[6]
            if self.new_package:  # the script runs it every cycle; a new one is an event
                self.events.append((self.t(), "speedL"))
        elif cmd == SPEED_STOP:
            self.target[:] = 0.0
            self.accel = d[0]
            self.events.append((self.t(), "speedStop"))
        elif cmd == SET_WATCHDOG:
            self.watchdog = (f"input_int_register_{off}", d[0])
            self.events.append((self.t(), "setWatchdog"))
        elif cmd == STOP_SCRIPT:
            self._stop_program("stopScript")
            return False
        else:
            self.events.append((self.t(), f"command {cmd} (not emulated)"))
        return True

    def _move(self, dt: float) -> None:
        """The tool speed approaches the target at the acceleration; the pose integrates it."""
        step = self.target - self.speed
        norm = float(np.linalg.norm(step[:3])) or float(np.linalg.norm(step[3:]))
        room = max(self.accel, 1e-6) * dt
        if norm > room:
            step *= room / norm
        self.speed += step
        self.pose[:3] += self.speed[:3] * dt
        rot = Rotation.from_rotvec(self.speed[3:] * dt) * Rotation.from_rotvec(self.pose[3:])
        self.pose[3:] = rot.as_rotvec()


class StandinProcess:
    """The stand-in in a child process, driven over a pipe.

    ur-rtde's constructors hold the GIL for their whole handshake, so a stand-in thread in the
    test's own process could never answer them: the controller lives in a process of its own.
    """

    def __init__(self, pose: tuple[float, ...] | None = None, rate_hz: float = RATE_HZ):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, pose, rate_hz), daemon=True)
        self._proc.start()
        if not self._conn.poll(20.0):
            self.close()
            raise OSError("the UR stand-in did not start within 20 s")
        ok, why = self._conn.recv()
        if not ok:
            self.close()
            raise OSError(why)

    def _ask(self, *request):
        self._conn.send(request)
        if not self._conn.poll(10.0):
            raise TimeoutError(f"the UR stand-in did not answer {request[0]!r} within 10 s")
        return self._conn.recv()

    def state(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The tool pose (m, rotation vector), its speed, and whether the program runs."""
        return self._ask("state")

    def seen(self, what: str) -> list[float]:
        """Stand-in times of an event (``speedL``, ``speedStop``, ``watchdog stop`` ...)."""
        return self._ask("seen", what)

    def t(self) -> float:
        return self._ask("t")

    def dashboard(self) -> list[str]:
        return self._ask("dashboard")

    def scripts(self) -> list[str]:
        return self._ask("scripts")

    def drop(self) -> None:
        self._ask("drop")

    def mute(self) -> None:
        self._ask("mute")

    def wait(self, condition: Callable[[StandinProcess], bool], timeout_s: float) -> bool:
        """Poll ``condition(self)`` until it holds or the timeout passes (bounded)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if condition(self):
                return True
            time.sleep(0.01)
        return condition(self)

    def close(self) -> None:
        try:
            if self._proc.is_alive():
                self._conn.send(("close",))
        except OSError:
            pass
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout=5.0)
        self._conn.close()

    def __enter__(self) -> StandinProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _serve(conn, pose: tuple[float, ...] | None, rate_hz: float) -> None:
    """The child: run a URStandin and answer the parent's requests until told to close."""
    standin = URStandin(rate_hz=rate_hz) if pose is None else URStandin(rate_hz=rate_hz, pose=pose)
    try:
        standin.start()
    except OSError as exc:
        conn.send((False, f"cannot listen on {HOST} ports {PORTS}: {exc}"))
        return
    conn.send((True, ""))
    try:
        while True:
            if not conn.poll(1.0):
                continue
            request = conn.recv()
            kind = request[0]
            if kind == "close":
                break
            if kind == "state":
                conn.send(standin.state())
            elif kind == "seen":
                conn.send(standin.seen(request[1]))
            elif kind == "t":
                conn.send(standin.t())
            elif kind == "dashboard":
                with standin.lock:
                    conn.send(list(standin.dashboard))
            elif kind == "scripts":
                with standin.lock:
                    conn.send(list(standin.scripts))
            elif kind == "drop":
                standin.drop()
                conn.send(None)
            elif kind == "mute":
                standin.mute()
                conn.send(None)
    except (EOFError, OSError):
        pass  # the parent went away
    finally:
        standin.close()
