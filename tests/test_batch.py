"""The batch engine against the single-run engine (sim.Simulation), member by member."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeye_core.batch import run_batch
from handeye_core.metrics import Metrics
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation


def _close(a, b, rel: float = 1e-9) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_close(x, y, rel) for x, y in zip(a, b))
    if not isinstance(a, float):  # status, counts, flags, reason, extra
        return a == b
    return math.isclose(a, b, rel_tol=rel, abs_tol=1e-9)


def assert_metrics_equal(batch: Metrics, single: Metrics) -> None:
    for name, value in single.to_dict().items():
        assert _close(batch.to_dict()[name], value), (name, batch.to_dict()[name], value)


SHORT = {"scenario.duration_s": 14.0, "metrics.settle_s": 6.0}

MEMBERS = [
    {},
    {"controller.x.k0": 120.0, "controller.y.r": 80.0, "noise.seed": 3},
    {"controller.x.alpha": 0.5, "controller.y.delta1": 2.0, "noise.seed": 11, "noise.sigma_px": 3.0},
    {"controller.x.k0": 1500.0, "controller.x.j_hat": -0.5},  # diverges within a few frames
    {"robot.lag_tau_s": 0.1, "robot.speed_limit_mm_s": 60.0, "noise.clip_px": 0.0},
    {"camera.euler_deg": [80.0, -68.0, -160.0], "robot.start_px": [20.0, -10.0], "noise.seed": 3},
    {"controller.substeps": 3, "controller.y.b2": 40.0},  # its own group
    {"camera.delay_frames": 4, "noise.seed": 5},  # its own group
    {"camera.frame_period_s": 0.005, "controller.substeps": 5},  # held frames: its own group
]


@pytest.fixture(scope="module")
def circle_members():
    presets = [load_builtin("paper-simulation", overrides={**SHORT, **o}) for o in MEMBERS]
    result = run_batch(presets, record=range(len(presets)))
    singles = [Simulation(p).run() for p in presets]
    return presets, result, singles


def test_batch_members_equal_single_runs_trajectories(circle_members) -> None:
    presets, result, singles = circle_members
    assert result.vectorised == len(presets) and result.single == 0
    for i, single in enumerate(singles):
        batch = result.traces[i]
        assert len(batch) == len(single.trace), i
        # every column (positions, measurements, targets, u, hand, ADRC states) within 1e-9 px
        np.testing.assert_allclose(batch.data, single.trace.data, rtol=0, atol=1e-9,
                                   err_msg=f"member {i}")


def test_batch_members_equal_single_runs_metrics(circle_members) -> None:
    presets, result, singles = circle_members
    assert singles[3].metrics.diverged  # the stress member really diverged
    assert not singles[0].metrics.diverged
    for i, single in enumerate(singles):
        assert_metrics_equal(result.metrics[i], single.metrics)


def test_step_task_reach_and_freeze() -> None:
    """Members that reach stop at their own frame while the others go on."""
    over = [{}, {"controller.x.k0": 150.0, "controller.y.k0": 150.0},
            {"controller.x.k0": 40.0, "noise.seed": 2}]
    presets = [load_builtin("paper-experiment", overrides=o) for o in over]
    result = run_batch(presets, record=[0, 1, 2])
    statuses = []
    for i, p in enumerate(presets):
        single = Simulation(p).run()
        statuses.append(single.metrics.status)
        assert_metrics_equal(result.metrics[i], single.metrics)
        np.testing.assert_allclose(result.traces[i].data, single.trace.data, atol=1e-9)
    # reached at different frames, and one that never reaches runs on to the end
    assert statuses == ["reached", "reached", "finished"]
    assert result.metrics[0].steps != result.metrics[1].steps


def test_a_diverging_member_does_not_change_the_others() -> None:
    good = load_builtin("paper-simulation", overrides=SHORT)
    bad = load_builtin("paper-simulation", overrides={**SHORT, "controller.x.k0": 1500.0,
                                                      "controller.x.j_hat": -0.5})
    alone = run_batch([good]).metrics[0]
    mixed = run_batch([bad, good, bad]).metrics
    assert mixed[0].diverged and mixed[2].diverged
    assert mixed[1] == alone  # bit for bit: members do not interact


def test_every_kind_and_the_arm_run_in_one_batch() -> None:
    """No single-run fallback: baselines, arm kinematics and ADRC share one kernel batch."""
    presets = [load_builtin(name, overrides={"scenario.duration_s": 3.0})
               for name in ("ibvs-circle", "ladrc-circle", "paper-simulation", "broyden-circle",
                            "square-arm")]
    result = run_batch(presets)
    assert (result.vectorised, result.single) == (5, 0)
    for i, p in enumerate(presets):
        assert_metrics_equal(result.metrics[i], Simulation(p).run().metrics)


def test_noise_blocks_across_the_block_boundary() -> None:
    """Runs longer than one noise block (4096 frames) with many seeds in one batch."""
    presets = [load_builtin("paper-simulation", overrides={"scenario.duration_s": 9.0,
                                                           "noise.seed": s}) for s in range(4)]
    result = run_batch(presets, record=[0, 3])
    for i in (0, 3):
        single = Simulation(presets[i]).run()
        np.testing.assert_array_equal(result.traces[i].data, single.trace.data)
