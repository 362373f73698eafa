"""``handeye-dashboard serve``: the browser dashboard on a local viser server.

``add_serve_arguments(parser)`` adds --host, --port, --preset and --presets-dir; ``serve(args)``
runs the dashboard until Ctrl-C (or SIGTERM) and stops cleanly. Binds to 127.0.0.1 unless --host
says otherwise, and warns on stderr when the address is not a loopback one.
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import signal
import sys
import threading
from pathlib import Path

from handeye_core import presets as store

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


def add_serve_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the dashboard's options to ``parser``."""
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help=f"address to listen on (default {DEFAULT_HOST}: this machine only)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"port (default {DEFAULT_PORT}; a busy port moves to the next free "
                             "one; 0 picks any)")
    parser.add_argument("--preset", default=store.DEFAULT_PRESET,
                        help="preset to start with: a .toml path, a name in --presets-dir, or a "
                             f"built-in ({', '.join(store.builtin_names())})")
    parser.add_argument("--presets-dir", type=Path, default=None,
                        help="folder of your presets, which the Presets tab lists beside the "
                             "read-only built-ins and saves to (default: "
                             "$XDG_DATA_HOME/handeye/presets, i.e. ~/.local/share/handeye/presets)")


def serve(args: argparse.Namespace) -> int:
    """Run the dashboard until interrupted; returns the exit status."""
    import viser  # imported here so `handeye-dashboard run/validate` start fast

    from app.gui.dashboard import Dashboard

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    presets_dir = Path(args.presets_dir) if args.presets_dir else default_presets_dir()
    try:
        presets_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"handeye-dashboard: cannot create presets folder {presets_dir}: {exc}",
              file=sys.stderr)
        return 2
    for stale in store.remove_stale_temporaries(presets_dir):
        logging.getLogger(__name__).info("removed %s, left by an interrupted save", stale.name)
    try:
        source, preset = store.resolve(args.preset, presets_dir)
    except store.PresetError as exc:
        print("\n".join(exc.problems), file=sys.stderr)
        return 2
    name = source.removeprefix("builtin:")
    name = Path(name).stem if name.endswith(".toml") else name
    if not is_loopback(args.host):
        print(f"handeye-dashboard: WARNING: listening on {args.host}: anyone who can reach this "
              "address can control the dashboard and save presets in "
              f"{presets_dir}.", file=sys.stderr)
    server = viser.ViserServer(host=args.host, port=args.port, label="handeye", verbose=False)
    dashboard = Dashboard(server, preset, name, presets_dir)
    dashboard.start()
    host = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
    print(f"handeye dashboard: http://{host}:{server.get_port()}  (preset {source}; presets "
          f"folder {presets_dir}; Ctrl-C to stop)", flush=True)
    stop = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        print("handeye dashboard: stopping", flush=True)
        dashboard.stop()
        server.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0
