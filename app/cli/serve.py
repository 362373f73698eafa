"""``handeye-dashboard serve``: the browser dashboard on a local viser server.

``add_serve_arguments(parser)`` adds --host, --port, --preset, --presets-dir, --autoplay,
--allow-origin and --workers / --scheduler (the sweep, tune and study panels then run on that Dask
cluster); ``serve(args)`` runs the dashboard until Ctrl-C (or SIGTERM) and stops cleanly. Binds to
127.0.0.1 unless --host says otherwise, and warns on stderr when the address is not a loopback
one. The websocket accepts only the dashboard's own page (app/server/origin.py) and the origins
given with --allow-origin.
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import signal
import socket
import sys
import threading
from contextlib import ExitStack
from pathlib import Path

from handeye_core import presets as store
from handeye_core.files import path_refusal

from app.cli.args import number
from app.server.origin import parse_origin, quiet_handshake_noise, start_server
from app.server.viser_api import require_supported_viser
from app.runtime.cluster import ClusterError, add_cluster_arguments, check_cluster_arguments, \
    open_executor
from app.runtime.paths import default_presets_dir

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080


def is_loopback(host: str) -> bool:
    """True for localhost and loopback addresses (127.0.0.0/8, ::1)."""
    if host in ("localhost", "localhost."):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def bind_problem(host: str) -> str | None:
    """Why the server could not listen on ``host`` (an unknown name, an address not of this
    machine), or None. viser would retry 1000 ports and then hang; this asks the OS once."""
    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except OSError as exc:
        return f"--host {host}: not an address or a known host name ({exc.strerror or exc})"
    family, kind, proto, _, address = infos[0]
    try:
        with socket.socket(family, kind, proto) as sock:
            sock.bind(address)
    except OSError as exc:
        return f"--host {host}: cannot listen on this address ({exc.strerror or exc})"
    return None


def add_serve_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the dashboard's options to ``parser``."""
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help=f"address to listen on (default {DEFAULT_HOST}: this machine only)")
    parser.add_argument("--port", type=number(int, ge=0, le=65535), default=DEFAULT_PORT,
                        help=f"port (default {DEFAULT_PORT}; a busy port moves to the next free "
                             "one; 0 picks any)")
    parser.add_argument("--preset", default=store.DEFAULT_PRESET,
                        help="preset to start with: a .toml path, a name in --presets-dir, or a "
                             f"built-in ({', '.join(store.builtin_names())})")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a key of the start preset by its dotted path, e.g. "
                             "camera.measure=image (repeatable; as run, sweep and tune take it)")
    parser.add_argument("--presets-dir", type=Path, default=None,
                        help="folder of your presets, which the Presets tab lists beside the "
                             "read-only built-ins and saves to (default: "
                             "$XDG_DATA_HOME/handeye/presets, i.e. ~/.local/share/handeye/presets)")
    parser.add_argument("--no-robustness-map", action="store_true",
                        help="do not recompute the live Robustness map after every change (it "
                             "runs in a worker process of its own)")
    parser.add_argument("--no-live-margins", action="store_true",
                        help="do not recompute the live Margins after every change (they run in "
                             "a worker process of their own)")
    parser.add_argument("--no-live-bode", action="store_true",
                        help="do not re-measure the live Bode view after every change (it runs in "
                             "a worker process of its own)")
    parser.add_argument("--autoplay", action="store_true",
                        help="play from the moment the server starts (default: wait, paused at "
                             "t = 0, until the first browser tab connects)")
    parser.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                        help="also accept websockets from pages at this origin, e.g. "
                             "https://robots.example.org when a proxy serves the dashboard "
                             "(repeatable; default: only the dashboard's own address)")
    add_cluster_arguments(parser)  # the sweep, tune and study panels then run on the cluster


def serve(args: argparse.Namespace) -> int:
    """Run the dashboard until interrupted; returns the exit status."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    quiet_handshake_noise()
    for origin in args.allow_origin:
        try:
            parse_origin(origin)
        except ValueError as exc:
            print(f"handeye-dashboard: --allow-origin {exc}", file=sys.stderr)
            return 2
    problem = bind_problem(args.host)
    if problem:
        print(f"handeye-dashboard: {problem}", file=sys.stderr)
        return 2
    try:
        require_supported_viser()
    except RuntimeError as exc:
        print(f"handeye-dashboard: {exc}", file=sys.stderr)
        return 2
    presets_dir = Path(args.presets_dir) if args.presets_dir else default_presets_dir()
    refused = path_refusal("--presets-dir", presets_dir)
    if refused:
        print(f"handeye-dashboard: {refused}", file=sys.stderr)
        return 2
    try:
        presets_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"handeye-dashboard: cannot create presets folder {presets_dir}: {exc}",
              file=sys.stderr)
        return 2
    for stale in store.remove_stale_temporaries(presets_dir):
        logging.getLogger(__name__).info("removed %s, left by an interrupted save", stale.name)
    try:
        over = store.parse_set_args(args.set or [])
        source, preset = store.resolve(args.preset, presets_dir, over)
    except store.PresetError as exc:
        print("\n".join(exc.problems), file=sys.stderr)
        return 2
    name = source.removeprefix("builtin:")
    name = Path(name).stem if name.endswith(".toml") else name
    if args.set:  # the terminal line names what is on screen: the preset and its overrides
        source += " with --set " + " ".join(args.set)
    if not is_loopback(args.host):
        print(f"handeye-dashboard: WARNING: listening on {args.host}: anyone who can reach this "
              "address can control the dashboard and save presets in "
              f"{presets_dir}.", file=sys.stderr)
    problems = check_cluster_arguments(args)
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 2
    with ExitStack() as stack:
        try:
            executor = stack.enter_context(open_executor(getattr(args, "workers", None),
                                                         getattr(args, "scheduler", None)))
        except ClusterError as exc:
            print(f"handeye-dashboard: {exc}", file=sys.stderr)
            return 2
        if executor is not None:
            print(f"handeye dashboard: sweeps, tunes and studies run on {executor.description}",
                  flush=True)
        return _serve(args, preset, name, source, presets_dir, executor)


def _ready_line(prep) -> str:
    """The terminal's line once the first run's kernel is compiled (or could not be)."""
    state = prep.state()
    if state.phase == "failed":
        return f"handeye dashboard: could not prepare the simulation: {state.error}"
    how = "compiled, first run only" if state.compiling else "loaded from the cache"
    return f"handeye dashboard: ready (simulation {how}, {state.elapsed_s:.1f} s)"


def _serve(args: argparse.Namespace, preset, name: str, source: str, presets_dir: Path,
           executor) -> int:
    server = start_server(args.host, args.port, args.allow_origin, label="handeye",
                          verbose=False)
    stop = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    dashboard = None
    # Everything after the server started is inside the try: a Ctrl-C at any moment, even right
    # after the URL line (a user quick on the keys, or a script waiting for that line), stops
    # the dashboard and the server cleanly.
    try:
        # The address first, as soon as the server listens: the browser's page load (a second
        # or more) then overlaps the imports and the building of the dashboard, which a tab
        # that connects meanwhile receives as it is built (its first-tab Play included: viser
        # calls a connect callback for the tabs already there).
        host = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
        print(f"handeye dashboard: http://{host}:{server.get_port()}  (preset {source}; presets "
              f"folder {presets_dir}; Ctrl-C to stop)", flush=True)
        from app.gui.dashboard import Dashboard  # here, so `run` and `validate` start fast

        dashboard = Dashboard(server, preset, name, presets_dir,
                              autoplay=getattr(args, "autoplay", False), executor=executor,
                              live_robustness=not getattr(args, "no_robustness_map", False),
                              live_margins=not getattr(args, "no_live_margins", False),
                              live_bode=not getattr(args, "no_live_bode", False),
                              prepare_rest=True, defer_first_load=True)
        dashboard.start()
        prep = dashboard.preparation
        prep.when_ready(lambda: print(_ready_line(prep), flush=True))
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        print("handeye dashboard: stopping", flush=True)
        if dashboard is not None:
            dashboard.stop()
        server.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0
