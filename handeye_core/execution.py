"""Many runs of the batch engine, in chunks: in this process, or on an executor (a cluster).

A *member* is one run: a base preset's raw data plus dotted-key overrides (``Member``). Members are
described, not built: a chunk sent to another process is the base once plus a small dict per
member, and the presets are validated where they run. A *chunk* is consecutive members of one base;
each chunk is one call of :func:`handeye_core.batch.run_batch` (``run_chunk``).

:class:`Runs` consumes an iterable of members lazily (never more than a bounded number of chunks
exist at a time) and yields every member's metrics in input order:

- without an executor, chunk after chunk in this process, as the sweeps and tunes always ran. Its
  progress callback is polled inside the batch engine; when it returns True the current chunk
  stops: its members keep the metrics of what they ran, with status "running" (partial).
- with an executor (``Executor``: a Dask client in app/runtime/cluster.py; the core never imports
  Dask), up to ``window`` chunks are in flight; results come back in any order and are re-ordered.
  Progress counts finished members as their chunks return; when the callback returns True the
  chunks still in flight are cancelled and only finished members are yielded (``stopped``).

Every member's noise is seeded by its own preset (``noise.seed``) and the batch engine steps each
member on its own (a member's arithmetic does not depend on the other members of its batch), so
the metrics do not depend on the chunking nor on where a chunk ran: local, LocalCluster and remote
give the same numbers to the last digit, given the same handeye and numpy on every worker
(``code_digest`` checks the first).
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from .batch import run_batch
from .errors import PresetError
from .limits import run_steps
from .metrics import Metrics
from .presets import preset_from_dict
from .status import RunStatus

#: Most members in one chunk (bounds a chunk's memory: its presets and the batch state).
MAX_CHUNK = 1024
#: Least simulated run-steps in one chunk sent to a cluster. A task runs the kernel on one thread
#: (app/runtime/cluster.py), at >= 0.25 us per run-step for the cheapest preset (a 1024-run ADRC
#: batch, benchmarks/bench_kernel.py), so a task is >= 0.5 s of work against Dask's 10-15 ms round
#: trip per task (benchmarks/bench_study.py): < 3 % overhead.
MIN_TASK_RUN_STEPS = 2_000_000
#: Chunks per parallel slot a job is split into when it is big enough (balances unequal chunks).
CHUNKS_PER_SLOT = 4
#: Seconds between two polls of the progress callback while waiting for a cluster.
POLL_S = 0.2


@dataclass(frozen=True)
class Member:
    """One run: ``overrides`` (dotted keys) applied to the raw preset ``base`` (shared by many)."""

    base: dict[str, Any]
    overrides: dict[str, Any]
    source: str = "member"


@dataclass(frozen=True)
class Chunk:
    """Consecutive members of one base, run by one call of the batch engine."""

    base: dict[str, Any]
    overrides: tuple[dict[str, Any], ...]
    source: str = "member"


@dataclass
class ChunkResult:
    """What a chunk gives back: per member its metrics (None if its preset was invalid) and the
    problem that made it invalid; and the seconds the chunk computed (for the overhead figures)."""

    metrics: list[Metrics | None]
    problems: list[str]
    compute_s: float
    cpu_s: float = 0.0  # CPU seconds of the worker's process over the chunk (<= compute_s)


def run_chunk(chunk: Chunk, progress: Callable[[float], object] | None = None) -> ChunkResult:
    """Build the chunk's presets and run them in one batch (the unit of work on a worker)."""
    t0, c0 = time.perf_counter(), time.process_time()
    presets, where, problems = [], [], [""] * len(chunk.overrides)
    for j, over in enumerate(chunk.overrides):
        try:
            presets.append(preset_from_dict(chunk.base, chunk.source, over))
            where.append(j)
        except PresetError as exc:  # an invalid point (e.g. a gain of 0) is reported, not fatal
            problems[j] = "; ".join(exc.problems)
    metrics: list[Metrics | None] = [None] * len(chunk.overrides)
    if presets:
        result = run_batch(presets, progress=progress)
        for j, m in zip(where, result.metrics):
            metrics[j] = m
    return ChunkResult(metrics, problems, time.perf_counter() - t0, time.process_time() - c0)


def base_run_steps(base: dict[str, Any]) -> int:
    """Simulated integration steps of one run of the raw preset ``base`` (limits.run_steps), for
    sizing chunks only: a base that does not say is counted as the default preset's 60 s at 1 ms
    (a bad point is reported when its chunk runs)."""
    try:
        return run_steps(float(base["scenario"]["duration_s"]), float(base["sim"]["dt_s"]))
    except (KeyError, TypeError, ValueError):
        return 60_000


def chunk_size(total: int | None, steps_per_member: int, slots: int) -> int:
    """Members per chunk: one big chunk per call in-process (slots <= 1); on a cluster, up to
    CHUNKS_PER_SLOT chunks per slot, each at least MIN_TASK_RUN_STEPS of work (when the job has
    that much) and at most MAX_CHUNK members.

    The chunks are of equal size and, when there are more of them than slots, a whole number of
    rounds over the slots: a short last chunk, or one chunk more than the slots take at once,
    would leave all but one worker idle at the end (with 2025 runs in 400-run chunks on 2 workers,
    6 chunks of 400, 400, 400, 400, 400, 25 left one worker a third of the job behind)."""
    if slots <= 1 or total is None:
        return MAX_CHUNK
    total = max(1, total)
    least = math.ceil(MIN_TASK_RUN_STEPS / max(1, steps_per_member))
    fewest = math.ceil(total / MAX_CHUNK)  # chunks needed to stay within MAX_CHUNK
    n = max(fewest, min(slots * CHUNKS_PER_SLOT, total // least))
    if n > slots:
        rounded = n - n % slots  # down: bigger chunks, still >= least
        n = rounded if rounded >= fewest else rounded + slots
    return max(1, math.ceil(total / max(1, n)))


class ExecutorLost(Exception):
    """The executor can no longer run anything (its scheduler or every worker is gone); the
    message is one line for the user. :class:`Runs` then ends like a stop: what finished is
    yielded, and ``lost`` holds the message."""


class Executor(Protocol):
    """Where chunks run besides this process: futures over a pool of worker processes.

    ``slots`` is the number of chunks that can run at once (worker threads); ``submit`` starts
    ``fn(arg)`` and returns a future; ``wait`` returns the futures of ``futures`` that have
    finished, after at most ``timeout_s``; ``result`` gives a finished future's value (raising
    its task's error); ``cancel`` drops futures that are no longer wanted. ``wait``, ``result``
    and ``submit`` raise :class:`ExecutorLost` once the pool is gone.
    """

    slots: int

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Any: ...

    def wait(self, futures: Sequence[Any], timeout_s: float) -> list[Any]: ...

    def result(self, future: Any) -> Any: ...

    def cancel(self, futures: Sequence[Any]) -> None: ...


@dataclass
class Done:
    """One member that ran: its index in the input, the member, its metrics (None: invalid
    preset, ``problem`` says why)."""

    index: int
    member: Member
    metrics: Metrics | None
    problem: str = ""


def chunks_of(members: Iterable[Member], size: int) -> Iterator[tuple[int, list[Member]]]:
    """(index of the first member, members) of consecutive runs of one base, at most size each."""
    batch: list[Member] = []
    start = 0
    for i, m in enumerate(members):
        if batch and (len(batch) >= size or m.base is not batch[0].base
                      or m.source != batch[0].source):
            yield start, batch
            batch, start = [], i
        batch.append(m)
    if batch:
        yield start, batch


def _chunk(members: list[Member]) -> Chunk:
    return Chunk(members[0].base, tuple(m.overrides for m in members), members[0].source)


@dataclass
class Runs:
    """Run ``members`` (lazily consumed) and iterate over their results in input order.

    ``total`` (the number of members, when known) sizes the chunks and scales the progress;
    ``progress(fraction)`` is called often and stops the work when it returns True (``stopped``
    is then set). ``chunk`` forces the chunk size (else :func:`chunk_size`).
    """

    members: Iterable[Member]
    executor: Executor | None = None
    total: int | None = None
    progress: Callable[[float], object] | None = None
    chunk: int | None = None
    stopped: bool = False
    finished: int = 0  # members finished so far
    chunks: int = 0  # chunks run (or sent) so far
    compute_s: float = 0.0  # seconds the finished chunks computed, summed over workers
    cpu_s: float = 0.0  # CPU seconds the finished chunks got, summed over workers
    sizes: list[int] = field(default_factory=list)
    lost: str | None = None  # set when the executor was lost mid-job (ExecutorLost's line)

    def _size(self, first: Member | None) -> int:
        if self.chunk is not None:
            return max(1, self.chunk)
        slots = getattr(self.executor, "slots", 1) if self.executor is not None else 1
        steps = base_run_steps(first.base) if first is not None else 60_000
        return chunk_size(self.total, steps, slots)

    def _report(self, fraction: float) -> bool:
        if self.progress is None:
            return False
        if self.total:
            fraction = min(1.0, fraction)
        return bool(self.progress(fraction))

    def __iter__(self) -> Iterator[Done]:
        it = iter(self.members)
        first = next(it, None)
        if first is None:
            return
        size = self._size(first)
        members = _prepend(first, it)
        if self.executor is None:
            yield from self._local(members, size)
        else:
            yield from self._remote(members, size)

    def _fraction(self, done: float) -> float:
        return done / self.total if self.total else 0.0

    def _local(self, members: Iterable[Member], size: int) -> Iterator[Done]:
        for start, batch in chunks_of(members, size):
            if self._report(self._fraction(self.finished)):
                self.stopped = True
                return
            base = self.finished

            def inner(frac: float, base: int = base, n: int = len(batch)) -> bool:
                return self._report(self._fraction(base + frac * n))

            res = run_chunk(_chunk(batch), inner if self.progress is not None else None)
            self.chunks += 1
            self.sizes.append(len(batch))
            self.compute_s += res.compute_s
            self.cpu_s += res.cpu_s
            self.finished += len(batch)
            for j, m in enumerate(batch):
                yield Done(start + j, m, res.metrics[j], res.problems[j])
            if any(m is not None and m.status == RunStatus.RUNNING.word for m in res.metrics):
                self.stopped = True
                return
        self._report(self._fraction(self.finished))

    def _remote(self, members: Iterable[Member], size: int) -> Iterator[Done]:
        ex = self.executor
        assert ex is not None
        window = max(2, 2 * int(getattr(ex, "slots", 1)))
        source = chunks_of(members, size)
        flying: dict[Any, tuple[int, list[Member]]] = {}
        ready: dict[int, tuple[list[Member], ChunkResult]] = {}
        order: list[int] = []  # chunk starts in submission order
        emitted = 0  # chunks of `order` already yielded
        exhausted = False
        try:
            while True:
                # Bounded: chunks in flight plus chunks finished but waiting for an earlier one.
                while not exhausted and len(flying) + len(ready) < window:
                    nxt = next(source, None)
                    if nxt is None:
                        exhausted = True
                        break
                    start, batch = nxt
                    flying[ex.submit(run_chunk, _chunk(batch))] = (start, batch)
                    order.append(start)
                    self.chunks += 1
                    self.sizes.append(len(batch))
                if not flying:
                    break
                for fut in ex.wait(list(flying), POLL_S):
                    start, batch = flying.pop(fut)
                    res = ex.result(fut)
                    ready[start] = (batch, res)
                    self.finished += len(batch)
                    self.compute_s += res.compute_s
                    self.cpu_s += res.cpu_s
                while emitted < len(order) and order[emitted] in ready:
                    start = order[emitted]
                    batch, res = ready.pop(start)
                    emitted += 1
                    for j, m in enumerate(batch):
                        yield Done(start + j, m, res.metrics[j], res.problems[j])
                if self._report(self._fraction(self.finished)):
                    self.stopped = True
                    break
        except ExecutorLost as exc:  # ends like a stop: what finished is kept
            self.lost, self.stopped = str(exc), True
        finally:
            if flying:
                try:
                    ex.cancel(list(flying))
                except ExecutorLost:
                    pass
        # Stopped: what has finished, in order, with the gaps of what had not.
        for start in order[emitted:]:
            if start in ready:
                batch, res = ready.pop(start)
                for j, m in enumerate(batch):
                    yield Done(start + j, m, res.metrics[j], res.problems[j])

    @property
    def mean_chunk(self) -> float:
        return sum(self.sizes) / len(self.sizes) if self.sizes else 0.0


def _prepend(first: Member, rest: Iterator[Member]) -> Iterator[Member]:
    yield first
    yield from rest


def run_all(members: Iterable[Member], executor: Executor | None = None, total: int | None = None,
            progress: Callable[[float], object] | None = None,
            chunk: int | None = None) -> tuple[list[Done], Runs]:
    """Every result of ``Runs`` as a list (for jobs that fit in memory), and the Runs record."""
    runs = Runs(members, executor, total, progress, chunk)
    return list(runs), runs


def code_digest() -> str:
    """A digest of handeye_core's source: workers must run the same model code as the client."""
    h = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.rglob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


__all__ = ["Chunk", "ChunkResult", "Done", "Executor", "ExecutorLost", "MAX_CHUNK", "Member",
           "Runs",
           "base_run_steps", "chunk_size", "chunks_of", "code_digest", "run_all", "run_chunk"]
