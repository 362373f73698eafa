"""The generated C controller (handeye_core/export/): compiled, and fed recorded noisy runs."""

from __future__ import annotations

import ctypes
import dataclasses
import math
import re
import shutil
import subprocess
import typing
from pathlib import Path

import numpy as np
import pytest

from handeye_core import law_table, presets
from handeye_core.controllers import CONTROLLERS, controller_for
from handeye_core.export import HEADER, SOURCE, c_code, export, exportable_kinds
from handeye_core.trace import INDEX
from tests.helpers import RECORDED_RUNS, recorded_run

CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler: `cc` is not on PATH")
#: C99 with warnings as errors, -Wextra -pedantic too; no contraction.
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2", "-ffp-contract=off"]
GIVEN = [INDEX[k] for k in ("pm_x", "pm_y", "p_ref_x", "p_ref_y")]
COMMANDED = [INDEX["u_x"], INDEX["u_y"]]

#: A test driver: the first measurement resets the controller, then every frame is one step.
DRIVER = r"""
#include "handeye_controller.h"

int replay(long n, const double *in, double *u)
{
    handeye_controller c;
    long k;
    int rc;
    handeye_controller_reset(&c, in[0], in[1]);
    for (k = 0; k < n; k++) {
        rc = handeye_controller_step(&c, in[4 * k], in[4 * k + 1], in[4 * k + 2], in[4 * k + 3],
                                     &u[2 * k], &u[2 * k + 1]);
        if (rc != HANDEYE_CONTROLLER_OK) {
            return rc;
        }
    }
    return 0;
}

/* Per frame: set_limits(lims[5k..5k+4]), step, then tell it what was applied (applied[2k..]). */
int replay_limited(long n, const double *in, const double *lims, const double *applied, double *u)
{
    handeye_controller c;
    long k;
    int rc;
    handeye_controller_reset(&c, in[0], in[1]);
    for (k = 0; k < n; k++) {
        const double *l = &lims[5 * k];
        rc = handeye_controller_set_limits(&c, l[0], l[1], l[2], l[3], l[4]);
        rc = rc ? rc : handeye_controller_step(&c, in[4 * k], in[4 * k + 1], in[4 * k + 2],
                                               in[4 * k + 3], &u[2 * k], &u[2 * k + 1]);
        rc = rc ? rc : handeye_controller_applied(&c, applied[2 * k], applied[2 * k + 1]);
        if (rc != HANDEYE_CONTROLLER_OK) {
            return rc;
        }
    }
    return 0;
}

/* A good step, then one that diverges: the state before and after the diverged step. */
int diverged_state(double *before, double *after)
{
    handeye_controller c;
    double u[2];
    int k, rc;
    handeye_controller_reset(&c, 0.0, 0.0);
    handeye_controller_step(&c, 1.0, 2.0, 3.0, 4.0, &u[0], &u[1]);
    for (k = 0; k < HANDEYE_CONTROLLER_N_STATE; k++) {
        before[k] = c.c[k];
    }
    rc = handeye_controller_step(&c, 1.7e308, 0.0, 0.0, 0.0, &u[0], &u[1]);
    for (k = 0; k < HANDEYE_CONTROLLER_N_STATE; k++) {
        after[k] = c.c[k];
    }
    return rc;
}

/* A ready controller reset on a NaN measurement: the next step's code. */
int refused_reset(void)
{
    handeye_controller c;
    double u[2];
    handeye_controller_reset(&c, 0.0, 0.0);
    handeye_controller_step(&c, 1.0, 2.0, 3.0, 4.0, &u[0], &u[1]);
    handeye_controller_reset(&c, 0.0 / 0.0 * 0.0, 0.0);
    return handeye_controller_step(&c, 1.0, 2.0, 3.0, 4.0, &u[0], &u[1]);
}

int codes(double *u)
{
    handeye_controller c = {{0.0}, 0.0, 0.0, 0, 0u, {0.0}};
    int never = handeye_controller_step(&c, 0.0, 0.0, 1.0, 1.0, &u[0], &u[1]);
    int nan_in, ok, diverged, after;
    handeye_controller_reset(&c, 0.0, 0.0);
    nan_in = handeye_controller_step(&c, 0.0 / 0.0 * 0.0, 0.0, 1.0, 1.0, &u[2], &u[3]);
    ok = handeye_controller_step(&c, 0.0, 0.0, 10.0, 5.0, &u[4], &u[5]);
    diverged = handeye_controller_step(&c, 1.7e308, 0.0, 0.0, 0.0, &u[6], &u[7]);
    after = handeye_controller_step(&c, 0.0, 0.0, 0.0, 0.0, &u[8], &u[9]);
    return never + 10 * nan_in + 100 * ok + 1000 * diverged + 10000 * after;
}
"""


def _write(preset, folder: Path, source: str = "<preset>") -> dict[str, str]:
    files = export(preset, "c", source)
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text)
    return files


def _library(preset, folder: Path, flags: list[str] = CFLAGS) -> ctypes.CDLL:
    """The exported controller and the driver compiled as a shared library (cc -shared)."""
    _write(preset, folder)
    (folder / "driver.c").write_text(DRIVER)
    lib = folder / "controller.so"
    out = subprocess.run([CC, *flags, "-fPIC", "-shared", "-o", str(lib), str(folder / SOURCE),
                          str(folder / "driver.c"), "-lm"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    dll = ctypes.CDLL(str(lib))
    dll.replay.argtypes = [ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]
    dll.codes.argtypes = [ctypes.c_void_p]
    dll.replay_limited.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * 4
    dll.diverged_state.argtypes = [ctypes.c_void_p] * 2
    return dll


def _replay(name: str, folder: Path, flags: list[str] = CFLAGS,
            over: dict | None = None) -> None:
    preset, rows = recorded_run(name, over)
    given = np.ascontiguousarray(rows[:, GIVEN])
    u = np.zeros((len(rows), 2))
    rc = _library(preset, folder, flags).replay(len(rows), given.ctypes.data, u.ctypes.data)
    assert rc == 0
    np.testing.assert_allclose(u, rows[:, COMMANDED], rtol=1e-9, atol=0.0)


@needs_cc
@pytest.mark.parametrize("name", RECORDED_RUNS)
def test_the_c_controller_gives_the_runs_own_commands(name: str, tmp_path: Path) -> None:
    """The C controller, fed the measurements the law was given in a noisy simulated run (after
    the delay line) and its targets, commands what the run commanded at every frame, to a
    relative 1e-9 (square-arm: 20 substeps, a one-frame delay)."""
    _replay(name, tmp_path)


#: The LADRC's exact (zoh) observer: the shipped 1 ms circle, and a 20 ms camera with 3 substeps
#: and a one-frame delay (the observer's gains depend on the substep, written into the C).
ZOH = [{"controller.ladrc.discretisation": "zoh", "scenario.duration_s": 12.0},
       {"controller.ladrc.discretisation": "zoh", "scenario.duration_s": 20.0,
        "camera.frame_period_s": 0.02, "controller.substeps": 3, "camera.delay_frames": 1}]


@needs_cc
@pytest.mark.parametrize("over", ZOH, ids=["1ms", "20ms-substeps-delay"])
def test_the_c_zoh_ladrc_gives_the_runs_own_commands(over, tmp_path: Path) -> None:
    """The exact observer in C commands what its simulated run commanded, to a relative 1e-9."""
    _replay("ladrc-circle", tmp_path, over=over)


#: Runs whose speed limit acts (the anti-windup feeds the law the applied command).
LIMITED = [("paper-simulation", {"robot.speed_limit_mm_s": 100.0, "scenario.duration_s": 12.0}),
           ("ladrc-circle", {"robot.speed_limit_mm_s": 60.0, "controller.substeps": 4,
                             "scenario.duration_s": 12.0}),
           ("paper-simulation", {"robot.speed_limit_mm_s": 100.0, "scenario.duration_s": 12.0,
                                 "controller.feed_applied": False}),
           ("ladrc-circle", {"robot.speed_limit_mm_s": 60.0, "controller.substeps": 4,
                             "scenario.duration_s": 12.0, "controller.ladrc.discretisation": "zoh"})]


@needs_cc
@pytest.mark.parametrize("name,over", LIMITED,
                         ids=["adrc-100", "ladrc-60-substeps", "paper-loop", "ladrc-zoh-60"])
def test_the_c_controller_gives_a_limited_runs_commands(name, over, tmp_path: Path) -> None:
    """Under a speed limit that acts, the C controller commands what the run applied, frame by
    frame (the limit and the anti-windup are in the C, from the preset)."""
    preset, rows = recorded_run(name, over)
    assert np.any(np.hypot(rows[:, COMMANDED[0]], rows[:, COMMANDED[1]])
                  >= 0.999 * preset.robot.speed_limit_mm_s) or not preset.controller.feed_applied
    given = np.ascontiguousarray(rows[:, GIVEN])
    u = np.zeros((len(rows), 2))
    assert _library(preset, tmp_path).replay(len(rows), given.ctypes.data, u.ctypes.data) == 0
    np.testing.assert_allclose(u, rows[:, COMMANDED], rtol=1e-9, atol=0.0)


@needs_cc
@pytest.mark.parametrize("kind", ["adrc", "ladrc", "ladrc-zoh"])
def test_the_c_limits_and_applied_equal_the_python_controllers(kind, tmp_path: Path) -> None:
    """set_limits (a speed and per-axis bounds that change every frame) and applied (a robot
    that did less than it was told) give the C the Python Controller's commands bit for bit."""
    from handeye_core.controller import Controller

    over = {"controller.kind": kind.split("-")[0], "scenario.duration_s": 4.0}
    if kind == "ladrc-zoh":
        over["controller.ladrc.discretisation"] = "zoh"
    preset, rows = recorded_run("paper-simulation", over)
    n = len(rows)
    rng = np.random.default_rng(3)
    lims = np.column_stack([rng.uniform(20, 200, n), -rng.uniform(0, 80, n), rng.uniform(0, 80, n),
                            -rng.uniform(0, 80, n), rng.uniform(0, 80, n)])
    given = np.ascontiguousarray(rows[:, GIVEN])
    ctl = Controller(preset)
    ctl.reset(given[0, :2])
    want, applied = np.zeros((n, 2)), np.zeros((n, 2))
    for k in range(n):
        ctl.set_limits(lims[k, 0], lims[k, 1:])
        want[k] = ctl.step(given[k, :2], given[k, 2:])
        applied[k] = 0.8 * want[k]  # the robot did less
        ctl.applied(applied[k])
    u = np.zeros((n, 2))
    lims, applied = np.ascontiguousarray(lims), np.ascontiguousarray(applied)
    rc = _library(preset, tmp_path).replay_limited(n, given.ctypes.data, lims.ctypes.data,
                                                   applied.ctypes.data, u.ctypes.data)
    assert rc == 0
    assert np.array_equal(u, want)
    assert np.all(np.hypot(u[:, 0], u[:, 1]) <= lims[:, 0] * (1 + 1e-12))


@needs_cc
def test_the_c_turns_contraction_off_itself(tmp_path: Path) -> None:
    """Compiled in GCC's default gnu mode for this CPU (fma where it has one) with contraction
    asked for, the source's own pragma keeps a*b+c rounded twice: without it, this LADRC run
    differs from the simulation by up to 5e-9 relative (measured with GCC 12 on an FMA CPU)."""
    probe = subprocess.run([CC, "-march=native", "-x", "c", "-c", "-o", str(tmp_path / "p.o"),
                            "-"], input="int x;\n", capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"{CC} does not take -march=native")
    _replay("ladrc-circle", tmp_path,
            ["-std=gnu99", "-Wall", "-Werror", "-O3", "-march=native", "-ffp-contract=fast"])


@needs_cc
def test_the_c_return_codes(tmp_path: Path) -> None:
    """Never reset, a NaN measurement, a good step, a command overflowing to inf, a step after it:
    each says so and commands 0."""
    u = np.full(10, 7.0)
    code = _library(presets.load_builtin("ladrc-circle"), tmp_path).codes(u.ctypes.data)
    assert code == 1 + 10 * 2 + 100 * 0 + 1000 * 3 + 10000 * 1
    assert u[4] > 0.0 and u[5] > 0.0
    assert np.all(u[[0, 1, 2, 3, 6, 7, 8, 9]] == 0.0)


@needs_cc
@pytest.mark.parametrize("name", ["ladrc-circle", "paper-simulation"])  # diverges; does not
def test_the_c_and_python_refuse_alike(name: str, tmp_path: Path) -> None:
    """The same inputs through both: a diverged step leaves the state as it was before it (and
    not ready), a ready controller reset on NaN refuses its next step."""
    from handeye_core.controller import Controller, ControllerError

    preset = presets.load_builtin(name)
    dll = _library(preset, tmp_path)
    n = len(controller_for(preset.controller.kind).STATE)
    before, after = np.zeros(n), np.zeros(n)
    rc = dll.diverged_state(before.ctypes.data, after.ctypes.data)
    ctl = Controller(preset)
    ctl.reset((0.0, 0.0))
    ctl.step((1.0, 2.0), (3.0, 4.0))
    py_before = np.array(list(ctl.state.values()))
    diverged = False
    try:
        ctl.step((1.7e308, 0.0), (0.0, 0.0))
    except ControllerError:
        diverged = True
    assert (rc == 3) == diverged  # HANDEYE_CONTROLLER_DIVERGED
    assert np.array_equal(before, py_before)
    assert np.array_equal(after, np.array(list(ctl.state.values())))  # the same state after
    if diverged:
        assert np.array_equal(after, before)  # as it was before the step
    assert dll.refused_reset() == 1  # HANDEYE_CONTROLLER_NOT_RESET
    ctl.reset((0.0, 0.0))
    ctl.step((1.0, 2.0), (3.0, 4.0))
    with pytest.raises(ControllerError):
        ctl.reset((math.nan, 0.0))
    with pytest.raises(ControllerError, match="reset"):
        ctl.step((1.0, 2.0), (3.0, 4.0))


#: Preset text that must reach the C as comment text and nothing else.
HOSTILE = ["*/ int injected = 1; /*", "/* nested", "path *\\\n/ int injected2 = 2;",
           'a "quoted" \\ back', "nul \x00 byte", "non-ASCII \u00e9 \u03c9 \u6f22", "??/ trigraph ??=",
           "line one\nline two\r\n*/"]


@needs_cc
@pytest.mark.parametrize("text", HOSTILE)
def test_preset_text_cannot_break_or_inject_into_the_c(text: str, tmp_path: Path) -> None:
    """A description and a preset path holding comment ends, backslash-newlines, quotes, NUL and
    non-ASCII compile warning-free (-Wall -Wextra -Werror -pedantic) and define no symbol of
    their own."""
    preset = presets.load_builtin("paper-simulation").model_copy()
    preset = preset.model_copy(update={"meta": preset.meta.model_copy(
        update={"description": text})})
    files = export(preset, "c", f"presets/{text}.toml")
    for name, body in files.items():
        (tmp_path / name).write_text(body)
    obj = tmp_path / "c.o"
    out = subprocess.run([CC, *CFLAGS, "-c", "-o", str(obj), str(tmp_path / SOURCE)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    header = subprocess.run([CC, *CFLAGS, "-fsyntax-only", "-x", "c", str(tmp_path / HEADER)],
                            capture_output=True, text=True)
    assert header.returncode == 0, header.stderr
    nm = shutil.which("nm")
    if nm:
        syms = subprocess.run([nm, str(obj)], capture_output=True, text=True).stdout
        assert "injected" not in syms
    assert all(ord(ch) < 128 for body in files.values() for ch in body)


@pytest.mark.parametrize("kind", exportable_kinds())
def test_c_is_c99_with_math_h_only_and_no_allocation(kind: str) -> None:
    preset = presets.load_builtin("paper-simulation", overrides={"controller.kind": kind})
    files = export(preset, "c", "builtin:paper-simulation")
    assert set(files) == {HEADER, SOURCE}
    text = "\n".join(files.values())
    assert re.findall(r"#include\s*(\S+)", text) == ["<math.h>", f'"{HEADER}"']
    assert not re.search(r"\b(malloc|calloc|realloc|free|alloca)\b", text)
    assert all(ord(ch) < 128 for ch in text)


def test_the_digest_and_name_are_in_the_comment() -> None:
    preset = presets.load_builtin("experiment-gains-circle")
    files = export(preset, "c", "builtin:experiment-gains-circle")
    digest = law_table.digest(preset)
    assert "preset:  builtin:experiment-gains-circle" in files[HEADER]
    assert f"digest:  {digest}" in files[HEADER] and digest in files[SOURCE]
    moved = presets.load_builtin("experiment-gains-circle",
                                 overrides={"scenario.duration_s": 5.0, "noise.seed": 3})
    assert law_table.digest(moved) == digest  # what the law does not read is not in it


def _changed(preset, law, name: str):
    """The preset with the law's field ``name`` set to another valid value."""
    value = law_table.field_value(preset, law, name)
    if isinstance(value, bool):
        tries = [not value]
    elif isinstance(value, str):  # a Literal choice: its other choices
        info = law_table.field_model(law, name).model_fields[name.rsplit(".", 1)[-1]]
        tries = [v for v in typing.get_args(info.annotation) if v != value]
    else:
        tries = [value * 0.5, value * 1.5, value + 0.25]
    for new in tries:
        try:
            return presets.preset_from_dict(presets.apply_overrides(
                presets.to_dict(preset), {f"{law.table}.{name}": new}, "test"))
        except presets.PresetError:
            continue
    raise AssertionError(f"no other valid value of {name}")


@pytest.mark.parametrize("kind", exportable_kinds())
def test_every_field_of_the_laws_model_is_in_the_generated_code(kind: str) -> None:
    """A gain in the law's pydantic model that the C does not use fails here: every field is
    named in the constants, and changing it changes the constants the C computes with (and the
    digest). So does the frame period and the substeps."""
    law = controller_for(kind)
    base = presets.load_builtin("paper-simulation", overrides={"controller.kind": kind})
    fields = law_table.law_fields(law)
    assert len(fields) >= 4
    text = export(base, "c")[SOURCE]
    for name in fields:
        assert re.search(rf"\b{re.escape(f'{law.table}.{name}')}\b", text), name
        other = _changed(base, law, name)
        assert export(other, "c")[SOURCE] != text, name
        assert law_table.digest(other) != law_table.digest(base), name
    for key, value in (("controller.substeps", 3), ("camera.frame_period_s", 0.004)):
        other = presets.load_builtin("paper-simulation",
                                     overrides={"controller.kind": kind, key: value})
        assert export(other, "c")[SOURCE] != text, key


def test_a_template_that_forgets_a_gain_stops_the_generation(monkeypatch) -> None:
    from handeye_core.controllers import CONTROLLERS

    law = controller_for("ladrc")
    slots = law.c.SLOTS
    preset = presets.load_builtin("ladrc-circle")

    def use(new_slots: tuple) -> None:
        c = dataclasses.replace(law.c, SLOTS=new_slots)
        monkeypatch.setitem(CONTROLLERS, "ladrc", dataclasses.replace(law, c=c))

    use(tuple(s for s in slots if s.name != "y.omega_c"))
    with pytest.raises(c_code.TemplateMismatch, match=f"names {len(slots) - 1} packed floats"):
        export(preset, "c")
    # as many slots, but one says it carries another field: y.omega_c is carried by none
    use(tuple(dataclasses.replace(s, name="y.b0") if s.name == "y.omega_c" else s
              for s in slots))
    with pytest.raises(c_code.TemplateMismatch, match="y.omega_c"):
        export(preset, "c")


@pytest.mark.parametrize("kind", [k for k in CONTROLLERS if k not in exportable_kinds()])
def test_other_laws_are_refused_in_one_line(kind: str) -> None:
    preset = presets.load_builtin("paper-simulation", overrides={"controller.kind": kind})
    with pytest.raises(presets.PresetError) as exc:
        export(preset, "c", "p.toml")
    (line,) = exc.value.problems
    assert line.startswith("p.toml: controller.kind") and ", ".join(exportable_kinds()) in line
