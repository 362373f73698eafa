"""Sweeps, tunes and studies on Dask: ``--workers N`` (a LocalCluster) or ``--scheduler ADDRESS``.

The core's chunked executor (:mod:`handeye_core.execution`) runs chunks of members on anything
with the small :class:`~handeye_core.execution.Executor` interface; :class:`DaskExecutor` is that
interface over a ``distributed.Client``. Dask lives here, in the app, and is imported only when a
cluster is asked for, so handeye_core (and a plain install) never needs it.

- ``--workers N`` starts a ``distributed.LocalCluster`` of N worker processes, one thread each,
  with ``NUMBA_NUM_THREADS=1`` (``WORKER_ENV``), without its web dashboard (no port to collide
  with), closed when the command ends.
- ``--scheduler tcp://HOST:PORT`` connects to a running scheduler (see docs/dask.md: by hand, or
  SLURM through dask-jobqueue). It is probed first (:func:`_probe`), with deadlines: nothing
  listening (refused, unresolved, no answer within CONNECT_TIMEOUT_S) is told from a service that
  is not a Dask scheduler (no Dask handshake within HANDSHAKE_TIMEOUT_S; an HTTP server named as
  such), each in one line (:class:`ClusterError`), and the command exits 2. Ctrl-C (the CLI's
  flag, ``interrupted``) stops the connection at once.
- Every worker must run the same handeye_core source as this process (a digest of it is compared),
  because "the same CSV everywhere" holds only for the same model code.

One thread per task. The batch engine runs a big batch on numba's thread pool (``prange``), by
default one thread per core. Inside a worker that would be one pool per worker process: N workers
on N cores ran N x N threads, and 2 workers on this 2-core machine were slower than 1 (0.89x). Dask
spreads the work here, so every task runs the kernel on one thread: the LocalCluster's workers
start with ``NUMBA_NUM_THREADS=1`` (no idle pool), and each task also sets numba's thread count
to 1 for its own thread (:func:`run_on_one_thread`), so workers started by hand without the
variable behave the same. A worker's ``--nthreads`` is then the cores it uses, and ``slots`` (the
connected worker threads) is the parallelism the chunk sizes are planned for.

A worker that dies mid-job loses nothing: the scheduler re-runs its tasks on the others (Dask's
own retry of a lost worker's tasks). A scheduler that dies, or no worker left for NO_WORKERS_S,
is :class:`~handeye_core.execution.ExecutorLost`: the job ends like a stop, keeping what finished,
and the command says so in one line (exit 1).
"""

from __future__ import annotations

import argparse
import asyncio
import errno
import logging
import os
import select
import signal
import socket
import struct
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from handeye_core.execution import ExecutorLost, code_digest

#: Seconds the probe's TCP connection may take; with the handshake's and an HTTP server's reply
#: (HTTP_REPLY_S) the probe ends within 5 s in all, like every device's connect.
CONNECT_TIMEOUT_S = 3.0
#: Seconds a scheduler has to send its handshake once connected (it sends it the moment it
#: accepts, so 1 s is ample even on a loaded machine).
HANDSHAKE_TIMEOUT_S = 1.0
#: Seconds a silent service has to answer an HTTP request (to name it an HTTP server).
HTTP_REPLY_S = 0.5
#: Seconds, once the probe has found a scheduler, for Dask's client to connect and for a
#: worker to be there.
WORKER_TIMEOUT_S = 5.0
#: Seconds a job waits with no worker connected before the cluster counts as lost.
NO_WORKERS_S = 10.0
#: Most workers --workers may start on this machine.
MAX_LOCAL_WORKERS = 256
#: Environment of the worker processes --workers starts: one numba thread each (OpenMP too: numba's
#: omp threading layer reads it), so Dask, not numba, spreads the work over the cores.
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


class ClusterError(Exception):
    """A cluster that cannot be used; the message is one line for the user."""


def add_cluster_arguments(parser: argparse.ArgumentParser) -> None:
    """--workers / --scheduler (mutually exclusive) and --chunk-size, for sweep, tune, study and
    serve."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--workers", type=int, metavar="N",
                       help="run on a Dask LocalCluster of N worker processes on this machine "
                            "(needs the [cluster] extra)")
    group.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786")
    parser.add_argument("--chunk-size", type=int, metavar="M", default=None,
                        help="runs per task on a cluster (default: chosen so that each task is "
                             "a few seconds of work, about 4 tasks per worker)")


def check_cluster_arguments(args: argparse.Namespace) -> list[str]:
    """Problems with --workers / --chunk-size (one line each)."""
    problems = []
    workers = getattr(args, "workers", None)
    if workers is not None and not 1 <= workers <= MAX_LOCAL_WORKERS:
        problems.append(f"--workers {workers}: must be between 1 and {MAX_LOCAL_WORKERS}")
    chunk = getattr(args, "chunk_size", None)
    if chunk is not None and not 1 <= chunk <= 1024:
        problems.append(f"--chunk-size {chunk}: must be between 1 and 1024")
    return problems


def dask_setup(worker: Any) -> None:
    """Start-up of each worker process --workers starts (a Dask preload: this module).

    Ctrl-C in a terminal goes to the whole process group, the LocalCluster's workers included.
    Only the client acts on it: it cancels the chunks in flight, keeps what has finished and
    closes the cluster. A worker that died of it instead printed a traceback, and its nanny
    restarted it while the cluster was closing."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: nothing to change
        pass


def run_on_one_thread(fn: Callable[[Any], Any], arg: Any) -> Any:
    """``fn(arg)`` with numba's parallel kernel on one thread (the calling worker thread's setting:
    numba's thread count is per thread); a task of the cluster is this."""
    import numba

    if numba.get_num_threads() != 1:
        numba.set_num_threads(1)
    return fn(arg)


class DaskExecutor:
    """The core's Executor interface over a distributed.Client."""

    def __init__(self, client: Any, description: str):
        import distributed

        self.client = client
        self.description = description
        self._wait = distributed.wait
        self._no_workers_since: float | None = None

    @property
    def slots(self) -> int:
        """Worker threads now connected (chunks that can run at once)."""
        return max(1, sum(self.client.nthreads().values()))

    def _lost(self, exc: BaseException) -> ExecutorLost:
        text = str(exc).splitlines()[0] if str(exc) else ""
        return ExecutorLost(f"lost {self.description} mid-job ({type(exc).__name__}"
                            f"{': ' + text[:120] if text else ''})")

    def _gone(self) -> bool:
        return getattr(self.client, "status", "running") not in ("running", "connecting")

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Any:
        if self._gone():
            raise ExecutorLost(f"lost {self.description} mid-job (the client is "
                               f"{self.client.status})")
        try:
            return self.client.submit(run_on_one_thread, fn, arg, pure=False)
        except Exception as exc:  # closed client, lost scheduler
            raise self._lost(exc) from None

    def wait(self, futures: Sequence[Any], timeout_s: float) -> list[Any]:
        """The finished futures; ExecutorLost when the scheduler went away (the futures are
        then cancelled) or no worker has been connected for NO_WORKERS_S."""
        try:
            done, _ = self._wait(list(futures), timeout=timeout_s, return_when="FIRST_COMPLETED")
        except TimeoutError:
            self._check_alive()
            return []
        except Exception as exc:  # FuturesCancelledError, CommClosedError: the scheduler is gone
            raise self._lost(exc) from None
        return list(done)

    def _check_alive(self) -> None:
        if self._gone():
            raise ExecutorLost(f"lost {self.description} mid-job (the client is "
                               f"{self.client.status})")
        try:
            workers = sum(self.client.nthreads().values())
        except Exception as exc:  # the scheduler does not answer
            raise self._lost(exc) from None
        now = time.monotonic()
        if workers:
            self._no_workers_since = None
        elif self._no_workers_since is None:
            self._no_workers_since = now
        elif now - self._no_workers_since > NO_WORKERS_S:
            raise ExecutorLost(f"lost {self.description} mid-job: no worker connected for "
                               f"{NO_WORKERS_S:g} s")

    def result(self, future: Any) -> Any:
        """A finished future's value, released on the cluster at once: the value lives here now.
        (Left to the future's garbage collection, a finished chunk stayed in a worker's memory
        as long as anything referred to the future, e.g. a traceback of a timed-out wait in a
        reference cycle: seen as a task that outlived its stopped study.)"""
        try:
            return future.result()
        except Exception as exc:  # e.g. KilledWorker: a chunk that killed worker after worker
            # the scheduler gone: the future cancelled, or its value's transfer cut (Dask's
            # CommClosedError is an OSError); a chunk's own failure is any other error
            if getattr(future, "status", "") == "cancelled" or self._gone() or isinstance(
                    exc, (OSError, asyncio.CancelledError)):
                raise self._lost(exc) from None
            text = str(exc).splitlines()[0] if str(exc) else ""
            raise ClusterError(f"a task failed on {self.description}: {type(exc).__name__}"
                               f"{': ' + text[:160] if text else ''}") from exc
        finally:
            try:
                future.release()
            except Exception:  # noqa: BLE001  # a lost client: nothing left to release
                pass

    def cancel(self, futures: Sequence[Any]) -> None:
        try:
            self.client.cancel(list(futures))
        except Exception:  # noqa: BLE001  # a lost scheduler has nothing left to cancel
            pass

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        """A map-like (e.g. scipy's ``workers=``): fn over items on the cluster, in order."""
        futures = self.client.map(run_on_one_thread, [fn] * len(items), list(items), pure=False)
        return self.client.gather(futures)


def _worker_digest() -> str:
    from handeye_core.execution import code_digest as digest

    return digest()


def _check_workers(client: Any, where: str, n: int = 1) -> None:
    try:
        # n: all of a LocalCluster's workers, so that the first chunks are sized for them all
        client.wait_for_workers(n, timeout=WORKER_TIMEOUT_S if n == 1 else 60.0)
    except TimeoutError:
        raise ClusterError(f"{where}: no Dask worker joined within {WORKER_TIMEOUT_S:g} s "
                           "(start some with `dask worker ADDRESS`)") from None
    mine = code_digest()
    try:
        theirs = client.run(_worker_digest)
    except Exception as exc:  # e.g. handeye not installed on a worker
        raise ClusterError(f"{where}: a worker cannot run handeye ({type(exc).__name__}: "
                           f"{exc}); install the same handeye on every worker") from None
    bad = sorted(w for w, d in theirs.items() if d != mine)
    if bad:
        raise ClusterError(f"{where}: {len(bad)} worker(s) run a different handeye_core "
                           f"({bad[0]}...); install this same version on every worker so "
                           "results match")


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def _connect(address: str, host: str, port: int,
             interrupted: Callable[[], bool]) -> socket.socket:
    """A TCP connection to host:port within CONNECT_TIMEOUT_S (Ctrl-C honoured every 0.1 s)."""
    deadline = time.monotonic() + CONNECT_TIMEOUT_S
    where = f"--scheduler {address}: cannot reach a Dask scheduler there"
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        raise ClusterError(f"{where} ({host} does not resolve: {_reason(exc)})") from None
    err = 0
    for family, kind, proto, _, addr in infos:
        sock = socket.socket(family, kind, proto)
        sock.setblocking(False)
        err = sock.connect_ex(addr)
        while err in (errno.EINPROGRESS, errno.EALREADY, errno.EWOULDBLOCK):
            if interrupted():
                sock.close()
                raise KeyboardInterrupt
            if time.monotonic() > deadline:
                sock.close()
                raise ClusterError(f"{where} (nothing answered within {CONNECT_TIMEOUT_S:g} s)")
            _, writable, _ = select.select([], [sock], [], 0.1)
            if writable:
                err = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if not err:
            return sock
        sock.close()
    reason = ("nothing listening: connection refused" if err == errno.ECONNREFUSED
              else os.strerror(err))
    raise ClusterError(f"{where} ({reason})")


def _received(sock: socket.socket, n: int, until: float, interrupted: Callable[[], bool]) -> bytes:
    """Up to n bytes that arrive on sock before the monotonic time ``until`` (b"" if none)."""
    data = b""
    while len(data) < n and time.monotonic() < until:
        if interrupted():
            raise KeyboardInterrupt
        ready, _, _ = select.select([sock], [], [], min(0.1, max(0.0, until - time.monotonic())))
        if ready:
            try:
                chunk = sock.recv(n - len(data))
            except BlockingIOError:
                continue
            except OSError:
                break
            if not chunk:
                break
            data += chunk
    return data


def _probe(address: str, interrupted: Callable[[], bool] = lambda: False) -> None:
    """Fail fast, before importing Dask, on a tcp:// address where no Dask scheduler answers.

    Nothing listening (refused, unresolved, no answer within CONNECT_TIMEOUT_S) is told from a
    service that is not a Dask scheduler: a scheduler sends its handshake (a Dask frame: an 8-byte
    length, then msgpack) as soon as it accepts, so a connection that stays silent for
    HANDSHAKE_TIMEOUT_S, or sends anything else, is not one; an HTTP server is named as such
    (it answers a request sent once the handshake did not come). distributed's own Client waits
    for the handshake without a deadline (the hang this replaces). Other schemes than tcp:// are
    left to Dask's own connection timeout.
    """
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme != "tcp":
        return
    host, colon, port = rest.rstrip("/").rpartition(":")
    if not colon or not port.isdigit() or not 0 < int(port) < 65536 or not host:
        raise ClusterError(f"--scheduler {address}: must be tcp://HOST:PORT "
                           "(e.g. tcp://10.0.0.5:8786)")
    sock = _connect(address, host.strip("[]"), int(port), interrupted)
    try:
        head = _received(sock, 8, time.monotonic() + HANDSHAKE_TIMEOUT_S, interrupted)
        if len(head) == 8 and 0 < struct.unpack("<Q", head)[0] < 1 << 24:
            return  # a Dask frame: the scheduler's handshake
        if head:
            what = ("an HTTP server answers there" if head.startswith(b"HTTP/")
                    else f"it sent {head[:8]!r}, not a Dask handshake")
        else:
            try:
                sock.send(b"GET / HTTP/1.0\r\n\r\n")
            except OSError:
                pass
            reply = _received(sock, 5, time.monotonic() + HTTP_REPLY_S, interrupted)
            what = ("an HTTP server answers there" if reply.startswith(b"HTTP/") else
                    f"it accepts connections but sent no Dask handshake within "
                    f"{HANDSHAKE_TIMEOUT_S:g} s")
        raise ClusterError(f"--scheduler {address}: not a Dask scheduler ({what})")
    finally:
        sock.close()


def _quiet_distributed() -> None:
    """distributed's loggers (each may have its own level from Dask's config) to CRITICAL."""
    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] == "distributed"]
    for name in ["distributed", *names]:
        logging.getLogger(name).setLevel(logging.CRITICAL)


@contextmanager
def open_executor(workers: int | None = None, scheduler: str | None = None,
                  interrupted: Callable[[], bool] = lambda: False) -> Iterator[DaskExecutor | None]:
    """None (in-process) without either option; else a DaskExecutor, closed on exit.

    Raises ClusterError (one line) when Dask is missing or the scheduler cannot be reached or is
    not one. Telling that takes at most CONNECT_TIMEOUT_S + HANDSHAKE_TIMEOUT_S + HTTP_REPLY_S
    (4.5 s); then come Dask's own connection and a worker (WORKER_TIMEOUT_S each); ``interrupted``
    (the CLI's Ctrl-C flag) is polled while connecting, and KeyboardInterrupt raised when it is set.
    """
    if workers is None and scheduler is None:
        yield None
        return
    if scheduler is not None:
        _probe(scheduler, interrupted)
    try:
        import distributed
    except ImportError:
        raise ClusterError("--workers and --scheduler need Dask: pip install -e \".[cluster]\"") \
            from None
    cluster = None
    if workers is not None:
        where = f"--workers {workers}"
        # The scheduler and the nannies run in this process: their INFO lines (every worker
        # added and removed) are not news for the user of serve, whose log shows INFO.
        logging.getLogger("distributed").setLevel(logging.WARNING)
        # The workers' own log would print Dask's shutdown noise (a heartbeat to a scheduler
        # that has just closed) as errors; a task's real error comes back with its future.
        cluster = distributed.LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
            # no web dashboard; the scheduler's small HTTP server (health routes) takes any free
            # port on 127.0.0.1 rather than 8787, which another cluster may hold
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.CRITICAL, env=dict(WORKER_ENV), preload=[__name__])
        client = distributed.Client(cluster)
        description = f"a LocalCluster of {workers} worker process(es)"
    else:
        where = f"--scheduler {scheduler}"
        # distributed logs every failed connection attempt, and a lost scheduler's reconnection
        # with tracebacks (on loggers of its own levels); the user gets one line instead.
        _quiet_distributed()
        try:
            client = distributed.Client(scheduler, timeout=WORKER_TIMEOUT_S)
        except Exception as exc:  # refused, timed out, or something that is not a scheduler
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            if len(reason) > 120:
                reason = reason[:117] + "..."
            what = "cannot reach a Dask scheduler there" if isinstance(
                exc, (OSError, TimeoutError)) else "no Dask scheduler answers there"
            raise ClusterError(f"{where}: {what} ({reason})") from None
        description = f"the Dask cluster at {scheduler}"
    try:
        if interrupted():
            raise KeyboardInterrupt
        _check_workers(client, where, workers or 1)
        if interrupted():
            raise KeyboardInterrupt
        ex = DaskExecutor(client, description)
        yield ex
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


__all__ = ["CONNECT_TIMEOUT_S", "ClusterError", "DaskExecutor", "ExecutorLost",
           "HANDSHAKE_TIMEOUT_S", "HTTP_REPLY_S", "NO_WORKERS_S", "WORKER_ENV", "WORKER_TIMEOUT_S",
           "add_cluster_arguments", "check_cluster_arguments", "open_executor",
           "run_on_one_thread"]
