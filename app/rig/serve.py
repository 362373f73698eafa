"""``handeye-dashboard rig --preset P --camera SOURCE --robot SPEC``: the rig's dashboard.

Checks the robot (``sim`` or ``ur:HOST``) and camera (``sim``, a device index, a video file, an
image pattern or a folder) arguments, starts the control loop (loop.py) in a process of its own
(proc.py), disarmed, with the watchdog and, for ``--robot sim``, the simulated arm in this
process, and serves the rig page (page.py) on 127.0.0.1 unless --host says otherwise. Ctrl-C (or
SIGTERM) stops the arm, with that reason, before anything else closes.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from handeye_core import presets as store
from handeye_core.files import check_output_folder

from app.cli.args import cut_words, number
from app.cli.scaffold import overrides, resolve_preset
from app.cli.serve import DEFAULT_HOST, DEFAULT_PORT, bind_problem, is_loopback
from app.rig.config import rig_preset
from app.rig.devices import check_specs
from app.rig.proc import RigProcess
from app.runtime.paths import default_presets_dir
from app.server.viser_api import require_supported_viser

REDRAW_S = 1.0 / 15.0  # page redraw period


def add_rig_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default=store.DEFAULT_PRESET,
                        help="the preset whose controller, marker, target and [rig] limits are "
                             "used (a .toml path, a name in --presets-dir, or a built-in)")
    parser.add_argument("--presets-dir", type=Path, default=None, help="folder of your presets")
    parser.add_argument("--camera", default="sim",
                        help="sim (the renderer, seeing the robot), mujoco (MuJoCo's rendering "
                             "of the UR5, needs handeye[mujoco] and MUJOCO_GL), a device index "
                             "(0), a video file, an image pattern (frames/%%04d.png) or a folder "
                             "of images")
    parser.add_argument("--robot", default="sim",
                        help="sim, mujoco (the dynamic UR5, needs handeye[mujoco]) or ur:HOST "
                             "(needs handeye[rig])")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a preset key (repeatable), e.g. camera.frame_period_s=0.04")
    parser.add_argument("--host", default=DEFAULT_HOST, help="address to listen on")
    parser.add_argument("--port", type=number(int, ge=0, le=65535), default=DEFAULT_PORT)
    parser.add_argument("--record-dir", type=Path, default=Path("rig-recordings"),
                        help="where Record writes (default ./rig-recordings)")


def cmd_rig(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # PyOpenGL's notices (MuJoCo's GL)
    problem = bind_problem(args.host)
    if problem:
        print(f"handeye-dashboard: {problem}", file=sys.stderr)
        return 2
    if not is_loopback(args.host):
        print(f"handeye-dashboard: WARNING: listening on {args.host}: anyone who can reach this "
              "address can arm the robot and move it.", file=sys.stderr)
    if args.presets_dir is None:
        args.presets_dir = default_presets_dir()
    source, preset = resolve_preset(args)  # --preset with its --set overrides, as every command
    name = Path(source.removeprefix("builtin:")).stem
    try:
        require_supported_viser()  # before the arm's process starts
        check_specs(args.camera, args.robot, preset)
        check_output_folder("--record-dir", args.record_dir)  # Record must not fail later
        _, base = resolve_preset(args, over={})
        preset, notes = rig_preset(preset, base, set(overrides(args)), args.robot)
        for note in notes:
            print(f"handeye rig: {note}", flush=True)
        print(f"handeye rig: camera {cut_words(args.camera)}, robot {cut_words(args.robot)}"
              f"{' (simulated in this process)' if args.robot in ('sim', 'mujoco') else ''}; "
              f"the control loop runs in its own process, the watchdog here", flush=True)
        loop = RigProcess(preset, args.camera, args.robot)
        loop.start()  # the devices open in the loop's process: a failure is one line here
    except (ValueError, RuntimeError, OSError) as exc:
        # one line naming every key of a preset the rig refuses; only echoed words are cut
        print(f"handeye-dashboard: {cut_words(str(exc))}", file=sys.stderr)
        return 2
    return serve_rig(loop, preset, name, args.host, args.port, args.record_dir)


def serve_rig(loop: RigProcess, preset, name: str, host: str, port: int, record_dir: Path,
              stop: threading.Event | None = None) -> int:
    """Serve the rig page until Ctrl-C, SIGTERM or ``stop``; the arm is stopped first."""
    from app.rig.page import RigPage
    from app.server.origin import start_server

    stop = stop or threading.Event()
    signalled: list[str] = []  # the stop's reason when a signal asked for it

    def on_sigterm(*_: object) -> None:
        signalled.append("SIGTERM")
        stop.set()

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, on_sigterm)
    server = start_server(host, port, (), label="handeye rig", verbose=False)
    page = None
    reason = "the rig was shut down"
    try:
        page = RigPage(server, loop, preset, name, record_dir)
        print(f"handeye rig: http://{host}:{server.get_port()} (disarmed: press Arm to move)",
              flush=True)
        while not stop.wait(REDRAW_S):
            page.update()
        if signalled:
            reason = signalled[0]
    except KeyboardInterrupt:
        reason = "Ctrl-C"
    except Exception as exc:
        reason = f"exception in the rig page: {type(exc).__name__}: {exc}"
        raise
    finally:
        loop.close(reason)  # zero speed before the page goes
        if page is not None:
            page.stop_recording()
        server.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        time.sleep(0)
    return 0
