"""`handeye-dashboard export` (app/cli/export.py): files written, bad input one line and exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.cli.main import main
from handeye_core import law_table, presets


def test_export_writes_the_header_and_source(tmp_path: Path, capsys) -> None:
    out = tmp_path / "new" / "robot"
    assert main(["export", "experiment-gains-circle", "--lang", "c", "--out", str(out),
                 "--set", "controller.y.k0=300"]) == 0
    preset = presets.load_builtin("experiment-gains-circle",
                                  overrides={"controller.y.k0": 300.0})
    header = (out / "handeye_controller.h").read_text()
    source = (out / "handeye_controller.c").read_text()
    assert law_table.digest(preset) in header and "builtin:experiment-gains-circle" in header
    assert "300.0, /* p[29] controller.y.k0:" in source
    printed = capsys.readouterr().out
    assert f"wrote {out / 'handeye_controller.c'}" in printed
    assert sorted(p.name for p in out.iterdir()) == ["handeye_controller.c", "handeye_controller.h"]


def test_export_finds_a_preset_in_the_presets_folder(tmp_path: Path) -> None:
    (tmp_path / "my-gains.toml").write_text(presets.builtin_text("ladrc-circle"))
    assert main(["export", "my-gains", "--presets-dir", str(tmp_path), "--lang", "c",
                 "--out", str(tmp_path / "c")]) == 0
    assert '"ladrc"' in (tmp_path / "c" / "handeye_controller.h").read_text()


@pytest.mark.parametrize("args, says", [
    (["ibvs-circle", "--lang", "c"], "controller.kind = 'ibvs'"),
    (["broyden-circle", "--lang", "c"], "supported: adrc, ladrc"),
    (["paper-simulation", "--lang", "rust"], "invalid choice: 'rust'"),
    (["paper-simulation"], "required: --lang"),
    (["no-such", "--lang", "c"], "unknown preset"),
    (["paper-simulation", "--lang", "c", "--set", "controller.x.j_hat=0"], "must not be 0"),
])
def test_bad_input_is_one_line_and_exit_2(args: list[str], says: str, tmp_path: Path,
                                          capsys) -> None:
    out = tmp_path / "out"
    assert main(["export", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0]
    assert not out.exists()  # refused before anything was written


@pytest.mark.parametrize("make, says", [
    (lambda p: p.write_text("x"), "is not a folder"),
    (lambda p: (p.parent / "file").write_text("x"), "cannot create the folder"),
])
def test_an_out_that_cannot_be_written_is_one_line_and_exit_2(make, says: str, tmp_path: Path,
                                                              capsys) -> None:
    target = tmp_path / "out"
    make(target)
    bad = target if says == "is not a folder" else tmp_path / "file" / "sub"
    assert main(["export", "paper-simulation", "--lang", "c", "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0] and str(bad) in err[0]
