"""The chunked executor: results in input order whatever the chunking and completion order,
lazy consumption of the members, stop and cancel, chunk sizing."""

from __future__ import annotations

import itertools

import pytest

from handeye_core.batch import run_batch
from handeye_core.execution import (MAX_CHUNK, MIN_TASK_RUN_STEPS, Member, Runs, chunk_size,
                                    chunks_of, run_chunk)
from handeye_core.presets import load_builtin, preset_from_dict, to_dict


class ReversedExecutor:
    """An in-process stand-in for a cluster: each wait finishes the *newest* pending task first,
    so the results come back out of order; records what was submitted and cancelled."""

    slots = 2

    def __init__(self):
        self.pending: list[tuple[int, object, object]] = []
        self.results: dict[int, object] = {}
        self.submitted = 0
        self.cancelled: list[int] = []

    def submit(self, fn, arg):
        self.submitted += 1
        self.pending.append((self.submitted, fn, arg))
        return self.submitted

    def wait(self, futures, timeout_s):
        key, fn, arg = self.pending.pop()
        self.results[key] = fn(arg)
        return [key]

    def result(self, future):
        return self.results.pop(future)

    def cancel(self, futures):
        self.cancelled += list(futures)
        self.pending = [p for p in self.pending if p[0] not in futures]


def _members(n: int, duration: float = 0.5):
    base = to_dict(load_builtin("paper-simulation", overrides={"scenario.duration_s": duration}))
    return base, [Member(base, {"controller.x.k0": 40.0 + 5 * i, "noise.seed": i % 3})
                  for i in range(n)]


def test_results_match_one_batch_whatever_the_chunking_and_completion_order():
    base, members = _members(7)
    expected = run_batch([preset_from_dict(base, "t", m.overrides) for m in members]).metrics
    local = list(Runs(members, chunk=3))
    remote = list(Runs(members, ReversedExecutor(), total=7, chunk=2))
    for got in (local, remote):
        assert [d.index for d in got] == list(range(7))
        assert [d.metrics.to_dict() for d in got] == [m.to_dict() for m in expected]


def test_members_are_consumed_lazily_a_bounded_window_at_a_time():
    base, members = _members(40)
    pulled = []

    def stream():
        for i, m in enumerate(members):
            pulled.append(i)
            yield m

    runs = Runs(stream(), ReversedExecutor(), total=40, chunk=2)
    first = next(iter(runs))
    assert first.index == 0
    # window = 2 x slots chunks of 2 members (+ the look-ahead of one): far from all 40
    assert len(pulled) <= 2 * 2 * 2 + 2


def test_stop_cancels_what_is_in_flight_and_keeps_what_finished():
    base, members = _members(12)
    ex = ReversedExecutor()
    calls = itertools.count()
    runs = Runs(members, ex, total=12, progress=lambda f: next(calls) >= 2, chunk=2)
    done = list(runs)
    assert runs.stopped
    assert ex.cancelled, "chunks in flight must be cancelled"
    assert 0 < len(done) < 12
    assert [d.index for d in done] == sorted(d.index for d in done)


def test_local_stop_mid_chunk_marks_runs_partial():
    base, members = _members(4, duration=5.0)
    runs = Runs(members, total=4, progress=lambda f: f > 0.01)
    done = list(runs)
    assert runs.stopped and done
    assert {d.metrics.status for d in done} == {"running"}


def test_an_invalid_member_is_reported_not_fatal():
    base, members = _members(3)
    members[1] = Member(base, {"controller.x.j_hat": 0.0})
    res = run_chunk(type("C", (), {"base": base, "overrides": tuple(m.overrides for m in members),
                                   "source": "t"})())
    assert res.metrics[0] is not None and res.metrics[2] is not None
    assert res.metrics[1] is None and "j_hat" in res.problems[1]


def test_chunks_follow_the_base_and_the_size():
    base, members = _members(5)
    other = dict(base)
    mixed = members[:3] + [Member(other, {})] + members[3:]
    sizes = [(start, len(batch)) for start, batch in chunks_of(mixed, 2)]
    assert sizes == [(0, 2), (2, 1), (3, 1), (4, 2)]


def test_chunk_size_keeps_tasks_big_enough_and_spreads_over_slots():
    assert chunk_size(5000, 60_000, 1) == MAX_CHUNK  # in-process: the biggest batches
    # 2 workers, 2000 runs of 60 k steps: ~4 chunks per worker
    assert chunk_size(2000, 60_000, 2) == 250
    # short runs: at least MIN_TASK_RUN_STEPS of work per task
    assert chunk_size(2000, 5000, 2) * 5000 >= MIN_TASK_RUN_STEPS
    assert 1000 < chunk_size(100_000, 10, 2) <= MAX_CHUNK  # but never over MAX_CHUNK members
    assert chunk_size(10, 60_000, 64) >= 1


@pytest.mark.parametrize("total, steps, slots", [(2025, 5000, 2), (2000, 5000, 2), (999, 60_000, 3),
                                                 (100_000, 10, 64), (5000, 60_000, 8)])
def test_chunks_are_even_and_a_whole_number_of_rounds_over_the_slots(total, steps, slots):
    size = chunk_size(total, steps, slots)
    base: dict = {}
    sizes = [len(batch) for _, batch in chunks_of((Member(base, {}) for _ in range(total)), size)]
    assert sum(sizes) == total and max(sizes) <= MAX_CHUNK
    assert min(sizes) > max(sizes) / 2  # no short last chunk for one worker to finish alone
    if len(sizes) > slots:
        assert len(sizes) % slots == 0  # no worker left alone with the last chunk
    if total * steps >= 2 * MIN_TASK_RUN_STEPS:
        assert min(sizes) * steps >= MIN_TASK_RUN_STEPS * 0.99
