"""Trace files: the streamed writer against the whole-trace reference, and bounded runs."""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest

from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.trace import COLUMNS, TraceWriter


@pytest.fixture(scope="module")
def short():
    return load_builtin("paper-simulation", overrides={"scenario.duration_s": 9.0})


@pytest.fixture(scope="module")
def reference(short):
    return Simulation(short).run().trace


def test_streamed_npz_holds_every_column_of_the_run(tmp_path, short, reference):
    out = tmp_path / "t.npz"
    with TraceWriter(out) as writer:
        sim = Simulation(short, record=False, sink=writer.write)
        sim.run()
    assert writer.rows == len(reference) > 4096  # more than one kernel chunk
    with np.load(out) as f:
        assert list(f.files) == list(COLUMNS)
        for name in COLUMNS:
            np.testing.assert_array_equal(f[name], reference[name])
    assert not [p for p in os.listdir(tmp_path) if p != "t.npz"]  # no temporary file left
    assert (out.stat().st_mode & 0o777) == 0o644 & ~_umask()


def test_streamed_csv_equals_the_whole_trace_csv(tmp_path, short, reference):
    whole = tmp_path / "whole.csv"
    reference.save(whole)
    streamed = tmp_path / "streamed.csv"
    with TraceWriter(streamed) as writer:
        Simulation(short, record=False, sink=writer.write).run()
    assert streamed.read_text() == whole.read_text()
    rows = list(csv.reader(whole.open()))
    assert tuple(rows[0]) == COLUMNS and len(rows) == len(reference) + 1
    np.testing.assert_allclose(np.array(rows[1:], dtype=float), reference.data, rtol=1e-9)


def test_a_failed_run_leaves_no_file(tmp_path):
    out = tmp_path / "t.npz"
    with pytest.raises(RuntimeError):
        with TraceWriter(out) as writer:
            writer.write(np.zeros((3, len(COLUMNS))))
            raise RuntimeError("stopped")
    assert list(tmp_path.iterdir()) == []


def test_a_run_without_a_trace_keeps_none_and_has_the_same_metrics(short, reference):
    sim = Simulation(short, record=False)
    m = sim.run().metrics
    assert len(sim.trace()) == 0
    want = Simulation(short).run().metrics
    assert m == want and m.steps == len(reference)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_csv_trace_reads_back_every_float_exactly(tmp_path) -> None:
    """Floats with 17 significant digits, tiny, huge, negative zero: read back bit for bit."""
    import csv as _csv

    from handeye_core.trace import COLUMNS, TraceWriter

    rng = np.random.default_rng(5)
    rows = rng.standard_normal((50, len(COLUMNS))) * 10.0 ** rng.integers(-300, 300, (50, 1))
    rows[0, :3] = (0.1 + 0.2, -0.0, 1.0 / 3.0)
    path = tmp_path / "t.csv"
    with TraceWriter(path) as writer:
        writer.write(rows)
    with path.open() as handle:
        back = np.array([[float(x) for x in r] for r in list(_csv.reader(handle))[1:]])
    assert back.tobytes() == rows.tobytes()
