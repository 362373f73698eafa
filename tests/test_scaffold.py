"""The command-line scaffold (app.cli.scaffold): preset arguments, their resolution, long jobs."""

from __future__ import annotations

import argparse

import pytest

from app.cli.scaffold import (LongJob, add_preset_arguments, long_job, overrides, progress_bar,
                              resolve_preset, resolve_presets)
from app.runtime.cluster import add_cluster_arguments
from handeye_core import presets


def parser(**kw) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_preset_arguments(p, **kw)
    add_cluster_arguments(p)
    return p


def test_set_and_the_shortcuts_become_overrides_of_the_resolved_preset() -> None:
    args = parser(shortcuts=True).parse_args(
        ["paper-simulation", "--duration", "2.5", "--seed", "7", "--set", "controller.x.k0=80"])
    assert overrides(args) == {"controller.x.k0": 80, "scenario.duration_s": 2.5, "noise.seed": 7}
    source, p = resolve_preset(args)
    base = presets.load_builtin("paper-simulation")
    assert (p.scenario.duration_s, p.noise.seed, p.controller.x.k0) == (2.5, 7, 80.0)
    assert p.controller.y.k0 == base.controller.y.k0 and "paper-simulation" in source


def test_without_shortcuts_a_command_s_own_duration_is_not_an_override() -> None:
    p = parser()
    p.add_argument("--duration", type=float)  # e.g. tune's length of each tuning run
    args = p.parse_args(["paper-simulation", "--duration", "3"])
    assert overrides(args) == {}


def test_every_preset_of_a_many_preset_command_takes_the_same_overrides(tmp_path) -> None:
    args = parser(many="+").parse_args(["paper-simulation", "ibvs-circle",
                                        "--set", "noise.seed=11"])
    loaded = resolve_presets(args)
    assert [n for n, _, _ in loaded] == ["paper-simulation", "ibvs-circle"]
    assert all(p.noise.seed == 11 for _, _, p in loaded)
    bad = parser().parse_args(["paper-simulation", "--set", "controller.x.k0=-1"])
    with pytest.raises(presets.PresetError, match="controller.x.k0"):
        resolve_preset(bad)


def test_a_long_job_refuses_bad_cluster_arguments_before_its_banner(capsys) -> None:
    args = parser().parse_args(["paper-simulation", "--workers", "0"])
    with pytest.raises(presets.PresetError, match="--workers 0"):
        with long_job(args, "sweep", "sweep banner"):
            pytest.fail("the job must not start")
    assert "sweep banner" not in capsys.readouterr().err


def test_a_long_job_in_process_prints_its_banner_and_throttles_progress(capsys) -> None:
    args = parser().parse_args(["paper-simulation"])
    with long_job(args, "sweep", "sweep banner") as job:
        assert job.executor is None and not job.interrupted()
        report = job.runs_progress(10)
        assert report(0.5) is False  # the first report prints at once
        assert report(0.6) is False  # within PROGRESS_EVERY_S: not printed
    err = capsys.readouterr().err
    assert err.startswith("sweep banner\n")
    assert "5/10 runs" in err and "6/10 runs" not in err


def test_progress_stops_the_job_once_ctrl_c_was_pressed(capsys) -> None:
    hit = [False]
    job = LongJob(None, lambda: hit[0])
    report = job.progress(lambda x: f"at {x}", every_s=1e9)
    assert report(1) is False
    hit[0] = True
    assert report(2) is True  # printed although throttled: the last state before stopping
    assert capsys.readouterr().err.endswith("\rat 2")
    assert progress_bar(0.5, 4) == "[##..]" and progress_bar(2.0, 2) == "[##]"
