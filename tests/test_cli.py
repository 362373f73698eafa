"""The command line: run, validate, schema and their exit codes."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from handeye_core import presets
from handeye_core.trace import COLUMNS

REPO = Path(__file__).resolve().parent.parent


def test_run_json_and_csv_trace(tmp_path, capsys):
    out = tmp_path / "trace.csv"
    assert main(["run", "paper-simulation", "--duration", "2", "--seed", "3",
                 "--set", "controller.x.k0=70", "--out", str(out), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["status"] == "finished" and metrics["steps"] == 2000
    with out.open() as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == COLUMNS and len(rows) == 2001
    required = {"t", "p_x", "p_y", "pm_x", "pm_y", "p_ref_x", "p_ref_y", "u_x", "u_y",
                "w_x", "w_y", "w_z", "z1_x", "z2_x", "z3_x", "z1_y", "z2_y", "z3_y"}
    assert required <= set(rows[0])
    assert float(rows[1][0]) == 0.0 and float(rows[2][0]) == pytest.approx(0.001)


def test_run_npz_trace_and_overrides_take_effect(tmp_path, capsys):
    out = tmp_path / "trace.npz"
    assert main(["run", "paper-simulation", "--duration", "1", "--set", "noise.sigma_px=0",
                 "--out", str(out)]) == 0
    data = np.load(out)
    assert set(data.files) == set(COLUMNS)
    np.testing.assert_array_equal(data["pm_x"], data["p_x"])  # sigma 0: measurement is the truth
    assert "catch-up time" in capsys.readouterr().out


@pytest.mark.parametrize("argv,expected", [
    (["run", "nope"], "nope: unknown preset"),
    (["run", "paper-simulation", "--set", "controller.x.delta0=-1.0"],
     "builtin:paper-simulation: controller.x.delta0: must be > 0 (got -1.0)"),
    (["run", "paper-simulation", "--set", "sim.dt_s=nan"], "sim.dt_s: must be a finite number"),
    (["run", "paper-simulation", "--set", "novalue"], "--set novalue: must be KEY=VALUE"),
    (["run", "paper-simulation", "--out", "trace.txt"], "trace files end in .csv or .npz"),
])
def test_bad_input_exits_2_with_one_clear_line(argv, expected, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert expected in captured.err
    assert "Traceback" not in captured.err


def test_diverging_run_exits_1_with_its_time(capsys):
    assert main(["run", "paper-simulation", "--set", "controller.x.j_hat=-0.9",
                 "--set", "controller.y.j_hat=-0.9", "--json"]) == 1
    m = json.loads(capsys.readouterr().out)
    assert m["status"] == "diverged" and m["diverged_at_s"] > 0 and m["steady_rms_px"] == [None, None]


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


def test_validate_exit_codes(tmp_path, capsys):
    good = presets.builtin_text("paper-experiment")
    ok = _write(tmp_path, "ok.toml", good)
    strict = _write(tmp_path, "strict.toml", good.replace("max_reach_s = 2.0", "max_reach_s = 0.5"))
    broken = _write(tmp_path, "broken.toml", good.replace("alpha0 = 0.5", "alpha0 = 2.0", 1))
    assert main(["validate", str(ok)]) == 0
    assert "1 passed, 0 failed" in capsys.readouterr().out
    assert main(["validate", str(ok), str(strict)]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "max_reach_s 1.6 > 0.5" in out
    assert main(["validate", str(ok), str(broken)]) == 2
    err = capsys.readouterr().err
    assert f"{broken}: controller.x.alpha0: must be <= 1 (got 2.0)" in err


def test_validate_defaults_to_builtins_and_the_presets_folder(tmp_path, capsys):
    _write(tmp_path, "extra.toml", presets.builtin_text("paper-experiment").replace(
        "seed = 0", "seed = 4"))
    assert main(["validate", "--presets-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for name in presets.builtin_names():
        assert name in out
    assert "extra.toml" in out


def test_schema_describes_every_section_with_units(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert {"controller", "camera", "robot", "scenario", "noise", "sim", "expect"} <= set(schema["properties"])
    gains = schema["$defs"]["AxisGains"]
    assert gains["additionalProperties"] is False
    assert "[px]" in gains["properties"]["delta0"]["description"]
    assert gains["properties"]["delta0"]["exclusiveMinimum"] == 0


#: pip errors that mean "the package index cannot be reached", not "the package is broken".
_OFFLINE = ("No matching distribution found", "Could not find a version", "NewConnectionError",
            "Max retries exceeded", "Temporary failure in name resolution", "Network is unreachable",
            "Could not fetch URL", "ConnectTimeout", "ReadTimeoutError")


@pytest.mark.slow
def test_wheel_install_finds_builtin_presets_outside_the_repo(tmp_path):
    """Build a wheel, install it with its dependencies into a fresh venv of its own (nothing
    inherited), and run the command from a folder that is not the repository.

    The install runs this interpreter's pip (``pip --python``), so it reads the same pip
    configuration and index as the install the tests run in. When that index cannot be reached,
    the test skips and names pip's error.
    """
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                    "-w", str(wheels), str(REPO)], check=True, capture_output=True)
    env_dir = tmp_path / "venv"
    venv.create(env_dir, system_site_packages=False, with_pip=False)
    py = env_dir / "bin" / "python"
    wheel = next(wheels.glob("handeye-*.whl"))
    # Every module of the two packages is in the wheel (a subpackage missing from pyproject's
    # list installs without error and fails only when the dashboard imports it).
    with zipfile.ZipFile(wheel) as whl:
        packed = set(whl.namelist())
    sources = {str(f.relative_to(REPO)) for pkg in ("app", "handeye_core")
               for f in (REPO / pkg).rglob("*.py") if "__pycache__" not in f.parts}
    assert sources - packed == set(), "modules left out of the wheel (pyproject's packages)"
    res = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install",
                          "--no-input", str(wheel)], capture_output=True, text=True)
    if res.returncode != 0:
        errors = [line for line in res.stderr.splitlines() if line.startswith("ERROR")]
        cause = errors[-1] if errors else (res.stderr.strip().splitlines() or ["?"])[-1]
        if "no such option: --python" in res.stderr:
            pytest.skip(f"this pip cannot install into another interpreter: {cause}")
        if any(mark in res.stderr for mark in _OFFLINE):
            pytest.skip(f"the wheel's dependencies cannot be fetched from pip's index: {cause}")
        pytest.fail(f"installing the wheel failed: {res.stderr[-2000:]}")
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {**os.environ, "HOME": str(tmp_path), "PYTHONPATH": ""}
    env.pop("VIRTUAL_ENV", None)
    res = subprocess.run([env_dir / "bin" / "handeye-dashboard", "run", "paper-experiment", "--json"],
                         cwd=work, capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["status"] == "reached"
    where = subprocess.run([py, "-c", "import handeye_presets, tomli_w, viser; "
                                      "print(handeye_presets.__file__, tomli_w.__file__)"],
                           cwd=work, capture_output=True, text=True, env=env)
    assert where.returncode == 0, where.stderr
    assert all(path.startswith(str(env_dir)) for path in where.stdout.split())


def test_sweep_writes_one_row_per_point_and_seed_equal_to_single_runs(tmp_path, capsys):
    out = tmp_path / "sweep.csv"
    assert main(["sweep", "paper-simulation", "--grid", "controller.x.k0=log:20:80:3",
                 "--seeds", "2", "--set", "scenario.duration_s=12", "--set", "metrics.settle_s=6",
                 "--out", str(out)]) == 0
    with out.open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 3 * 2
    assert [float(r["controller.x.k0"]) for r in rows[::2]] == pytest.approx([20.0, 40.0, 80.0])
    from handeye_core.sim import Simulation

    row = rows[3]  # k0 = 40, the second seed
    single = Simulation(presets.resolve("paper-simulation", overrides={
        "controller.x.k0": float(row["controller.x.k0"]), "noise.seed": int(row["seed"]), "scenario.duration_s": 12.0,
        "metrics.settle_s": 6.0})[1]).run().metrics
    assert float(row["steady_rms_px_x"]) == pytest.approx(single.steady_rms_px[0], rel=1e-9)
    assert float(row["catch_up_s"]) == pytest.approx(single.catch_up_s)


@pytest.mark.parametrize("argv,expected", [
    (["sweep", "paper-simulation", "--grid", "controller.x.kk=1:2:3", "--out", "s.csv"],
     "controller.x.kk: unknown key"),
    (["sweep", "paper-simulation", "--grid", "controller.x.k0=10:1", "--out", "s.csv"],
     "must be KEY=START:STOP:N"),
    (["sweep", "paper-simulation", "--grid", "controller.x.k0=1:2:3", "--out", "s.txt"],
     "written as .csv"),
    (["tune", "ibvs-circle", "--out", "t.toml"], "tune needs an ADRC preset"),
    (["tune", "paper-simulation", "--gains", "noise.seed", "--out", "t.toml"],
     "not a tunable number"),
])
def test_sweep_and_tune_bad_input_exit_2(argv, expected, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_tune_writes_a_valid_preset_that_records_its_origin(tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    # --write-unchanged: the file is written even when 2 s on a loaded machine found nothing better
    assert main(["tune", "paper-simulation", "--gains", "controller.*.k0", "--budget-s", "2",
                 "--duration", "12", "--seeds", "1", "--write-unchanged", "--out", str(out)]) == 0
    tuned = presets.load(out)
    assert tuned.meta.tuned is not None and tuned.meta.tuned.base == "builtin:paper-simulation"
    assert tuned.meta.tuned.cost_after <= tuned.meta.tuned.cost_before
    assert tuned.controller.x.k0 == tuned.controller.y.k0  # controller.* ties the axes
    base = presets.load_builtin("paper-simulation")
    assert tuned.controller.x.model_copy(update={"k0": base.controller.x.k0}) == base.controller.x


def test_validate_refuses_a_fifo_and_a_directory_in_the_folder_without_blocking(
        tmp_path, capsys, monkeypatch):
    import threading

    os.mkfifo(tmp_path / "x.toml")
    (tmp_path / "d.toml").mkdir()
    _write(tmp_path, "ok.toml", presets.builtin_text("paper-experiment"))
    monkeypatch.setattr(presets, "builtin_names", lambda: [])  # only the folder, to stay quick
    codes: list[int] = []
    t = threading.Thread(target=lambda: codes.append(main(["validate", "--presets-dir",
                                                           str(tmp_path)])), daemon=True)
    t.start()
    t.join(timeout=30)
    assert codes == [2], "validate blocked on the FIFO"
    captured = capsys.readouterr()
    assert f"{tmp_path / 'x.toml'}: cannot read: a FIFO, not a preset file" in captured.err
    assert f"{tmp_path / 'd.toml'}: cannot read: a directory, not a preset file" in captured.err
    assert "1 passed, 2 failed" in captured.out


@pytest.mark.parametrize("item,expected", [
    ("controller.x.k0=true", "controller.x.k0: must be a number, not true or false (got true)"),
    ("controller.x.kO=60", "controller.x.kO: unknown key (did you mean k0?)"),
    ("nosie.seed=3", "nosie: unknown section (did you mean noise?)"),
])
def test_set_reports_booleans_and_unknown_keys_with_a_suggestion(item, expected, capsys):
    assert main(["run", "paper-simulation", "--set", item]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"builtin:paper-simulation: {expected}"]


def test_schema_out_keeps_the_files_mode(tmp_path):
    out = tmp_path / "schema.json"
    out.write_text("{}")
    out.chmod(0o640)
    assert main(["schema", "--out", str(out)]) == 0
    assert out.stat().st_mode & 0o777 == 0o640 and "properties" in out.read_text()



#: Heavy imports a command must not load unless it uses them (a warm `run` is mostly imports).
HEAVY = ("scipy.optimize", "scipy.spatial", "scipy.sparse", "matplotlib", "dask", "distributed")

_LOADED = f"""
import sys
from app.cli.main import main
code = main(sys.argv[1:])
print(sorted({{m.split(".")[0] if m.split(".")[0] != "scipy" else ".".join(m.split(".")[:2])
              for m in sys.modules}} & set({HEAVY!r})))
sys.exit(code)
"""


def _heavy_loaded(argv: list[str]) -> list[str]:
    """The HEAVY modules loaded by ``handeye-dashboard ARGV`` in a fresh interpreter."""
    proc = subprocess.run([sys.executable, "-c", _LOADED, *argv], capture_output=True, text=True,
                          timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1].replace("'", '"'))


@pytest.mark.parametrize("argv", [["run", "--help"], ["run", "square-arm", "--duration", "0.05"],
                                  ["validate", "--help"], ["serve", "--help"]])
def test_a_command_imports_only_what_it_uses(argv):
    """Each subcommand's module is imported when it is dispatched, and the run path uses
    handeye_core.rotations: `run` (arm kinematics included) loads no optimiser, no
    scipy.spatial, no plotting and no cluster code."""
    assert _heavy_loaded(argv) == []


def test_the_import_check_sees_a_command_that_does_use_them(tmp_path):
    """The same check, on a command that needs scipy.optimize: a short tune."""
    argv = ["tune", "paper-simulation", "--gains", "controller.*.k0", "--budget-s", "20",
            "--generations", "1", "--duration", "0.2", "--seeds", "1",
            "--set", "metrics.settle_s=0.1",  # runs past the settle time: a tune that can work
            "--write-unchanged", "--out", str(tmp_path / "t.toml")]
    assert "scipy.optimize" in _heavy_loaded(argv)


@pytest.mark.parametrize("command", [["run"], ["validate"], ["sweep", "--grid",
                                                              "controller.*.k0=50:60:2",
                                                              "--out", "never.csv"]])
def test_a_misspelt_preset_name_gets_a_did_you_mean(command, capsys) -> None:
    argv = [command[0], "paper-simulaton", *command[1:]]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "paper-simulaton: unknown preset (did you mean paper-simulation?)" in err
    assert "Traceback" not in err


def test_run_says_the_measurement_and_the_frames_and_steps(capsys) -> None:
    # square-arm: a camera frame every 20 ms over 1 ms integration steps
    assert main(["run", "square-arm", "--duration", "2"]) == 0
    out = capsys.readouterr().out
    assert "projection" in out.split("measurement", 1)[1].splitlines()[0]
    assert "2.000 s: 100 camera frames of 20 ms (2000 integration steps of 1 ms)" in out
    assert main(["run", "square-arm", "--duration", "2", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert (data["measure"], data["frames"], data["integration_steps"]) == ("projection", 100, 2000)


def test_run_in_image_mode_says_so_and_counts_the_lost_frames(tmp_path, capsys) -> None:
    # The target's circle leaves the image (radius 400 px > 256 px half-height): frames without
    # a detection, ridden through; the trace's own "lost" column counts them.
    out = tmp_path / "t.npz"
    argv = ["run", "paper-simulation", "--duration", "4", "--set", "camera.measure=image",
            "--set", "scenario.circle.radius_px=400", "--set", "camera.max_lost_frames=100000",
            "--set", "camera.frame_period_s=0.02", "--out", str(out)]
    assert main(argv) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("measurement"))
    lost = int(np.load(out)["lost"].sum())
    assert lost > 10
    assert "image" in line and f"{lost} lost frame(s) of 200" in line


def test_run_and_validate_say_a_run_ends_before_the_steady_window(tmp_path, capsys) -> None:
    assert main(["run", "paper-simulation", "--duration", "5"]) == 0
    out = capsys.readouterr().out
    rms = next(x for x in out.splitlines() if x.startswith("steady RMS"))
    assert "no steady window" in rms and "metrics.settle_s = 10 s" in rms
    assert main(["validate", "paper-experiment"]) == 0  # stops on reaching at 1.6 s
    assert "no steady window: the run covered 1.6 s" in capsys.readouterr().out


def test_sweep_png_draws_the_heat_map_of_the_csv(tmp_path, capsys) -> None:
    """The PNG's darkest cell is the CSV's lowest steady RMS (worse axis), and its brightest
    the highest: read back with OpenCV, against the rows written."""
    import cv2

    from app.gui.widgets import heatmap

    csv_path, png = tmp_path / "s.csv", tmp_path / "s.png"
    assert main(["sweep", "paper-simulation", "--set", "scenario.duration_s=11",
                 "--grid", "controller.*.k0=log:20:200:3", "--grid", "controller.*.r=log:5:100:3",
                 "--out", str(csv_path), "--png", str(png)]) == 0
    with csv_path.open() as handle:
        rows = list(csv.DictReader(handle))
    worse = [max(float(r["steady_rms_px_x"]), float(r["steady_rms_px_y"])) for r in rows]
    img = cv2.imread(str(png))[:, :, ::-1]
    lo, hi = min(worse), max(worse)
    log = hi / lo > 10
    for value in (lo, hi):
        t = (np.log10(value / lo) / np.log10(hi / lo)) if log else (value - lo) / (hi - lo)
        colour = heatmap.colour_map(np.array(t))
        assert np.all(img == colour, axis=2).sum() > 100  # a whole cell of that colour
    assert "heat map of steady_rms_px" in capsys.readouterr().err


@pytest.mark.parametrize("extra", [["--png-colour-bottom", "0", "--png-colour-top", "100"],
                                   ["--png-colour-top", "30"]], ids=["linear", "log-top"])
def test_two_sweeps_pngs_share_a_fixed_colour_scale(tmp_path, extra) -> None:
    """On a fixed scale each cell's colour is its value's place between bottom and top
    (linear from 0, or log from top / 100 as the dashboard's Map colour top), whatever the other
    cells of its sweep: two sweeps of different ranges read on one colour bar."""
    import cv2

    from app.gui.widgets import heatmap

    for n, grid in enumerate(("controller.*.k0=log:20:60:3", "controller.*.k0=log:80:200:3")):
        csv_path, png = tmp_path / f"s{n}.csv", tmp_path / f"s{n}.png"
        assert main(["sweep", "paper-simulation", "--set", "scenario.duration_s=11",
                     "--grid", grid, "--out", str(csv_path), "--png", str(png), *extra]) == 0
        with csv_path.open() as handle:
            worse = [max(float(r["steady_rms_px_x"]), float(r["steady_rms_px_y"]))
                     for r in csv.DictReader(handle)]
        img = cv2.imread(str(png))[:, :, ::-1]
        for value in worse:
            if extra[0] == "--png-colour-bottom":
                t = min(1.0, value / 100.0)
            else:
                t = float(np.clip(np.log10(value / 0.3) / np.log10(100.0), 0.0, 1.0))
            colour = heatmap.colour_map(np.array(t))
            assert np.all(img == colour, axis=2).sum() > 100, (value, t)  # a whole cell


@pytest.mark.parametrize("extra,expected", [
    (["--png", "m.png", "--png-colour-bottom", "5", "--png-colour-top", "5"],
     "--png-colour-bottom 5: must be below --png-colour-top 5"),
    (["--png", "m.png", "--png-colour-bottom", "9", "--png-colour-top", "3"],
     "--png-colour-bottom 9: must be below --png-colour-top 3"),
    (["--png", "m.png", "--png-colour-bottom", "1"], "give --png-colour-top too"),
    (["--png", "m.png", "--png-colour-top", "0"], "--png-colour-top 0: must be > 0"),
    (["--png-colour-top", "30"], "are for --png"),
])
def test_a_colour_scale_that_cannot_be_drawn_is_one_line_and_exit_2(tmp_path, capsys, extra,
                                                                    expected) -> None:
    argv = ["sweep", "paper-simulation", "--grid", "controller.*.k0=50:60:2",
            "--out", str(tmp_path / "s.csv"), *extra]
    argv = [a if not a.endswith(".png") else str(tmp_path / a) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and len(err.splitlines()) == 1, err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("extra,expected", [
    (["--png", "map.jpg"], "--png"),
    (["--png", "m.png", "--grid", "noise.sigma_px=0:1:2"], "--png: a heat map shows 1 or 2 keys"),
    (["--png", "m.png", "--set", "scenario.duration_s=5"], "metrics.settle_s"),
])
def test_a_bad_sweep_png_is_one_line_and_exit_2(tmp_path, capsys, extra, expected) -> None:
    argv = ["sweep", "paper-simulation", "--grid", "controller.*.k0=50:60:2",
            "--grid", "controller.*.r=20:30:2", "--out", str(tmp_path / "s.csv"), *extra]
    argv = [a if not a.endswith((".png", ".jpg")) else str(tmp_path / a) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err
    assert not (tmp_path / "s.csv").exists() and not (tmp_path / "m.png").exists()
