"""Many runs at once: the compiled kernel over a batch of presets, metrics online.

``run_batch(presets)`` returns the metrics of each preset, the same as
``Simulation(preset).run().metrics`` bit for bit: every member is stepped by the same kernel
(kernel.py), independently (members in parallel). Any list of presets is one batch: every
controller kind, both kinematics, and any mix of scenarios, time steps, frame periods and delays.
A member that stops (diverged or reached) is frozen; the others go on.

``run_members`` is the entry point for chunked execution (H10's Dask runs): it runs a list of
presets and returns their metrics, cheap to call once per chunk (the kernel is compiled once per
process and cached on disk).

Memory: the state is a few floats per member plus one block of noise per distinct seed
(4096 x 2 floats); no per-step trace is kept except for the members named in ``record``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import kernel as K
from .members import Members
from .metrics import Metrics
from .params import CameraParams, Preset
from .trace import Trace

#: Numeric fields offered for sweeps beside the ADRC gains (every field may differ per member).
MEMBER_FIELDS: dict[str, tuple[str, ...] | None] = {
    "controller": ("x", "y"),
    "noise": ("sigma_px", "clip_px", "seed"),
    "camera": tuple(n for n in CameraParams.model_fields if n not in ("frame_period_s",
                                                                        "delay_frames")),
    "robot": ("lag_tau_s", "speed_limit_mm_s", "start_px", "start_depth_mm"),
    "sim": ("diverge_px", "diverge_mm_s"),
    "meta": None,
    "expect": None,
}
PROGRESS_FRAMES = 1000  # frames between two progress reports
MAX_MEMBERS = 4096  # members stepped together (larger batches run in slices of this many)

Progress = Callable[[float], object]


@dataclass
class BatchResult:
    """Metrics of every member (input order), and the traces of the recorded members."""

    metrics: list[Metrics]
    traces: dict[int, Trace] = field(default_factory=dict)
    vectorised: int = 0  # members run by the kernel (all of them)
    single: int = 0  # members run one at a time (none: kept for callers)


def run_members(presets: Sequence[Preset], record: Sequence[int] = (),
                progress: Callable[[int, int], object] | None = None
                ) -> tuple[list[Metrics], dict[int, Trace], bool]:
    """Run ``presets`` together to their end; return (metrics, traces of ``record``, stopped).

    ``progress(run_steps_done, run_steps_total)`` is called every PROGRESS_FRAMES frames; when
    it returns True the run stops and the members still running get the metrics of what they
    ran so far, with status "running".
    """
    members = Members(presets)
    total = sum(max(1, round(p.scenario.duration_s / p.frame_dt_s)) for p in presets)
    want = list(record)
    chunks: list[list[np.ndarray]] = [[] for _ in want]
    stopped = False
    while members.running().any():
        for _ in range(PROGRESS_FRAMES // 250):
            _, new = members.advance(250, want)
            for k, rows in enumerate(new):
                if len(rows):
                    chunks[k].append(rows)
        if progress is not None:
            done = int(members.s[:, K.S_FRAME].sum())
            if progress(min(done, total), total):
                stopped = True
                break
    metrics = [members.metrics(i) for i in range(members.n)]
    traces = {i: Trace(np.concatenate(c) if c else np.zeros((0, K.N_COLUMNS)))
              for i, c in zip(want, chunks)}
    return metrics, traces, stopped


def run_batch(presets: Sequence[Preset], record: Sequence[int] = (),
              progress: Progress | None = None) -> BatchResult:
    """Run every preset to its end; return their metrics (and traces of the ``record`` members).

    ``progress(fraction)`` is called every PROGRESS_FRAMES frames with the fraction of the
    batch's run-steps done; when it returns True the batch stops: the members still running get
    the metrics of what they ran so far, with status "running".
    """
    presets = list(presets)
    metrics: list[Metrics] = []
    traces: dict[int, Trace] = {}
    n = len(presets)
    stopped = False
    for lo in range(0, n, MAX_MEMBERS):
        part = presets[lo:lo + MAX_MEMBERS]
        rec = [i - lo for i in record if lo <= i < lo + len(part)]
        if stopped:  # the rest never ran
            got = [Members([p]).metrics(0) for p in part]
            metrics += got
            continue

        def report(done: int, total: int, lo: int = lo, size: int = len(part)) -> object:
            if progress is None:
                return None
            return progress((lo + size * done / max(total, 1)) / n)

        got, tr, stopped = run_members(part, rec, report if progress is not None else None)
        metrics += got
        traces.update({lo + k: v for k, v in tr.items()})
    return BatchResult(metrics, traces, vectorised=n, single=0)
