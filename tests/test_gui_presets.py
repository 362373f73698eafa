"""The Presets tab (app/gui/panels/presets.py): user presets apart from built-ins, names Save
accepts, the [expect] written on save, bad folder entries, bounded uploads, read-only folders."""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path

import pytest

from app.gui.dashboard import Dashboard
from app.gui.panels.presets import BUILTIN_SUFFIX, free_name
from handeye_core import presets as store
from handeye_core.metrics import check_expect
from handeye_core.params import ExpectParams
from handeye_core.sim import Simulation
from helpers import RecordingClient


def short(dash: Dashboard) -> None:
    """A 12 s run keeps the measurement on save quick (and still past metrics.settle_s)."""
    assert dash.editor.change({"scenario.duration_s": 12.0}) == []


def test_both_groups_are_listed_and_labelled(dash: Dashboard, tmp_path: Path) -> None:
    store.save(store.load_builtin("ladrc-circle"), tmp_path / "mine.toml")
    dash.presets.refresh()
    opts = dash.presets.dropdown.options
    assert opts[0] == "mine"
    assert opts[1:] == tuple(f"{n}{BUILTIN_SUFFIX}" for n in store.builtin_names())
    groups = dash.presets.groups.content
    assert f"**Your presets** (`{tmp_path}`): `mine`" in groups
    assert "**Built-in** (read-only): `broyden-circle`" in groups


def test_the_name_box_only_suggests_names_save_accepts(dash: Dashboard, client: RecordingClient,
                                                       tmp_path: Path) -> None:
    for name in store.builtin_names():
        suggestion = free_name(name, tmp_path)
        assert suggestion == f"my-{name}" and suggestion not in store.builtin_names()
        store.safe_preset_path(tmp_path, suggestion)  # a plain file name
    dash.presets.dropdown.value = "paper-simulation-tuned (built-in)"
    assert dash.presets.load_selected(client)
    assert dash.presets.name.value == "my-paper-simulation-tuned"
    short(dash)
    assert dash.presets.request_save(dash.presets.name.value, client) == "saved"
    assert (tmp_path / "my-paper-simulation-tuned.toml").is_file()
    assert dash.presets.dropdown.value == "my-paper-simulation-tuned"  # the saved one is selected
    dash.presets.dropdown.value = "paper-simulation-tuned (built-in)"
    assert dash.presets.load_selected(client)  # the built-in again: that name is now taken
    assert dash.presets.name.value == "my-paper-simulation-tuned-2"
    dash.presets.download(client)
    assert client.downloads[-1][0] == "my-paper-simulation-tuned-2.toml"
    # Your own preset keeps its name: saving over it asks first, it is never refused.
    dash.presets.dropdown.value = "my-paper-simulation-tuned"
    assert dash.presets.load_selected(client)
    assert dash.presets.name.value == "my-paper-simulation-tuned"
    assert dash.presets.request_save(dash.presets.name.value, client) == "confirm"


def test_save_writes_an_expect_measured_by_a_fresh_run(dash: Dashboard, client: RecordingClient,
                                                       tmp_path: Path) -> None:
    short(dash)
    dash.gains.controls["controller.x.k0"].handles[0].value = 150.0  # builtin [expect] fails now
    old = os.umask(0o022)
    try:
        assert dash.presets.request_save("my-k0-150", client) == "saved"
    finally:
        os.umask(old)
    path = tmp_path / "my-k0-150.toml"
    assert path.stat().st_mode & 0o777 == 0o644
    saved = store.load(path)
    assert saved.expect != store.load_builtin("paper-simulation").expect
    assert saved.expect.max_chatter_mm_s2 is not None and saved.expect.max_catch_up_s is not None
    checks = check_expect(Simulation(saved).run().metrics, saved.expect)  # what validate does
    assert all(c.ok for c in checks), checks
    assert "# [expect] measured on save by a fresh headless run" in path.read_text()
    assert dash.editor.preset == saved  # the screen shows the saved [expect]: nothing "differs"
    assert "on screen = loaded" in dash.presets.status.content
    assert "my-k0-150" in dash.presets.dropdown.options  # listed as yours, not as a built-in


def test_keep_loaded_expect_saves_it_unchanged(dash: Dashboard, client: RecordingClient,
                                               tmp_path: Path) -> None:
    builtin = store.load_builtin("paper-simulation")
    assert not dash.presets.keep_expect.disabled  # paper-simulation has an [expect]
    dash.presets.keep_expect.value = True
    dash.gains.controls["controller.x.k0"].handles[0].value = 70.0
    assert dash.presets.request_save("kept", client) == "saved"
    text = (tmp_path / "kept.toml").read_text()
    assert store.load(tmp_path / "kept.toml").expect == builtin.expect
    assert "# [expect] kept as written in paper-simulation" in text
    # A preset without an [expect] has nothing to keep: the box is off and disabled.
    bare = store.to_dict(builtin)
    bare.pop("expect")
    import tomli_w
    assert dash.presets.upload("bare.toml", tomli_w.dumps(bare).encode(), client)
    assert dash.presets.keep_expect.disabled and not dash.presets.keep_expect.value
    assert dash.editor.loaded.expect == ExpectParams()


def test_a_save_to_a_read_only_folder_is_one_line_without_traceback(
        dash: Dashboard, client: RecordingClient, tmp_path: Path, monkeypatch, caplog) -> None:
    def refuse(preset, path, comment=""):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(store, "save", refuse)
    short(dash)
    caplog.set_level(logging.INFO)
    assert dash.presets.request_save("mine", client) == "refused"
    title, body = client.notes[-1]
    assert title == "Not saved" and body == f"{tmp_path / 'mine.toml'}: Permission denied"
    records = [r for r in caplog.records if "not saved" in r.getMessage()]
    assert len(records) == 1 and records[0].exc_info is None
    assert records[0].levelno == logging.WARNING


def test_bad_folder_entries_are_listed_and_refused_without_blocking(
        dash: Dashboard, client: RecordingClient, tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "x.toml")
    (tmp_path / "paper-simulation.toml").mkdir()
    dash.presets.refresh()
    assert {"x", "paper-simulation", "paper-simulation (built-in)"} <= set(
        dash.presets.dropdown.options)
    for choice, kind in (("x", "a FIFO"), ("paper-simulation", "a directory")):
        dash.presets.dropdown.value = choice
        result: list[bool] = []
        t = threading.Thread(target=lambda: result.append(dash.presets.load_selected(client)),
                             daemon=True)
        t.start()
        t.join(timeout=10)
        assert result == [False], f"Load of {choice} blocked or succeeded"
        assert kind in client.notes[-1][1]


def test_uploads_are_bounded_and_named_sensibly(dash: Dashboard, client: RecordingClient) -> None:
    before = dash.editor.preset
    big = b"# " + b"x" * (store.MAX_BYTES + 1)
    assert not dash.presets.upload("big.toml", big, client)
    assert client.notes[-1][1].count("\n") == 0 and "too large" in client.notes[-1][1]
    deep = ("v = " + "{a = " * 3000 + "1" + "}" * 3000).encode()
    assert not dash.presets.upload("deep.toml", deep, client)
    assert "nested too deeply" in client.notes[-1][1]
    typo = store.builtin_text("paper-simulation").replace("k0 = 60.0", "kO = 60.0", 1)
    assert not dash.presets.upload("typo.toml", typo.encode(), client)
    assert "controller.x.kO: unknown key (did you mean k0?)" in client.notes[-1][1]
    assert dash.editor.preset == before
    assert dash.presets.upload("paper-simulation.toml",
                               store.builtin_text("paper-simulation").encode(), client)
    assert dash.presets.name.value == "my-paper-simulation"
    assert dash.presets.upload("bad name (1).toml",
                               store.builtin_text("paper-simulation").encode(), client)
    assert dash.presets.name.value == "bad-name-1"


def test_a_saved_preset_has_its_own_description_and_a_session_its_presets_name(
        dash: Dashboard, client: RecordingClient, tmp_path: Path) -> None:
    short(dash)
    dash.gains.controls["controller.x.k0"].handles[0].value = 120.0
    assert dash.presets.request_save("my-k0", client) == "saved"
    saved = store.load(tmp_path / "my-k0.toml")
    assert saved.meta.description == (
        "based on paper-simulation: x.k0 60 → 120, scenario.duration_s 60 → 12")
    # Load another preset: the session recorded from then on is named after it.
    dash.presets.dropdown.value = "ibvs-circle (built-in)"
    assert dash.presets.load_selected(client)
    dash.runner.tick(0.05)
    assert dash.runner.session_snapshot().name == "ibvs-circle"
    assert dash.runner.session_snapshot().start == dash.editor.preset
    dash.session.download(client)
    assert client.downloads[-1][0] == "ibvs-circle-session.toml"


def test_a_deep_or_huge_session_upload_is_refused_in_the_tab(dash, client) -> None:
    """Nesting and size are checked before the session is parsed: the tab says why, nothing
    changes (a deep session once raised RecursionError with nothing shown)."""
    before = dash.editor.preset
    deep = ("[session]\nx = " + "[" * 5000 + "]" * 5000 + "\n").encode()
    assert not dash.session.upload("deep.toml", deep, client)
    title, body = client.notes[-1]
    assert "deep.toml" in title and "nested too deeply for a session" in body
    assert not dash.session.upload("big.toml", b"#" * (9 << 20), client)
    assert "too large for a session" in client.notes[-1][1]
    assert dash.editor.preset == before


def test_load_of_a_symlink_loop_is_refused_in_the_tab(dash, client, tmp_path) -> None:
    loop = tmp_path / "loop.toml"
    os.symlink(loop, loop)  # a link to itself: resolving it loops
    dash.presets.refresh()
    assert "loop" in dash.presets.dropdown.options
    dash.presets.dropdown.value = "loop"
    before = dash.editor.preset
    assert not dash.presets.load_selected(client)
    title, body = client.notes[-1]
    assert "loop" in title and ("symlink loop" in body or "symbolic links" in body)
    assert body.count("\n") == 0 and dash.editor.preset == before


def test_an_unforeseen_upload_failure_is_told_in_the_tab(dash, client, monkeypatch) -> None:
    def broken(*_a, **_k):
        raise RuntimeError("something no check foresaw")

    monkeypatch.setattr(store, "loads_bytes", broken)
    assert not dash.presets.upload("x.toml", b"", client)
    assert "RuntimeError: something no check foresaw" in client.notes[-1][1]
