"""The step API (handeye_core/controller.py): the kernel's law, one camera frame per call."""

from __future__ import annotations

import math

import numpy as np
import pytest

import handeye_core
from handeye_core import presets
from handeye_core.controller import Controller, ControllerError
from handeye_core.controllers import CONTROLLERS
from handeye_core.errors import PresetError
from handeye_core.trace import INDEX
from tests.helpers import RECORDED_RUNS, recorded_run

GIVEN = [INDEX[k] for k in ("pm_x", "pm_y", "p_ref_x", "p_ref_y")]
COMMANDED = [INDEX["u_x"], INDEX["u_y"]]


def _replay(ctl: Controller, rows: np.ndarray) -> np.ndarray:
    given = rows[:, GIVEN].tolist()
    ctl.reset(given[0][:2])
    step = ctl.step
    return np.array([step((mx, my), (rx, ry)) for mx, my, rx, ry in given])


@pytest.mark.parametrize("name", RECORDED_RUNS)
def test_the_step_api_gives_the_kernels_commands_bit_for_bit(name: str) -> None:
    """Fed a noisy simulated run's measurements (after its delay line) and targets, one call per
    frame, the controller commands exactly what the closed loop commanded at every frame: it is
    the kernel's compiled law, substeps included (square-arm: 20 substeps, a one-frame delay)."""
    preset, rows = recorded_run(name)
    assert preset.noise.sigma_px > 0 and len(rows) >= 3000
    ctl = handeye_core.Controller.from_preset(name)
    assert ctl.substeps == preset.controller.substeps and ctl.frame_dt_s == preset.frame_dt_s
    assert np.array_equal(_replay(ctl, rows), rows[:, COMMANDED])


def test_a_ladrc_with_feed_forward_starts_as_the_kernel_does() -> None:
    """reset(pm) knows no target; the LADRC's feed-forward finite difference must still start on
    the first step's target (v* = 0 at the first frame), as in the kernel."""
    _, rows = recorded_run("ladrc-circle", {"controller.ladrc.feedforward": True,
                                            "scenario.duration_s": 5.0})
    ctl = Controller.from_preset("ladrc-circle",
                                 overrides={"controller.ladrc.feedforward": True})
    assert np.array_equal(_replay(ctl, rows), rows[:, COMMANDED])
    assert ctl.state["ff_vx"] != 0.0  # the feed-forward ran
    given = rows[:, GIVEN].tolist()
    ctl.reset(given[0][:2], given[0][2:])  # the target known at the reset: the same start
    again = [list(ctl.step((a, b), (c, d))) for a, b, c, d in given[:50]]
    assert again == rows[:50, COMMANDED].tolist()


def test_state_is_the_laws_state_by_name() -> None:
    ctl = Controller.from_preset("paper-simulation")
    ctl.reset((12.5, -3.0))
    assert ctl.state == {"z1_x": 12.5, "z2_x": 12.5, "z3_x": 0.0, "u_x": 0.0,
                         "z1_y": -3.0, "z2_y": -3.0, "z3_y": 0.0, "u_y": 0.0}
    ux, uy = ctl.step((12.5, -3.0), (20.0, -3.0))
    assert ctl.state["u_x"] == ux and ctl.state["u_y"] == uy
    assert ux > 0.0 and uy == 0.0  # a target to the right of a hand at rest: x moves, y waits


@pytest.mark.parametrize("kind", [k for k, law in CONTROLLERS.items() if not law.image_only])
def test_laws_that_need_the_camera_are_refused_naming_those_supported(kind: str) -> None:
    supported = [k for k, law in CONTROLLERS.items() if law.image_only]
    with pytest.raises(presets.PresetError) as exc:
        Controller.from_preset("paper-simulation", overrides={"controller.kind": kind})
    (line,) = exc.value.problems
    assert repr(kind) in line and f"supported: {', '.join(supported)}" in line


def test_bad_steps_are_refused_and_leave_the_state() -> None:
    ctl = Controller.from_preset("ladrc-circle")
    with pytest.raises(ControllerError, match="reset"):
        ctl.step((0.0, 0.0), (1.0, 1.0))
    ctl.reset((0.0, 0.0))
    ctl.step((0.0, 0.0), (10.0, 5.0))
    before = ctl.state
    for pm, target in [((math.nan, 0.0), (1.0, 1.0)), ((0.0, 0.0), (1.0, math.inf)),
                       ((0.0,), (1.0, 1.0))]:
        with pytest.raises(ControllerError):
            ctl.step(pm, target)
        assert ctl.state == before
    with pytest.raises(ControllerError, match="diverged"):  # l1 e overflows to -inf
        ctl.step((1.7e308, 0.0), (0.0, 0.0))
    with pytest.raises(ControllerError, match="reset"):
        ctl.step((0.0, 0.0), (0.0, 0.0))


def test_from_preset_resolves_as_the_cli(tmp_path) -> None:
    """A path, a name in a presets folder (before the built-in of that name), a built-in."""
    text = presets.builtin_text("experiment-gains-circle")
    (tmp_path / "my-gains.toml").write_text(text)
    (tmp_path / "paper-simulation.toml").write_text(text)
    by_path = Controller.from_preset(tmp_path / "my-gains.toml")
    by_name = Controller.from_preset("my-gains", presets_dir=tmp_path)
    shadow = Controller.from_preset("paper-simulation", presets_dir=tmp_path)
    builtin = Controller.from_preset("experiment-gains-circle")
    assert by_path.digest == by_name.digest == shadow.digest == builtin.digest
    assert Controller.from_preset("paper-simulation").digest != builtin.digest
    with pytest.raises(presets.PresetError, match="unknown preset"):
        Controller.from_preset("no-such-gains", presets_dir=tmp_path)


@pytest.mark.parametrize("kind", list(CONTROLLERS))
def test_image_only_is_true_exactly_for_the_laws_blind_to_camera_and_hand(kind: str) -> None:
    """The registry's image_only fact, checked on the compiled laws: given the same measurements
    and targets, an image_only law commands the same whatever the camera and the hand's motion;
    the others do not."""
    from handeye_core.controllers import LawRunner

    def commands(preset, hand: float) -> list[tuple[float, float]]:
        law = LawRunner(preset)
        law.reset(0.0, 0.0, 10.0, 5.0, 0.0, 0.0, 0.0)
        return [law.update(10.0 + k, 5.0, 0.5 * k, 0.2 * k, hand * k, 100.0 + hand * k, 30.0)
                for k in range(20)]

    base = presets.load_builtin("paper-simulation", overrides={"controller.kind": kind})
    moved = presets.load_builtin("paper-simulation", overrides={
        "controller.kind": kind, "camera.translation_mm": [90.0, -40.0, 1300.0]})
    same = commands(base, 1.0) == commands(moved, 7.0)
    assert same == CONTROLLERS[kind].image_only


@pytest.mark.parametrize("bad", ["12", b"12", (True, False), (1.0,), (1.0, 2.0, 3.0),
                                 (10**400, 0), ("1", "2"), None, 3.0, (np.bool_(True), 1.0)])
def test_reset_and_step_take_two_real_numbers_only(bad) -> None:
    """A string, bools, a wrong length or an int too large for a double is refused, as the C's
    typed arguments would never accept it; a refused reset leaves the controller not reset."""
    ctl = Controller.from_preset("paper-simulation")
    ctl.reset((0.0, 0.0))
    with pytest.raises(ControllerError):
        ctl.step(bad, (1.0, 1.0))
    ctl.step((0.0, 0.0), (1.0, 1.0))  # a refused step changed nothing
    with pytest.raises(ControllerError):
        ctl.reset(bad)
    with pytest.raises(ControllerError, match="reset"):
        ctl.step((0.0, 0.0), (1.0, 1.0))


def test_numpy_and_int_inputs_are_numbers() -> None:
    ctl = Controller.from_preset("paper-simulation")
    ctl.reset(np.array([1, 2]))
    a = ctl.step(np.array([1.0, 2.0]), (np.float32(3.0), 4))
    ctl.reset((1.0, 2.0))
    assert ctl.step((1.0, 2.0), (3.0, 4.0)) == a


def test_overrides_must_be_a_mapping() -> None:
    with pytest.raises(PresetError, match="overrides must map dotted keys"):
        Controller.from_preset("paper-simulation", overrides=["controller.x.k0=80"])


def test_gains_that_would_overflow_are_a_preset_error() -> None:
    with pytest.raises(PresetError, match="omega_o: must be <= 1e\\+06"):
        Controller.from_preset("ladrc-circle", overrides={"controller.ladrc.x.omega_o": 1e200})
    with pytest.raises(PresetError, match="delta0: must be >= 1e-09 .got 9.99989e-321"):
        Controller.from_preset("paper-simulation", overrides={"controller.x.delta0": 1e-320,
                                                              "controller.x.alpha0": 0.01})


def test_a_diverged_step_leaves_the_state_as_it_was() -> None:
    ctl = Controller.from_preset("ladrc-circle")
    ctl.reset((0.0, 0.0))
    ctl.step((1.0, 2.0), (3.0, 4.0))
    before = ctl.state
    with pytest.raises(ControllerError, match="diverged"):
        ctl.step((1.7e308, 0.0), (0.0, 0.0))
    assert ctl.state == before
    with pytest.raises(ControllerError, match="reset"):
        ctl.step((1.0, 2.0), (3.0, 4.0))
