"""Presets: your presets and the built-ins (two labelled groups), load, save, download, upload.

Built-ins are read-only package data; your presets live in the presets folder (``--presets-dir``,
default $XDG_DATA_HOME/handeye/presets), never beside the built-ins. Bad input loses nothing: a name
that is not a plain file name or that names a built-in is refused (the name box only ever suggests
a name Save accepts); an existing file is only overwritten after the user confirms in a modal;
saving is atomic and keeps the file's mode; an uploaded file that does not validate is refused with
the model's problem lines (each names its dotted key) and nothing on screen changes.

Save writes an [expect] measured by a fresh headless run of the preset being saved
(:mod:`handeye_core.expect`), unless "Keep loaded [expect]" is ticked and the loaded preset had one.
"""

from __future__ import annotations

import logging
import re
import threading
from pathlib import Path
from typing import Any

import viser

from handeye_core import expect as expectations
from handeye_core import presets as store
from handeye_core.params import ExpectParams, Preset

from app.gui.widgets.notify import notify, unexpected
from app.server.upload_toast import UploadToasts
from app.server import wire_guard
from app.runtime.editor import PresetEditor

log = logging.getLogger(__name__)
BUILTIN_SUFFIX = " (built-in)"


def load_choice(presets_dir: Path, choice: str) -> tuple[str, Preset]:
    """(name, preset) of a dropdown entry: a folder preset or ``NAME (built-in)``; PresetError."""
    if choice.endswith(BUILTIN_SUFFIX):
        name = choice[: -len(BUILTIN_SUFFIX)]
        return name, store.load_builtin(name)
    return choice, store.load(store.safe_preset_path(presets_dir, choice))


def free_name(wanted: str, presets_dir: Path, keep: str | None = None) -> str:
    """A name Save accepts, close to ``wanted``: a plain file name that is no built-in.

    A built-in ``paper-simulation`` becomes ``my-paper-simulation`` (then ``-2``, ``-3``... when that
    is already one of your presets); ``keep`` (the user preset on screen) is returned as it is, since
    saving over it asks first rather than refusing.
    """
    stem = wanted.strip().removesuffix(".toml")
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "-", stem).strip("-.")[:56] or "preset"
    if keep is not None and stem == keep:
        return stem
    builtins = set(store.builtin_names())
    if stem not in builtins:
        return stem
    base = f"my-{stem}"[:56]
    taken = {p.stem for p in store.list_folder(presets_dir)} | builtins
    candidate, n = base, 2
    while candidate in taken:
        candidate, n = f"{base}-{n}", n + 1
    return candidate


class PresetsPanel:
    """The presets tab. Methods taking ``client`` are what the buttons call (tests call them too)."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, presets_dir: Path):
        self.editor = editor
        self.presets_dir = Path(presets_dir)
        self.on_refresh: list = []  # called after the folder listing changed (a save)
        self._save_lock = threading.Lock()  # one save (with its headless run) at a time
        self.status = gui.add_markdown("")
        self.dropdown = gui.add_dropdown("Preset", self.options(), initial_value=self._initial(),
                                         hint=f"your presets (in {self.presets_dir}), then the "
                                              "read-only built-ins, marked (built-in)")
        self.groups = gui.add_markdown("")
        self.load_button = gui.add_button("Load preset", hint="show this preset and restart the run")
        self.name = gui.add_text("Preset name", self._suggest_name(editor.loaded_name),
                                 hint="plain file name (letters, digits, _ - .), saved as "
                                      f"<name>.toml in {self.presets_dir}; built-in names are "
                                      "refused")
        self.keep_expect = gui.add_checkbox(
            "Keep loaded [expect]", False,
            hint="ticked: save the loaded preset's own [expect] table unchanged. Unticked: save an "
                 "[expect] measured by a fresh headless run of what is on screen "
                 "(docs/presets.md, Saving presets), so that validate passes")
        self.save_button = gui.add_button("Save preset",
                                          hint="save what is on screen (atomic), with an [expect] "
                                               "measured by a fresh headless run")
        self.download_button = gui.add_button("Download preset",
                                              hint="the TOML of what is on screen")
        self.upload_button = gui.add_upload_button(
            "Upload preset", mime_type=".toml",
            hint=f"a preset TOML file of at most {store.MAX_BYTES // 1000} kB; it is validated first")
        self.load_button.on_click(lambda e: self.load_selected(e.client))
        self.save_button.on_click(lambda e: self.request_save(self.name.value, e.client))
        self.download_button.on_click(lambda e: self.download(e.client))
        self._upload_toasts = UploadToasts(gui, self.upload_button)
        wire_guard.bound_upload(  # counted as it arrives: refused at the first byte too many
            self.upload_button, store.MAX_BYTES, "a preset file",
            lambda client, name, why: notify(client, f"Upload refused: {store.clip(name)}", why,
                                             ok=False))

        @self.upload_button.on_upload
        def _(event: viser.GuiEvent) -> None:
            f = event.target.value
            self._upload_toasts.remove(event)  # the tab sees only our verdict
            self.upload(f.name, f.content, event.client)

        editor.add_listener(lambda _p: self._refresh_status())
        self._refresh_status()
        self._refresh_groups()

    # -- listing ----------------------------------------------------------------------------------
    def folder_names(self) -> list[str]:
        """Your presets: the ``*.toml`` entries of the presets folder (not opened here)."""
        return [path.stem for path in store.list_folder(self.presets_dir)]

    def options(self) -> tuple[str, ...]:
        """Your presets by name, then the built-ins as ``NAME (built-in)``."""
        return tuple(self.folder_names()) + tuple(f"{b}{BUILTIN_SUFFIX}"
                                                  for b in store.builtin_names())

    def _initial(self) -> str:
        opts = self.options()
        name = self.editor.loaded_name
        for candidate in (name, f"{name}{BUILTIN_SUFFIX}"):
            if candidate in opts:
                return candidate
        return opts[-len(store.builtin_names())] if store.builtin_names() else opts[0]

    def _refresh_groups(self) -> None:
        mine = self.folder_names()
        self.groups.content = (
            f"**Your presets** (`{self.presets_dir}`): "
            + (", ".join(f"`{n}`" for n in mine) if mine else "none yet: Save puts one here")
            + "  \n**Built-in** (read-only): "
            + ", ".join(f"`{n}`" for n in store.builtin_names()))

    def refresh(self, select: str | None = None) -> None:
        opts = self.options()
        with self.editor.syncing():
            self.dropdown.options = opts
            if select in opts:
                self.dropdown.value = select
        self._refresh_groups()
        for fn in self.on_refresh:
            fn()

    def _suggest_name(self, name: str) -> str:
        """A name Save accepts for the preset ``name`` now on screen (see free_name)."""
        mine = name if name in self.folder_names() else None
        return free_name(name.removesuffix(" (uploaded)"), self.presets_dir, keep=mine)

    def _refresh_status(self) -> None:
        ed = self.editor
        gains = ed.gain_differences()
        others = ed.other_differences()
        if not gains and not others:
            diff = "on screen = loaded"
        else:
            parts = [f"{len(gains)} gain(s)"] if gains else []
            parts += others
            diff = "**modified**: " + ", ".join(parts)
        self.status.content = f"Loaded **{ed.loaded_name}** · {diff}"
        has_expect = ed.loaded.expect != ExpectParams()
        if self.keep_expect.disabled == has_expect:
            self.keep_expect.disabled = not has_expect
        if not has_expect and self.keep_expect.value:
            self.keep_expect.value = False

    # -- actions ----------------------------------------------------------------------------------
    def load_selected(self, client: Any) -> bool:
        """Load the preset chosen in the dropdown; restarts the run. False if refused."""
        choice = self.dropdown.value
        try:
            name, preset = load_choice(self.presets_dir, choice)
        except store.PresetError as exc:
            notify(client, f"Cannot load {choice}", "\n".join(exc.problems), ok=False)
            return False
        except Exception as exc:  # noqa: BLE001  # a refusal the checks missed: said, not lost
            log.exception("Load of %s failed", choice)
            notify(client, f"Cannot load {choice}", unexpected(exc), ok=False)
            return False
        self.editor.replace(preset, name)
        with self.editor.syncing():
            self.name.value = self._suggest_name(name)
        notify(client, "Preset loaded", f"{name}: the run restarted with it.")
        return True

    def request_save(self, name: str, client: Any) -> str:
        """Save under ``name``: returns "saved", "confirm" (a modal asks first) or "refused"."""
        try:
            path = store.safe_preset_path(self.presets_dir, name)
        except store.PresetError as exc:
            notify(client, "Not saved", "\n".join(exc.problems), ok=False)
            return "refused"
        stem = path.stem
        if stem in store.builtin_names():
            notify(client, "Not saved", f"{stem!r} is a built-in preset name: choose another "
                    f"name, e.g. {free_name(stem, self.presets_dir)!r} (built-ins are never "
                    "overwritten).", ok=False)
            return "refused"
        preset = self.editor.preset
        if path.exists():
            self._confirm_overwrite(client, path, preset)
            return "confirm"
        return "saved" if self.save_to(path, preset, client) else "refused"

    def _confirm_overwrite(self, client: Any, path: Path, preset: Preset) -> None:
        if client is None:  # nobody to ask: never overwrite silently
            return
        with client.gui.add_modal(f"Overwrite {path.name}?") as modal:
            client.gui.add_markdown(f"`{path}` exists. Replace it with what is on screen?")
            yes = client.gui.add_button("Overwrite", color="red")
            no = client.gui.add_button("Cancel")

        @yes.on_click
        def _(_e: viser.GuiEvent) -> None:
            modal.close()
            self.save_to(path, preset, client)

        @no.on_click
        def _(_e: viser.GuiEvent) -> None:
            modal.close()
            notify(client, "Not saved", f"{path.name} was left as it was.")

        self.pending_modal = (modal, yes, no)  # kept so tests can press the buttons

    def with_expect(self, preset: Preset) -> tuple[Preset, str]:
        """``preset`` with the [expect] it is saved with, and the comment written above it.

        The loaded preset's own [expect] when "Keep loaded [expect]" is ticked (and it had one);
        else one measured by a fresh headless run of ``preset`` (what validate will run).
        """
        loaded = self.editor.loaded
        if self.keep_expect.value and loaded.expect != ExpectParams():
            return (expectations.with_expect(preset, loaded.expect),
                    f"[expect] kept as written in {self.editor.loaded_name} (not measured on save).")
        saved, measured = expectations.measured_for_save(preset)
        return saved, measured.comment

    def save_to(self, path: Path, preset: Preset, client: Any) -> bool:
        """Atomic save with its [expect]; the saved preset becomes the reference for "differs"."""
        if not self._save_lock.acquire(blocking=False):
            notify(client, "Not saved", "another save is still measuring its preset: try again "
                    "in a moment.", ok=False)
            return False
        try:
            busy = None
            if client is not None and not self.keep_expect.value:
                busy = client.add_notification("Saving", f"measuring {path.stem} by a headless "
                                               "run for its [expect]…", loading=True,
                                               with_close_button=False, auto_close_seconds=None)
            try:
                saved, comment = self.with_expect(preset)
                # Its own description: what it changes from the preset it was loaded as.
                saved = expectations.with_description(saved, expectations.derived_description(
                    self.editor.loaded, self.editor.loaded_name, preset))
            finally:
                if busy is not None and hasattr(busy, "remove"):
                    busy.remove()
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                store.save(saved, path, comment)
            except OSError as exc:
                reason = exc.strerror or str(exc)
                log.warning("preset not saved to %s: %s", path, reason)  # expected: no traceback
                notify(client, "Not saved", f"{path}: {reason}", ok=False)
                return False
        finally:
            self._save_lock.release()
        self.editor.mark_saved(path.stem, saved=saved, shown=preset)
        self.refresh(select=path.stem)
        with self.editor.syncing():
            self.name.value = path.stem
        limits = [line.strip() for line in comment.splitlines() if line.startswith("  ")]
        what = ("[expect] from a fresh headless run: " + "; ".join(limits) if limits
                else comment.splitlines()[0] if comment else "")
        notify(client, "Preset saved", f"{path}\n{what}")
        return True

    def download(self, client: Any) -> None:
        """Send the TOML of what is on screen to the browser, named like the name box suggests."""
        try:
            stem = store.safe_preset_path(self.presets_dir, self.name.value).stem
        except store.PresetError:
            stem = self._suggest_name(self.editor.loaded_name)
        if client is not None:
            client.send_file_download(f"{stem}.toml", store.dumps(self.editor.preset).encode(),
                                      save_immediately=True)

    def upload(self, filename: str, content: bytes, client: Any) -> bool:
        """Validate an uploaded preset; show it (restarting the run) or refuse it unchanged.

        Size and nesting are checked before the file is parsed (see handeye_core.presets).
        """
        source = store.clip(Path(filename).name or "upload")
        try:
            preset = store.loads_bytes(content, source)
        except store.PresetError as exc:
            notify(client, f"Upload refused: {source}", "\n".join(exc.problems), ok=False)
            return False
        except Exception as exc:  # noqa: BLE001  # a refusal the checks missed: said, not lost
            log.exception("upload of %s failed", source)
            notify(client, f"Upload refused: {source}", unexpected(exc), ok=False)
            return False
        stem = Path(source).stem
        self.editor.replace(preset, f"{stem} (uploaded)")
        with self.editor.syncing():
            self.name.value = free_name(stem, self.presets_dir)
        notify(client, "Preset uploaded", f"{source}: the run restarted with it.")
        return True
