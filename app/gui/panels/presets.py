"""Presets: a dropdown of the presets folder and the built-ins, load, save, download, upload.

Bad input loses nothing: a name that is not a plain file name or that names a built-in is refused;
an existing file is only overwritten after the user confirms in a modal; saving is atomic; an
uploaded file that does not validate is refused with the model's problem lines (each names its
dotted key) and nothing on screen changes.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import viser

from handeye_core import presets as store
from handeye_core.params import Preset

from app.gui.widgets.notify import notify
from app.runtime.editor import PresetEditor

log = logging.getLogger(__name__)
BUILTIN_SUFFIX = " (built-in)"


def load_choice(presets_dir: Path, choice: str) -> tuple[str, Preset]:
    """(name, preset) of a dropdown entry: a folder preset or ``NAME (built-in)``; PresetError."""
    if choice.endswith(BUILTIN_SUFFIX):
        name = choice[: -len(BUILTIN_SUFFIX)]
        return name, store.load_builtin(name)
    return choice, store.load(store.safe_preset_path(presets_dir, choice))


class PresetsPanel:
    """The presets tab. Methods taking ``client`` are what the buttons call (tests call them too)."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, presets_dir: Path):
        self.editor = editor
        self.presets_dir = Path(presets_dir)
        self.on_refresh: list = []  # called after the folder listing changed (a save)
        self.status = gui.add_markdown("")
        self.dropdown = gui.add_dropdown("Preset", self.options(), initial_value=self._initial(),
                                         hint=f"presets in {self.presets_dir} and the built-ins")
        self.load_button = gui.add_button("Load preset", hint="show this preset and restart the run")
        self.name = gui.add_text("Preset name", self._suggest_name(editor.loaded_name),
                                 hint="plain file name (letters, digits, _ - .), saved as "
                                      "<name>.toml in the presets folder")
        self.save_button = gui.add_button("Save preset", hint="save what is on screen (atomic)")
        self.download_button = gui.add_button("Download preset",
                                              hint="the TOML of what is on screen")
        self.upload_button = gui.add_upload_button("Upload preset", mime_type=".toml",
                                                   hint="a preset TOML file; it is validated first")
        self.load_button.on_click(lambda e: self.load_selected(e.client))
        self.save_button.on_click(lambda e: self.request_save(self.name.value, e.client))
        self.download_button.on_click(lambda e: self.download(e.client))

        @self.upload_button.on_upload
        def _(event: viser.GuiEvent) -> None:
            f = event.target.value
            self.upload(f.name, f.content, event.client)

        editor.add_listener(lambda _p: self._refresh_status())
        self._refresh_status()

    # -- listing ----------------------------------------------------------------------------------
    def options(self) -> tuple[str, ...]:
        """Folder presets by name, then the built-ins (a copy of a built-in is not listed twice)."""
        builtins = store.builtin_names()
        folder = []
        for path in store.list_folder(self.presets_dir):
            stem = path.stem
            if stem in builtins:
                try:
                    if path.read_text(encoding="utf-8") == store.builtin_text(stem):
                        continue
                except OSError:
                    continue
            folder.append(stem)
        return tuple(folder) + tuple(f"{b}{BUILTIN_SUFFIX}" for b in builtins)

    def _initial(self) -> str:
        opts = self.options()
        name = self.editor.loaded_name
        for candidate in (name, f"{name}{BUILTIN_SUFFIX}"):
            if candidate in opts:
                return candidate
        return opts[0]

    def refresh(self, select: str | None = None) -> None:
        opts = self.options()
        with self.editor.syncing():
            self.dropdown.options = opts
            if select in opts:
                self.dropdown.value = select
        for fn in self.on_refresh:
            fn()

    @staticmethod
    def _suggest_name(name: str) -> str:
        return f"{name}-tuned" if name in store.builtin_names() else name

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

    # -- actions ----------------------------------------------------------------------------------
    def load_selected(self, client: Any) -> bool:
        """Load the preset chosen in the dropdown; restarts the run. False if refused."""
        choice = self.dropdown.value
        try:
            name, preset = load_choice(self.presets_dir, choice)
        except store.PresetError as exc:
            notify(client, f"Cannot load {choice}", "\n".join(exc.problems), ok=False)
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
                    "name (built-ins are never overwritten).", ok=False)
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

    def save_to(self, path: Path, preset: Preset, client: Any) -> bool:
        """Atomic save; the saved preset becomes the reference for "differs"."""
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            store.save(preset, path)
        except OSError as exc:
            log.exception("saving %s", path)
            notify(client, "Not saved", f"{path}: {exc.strerror or exc}", ok=False)
            return False
        if self.editor.preset == preset:
            self.editor.mark_saved(path.stem)
        self.refresh(select=path.stem)
        notify(client, "Preset saved", str(path))
        return True

    def download(self, client: Any) -> None:
        """Send the TOML of what is on screen to the browser."""
        try:
            stem = store.safe_preset_path(self.presets_dir, self.name.value).stem
        except store.PresetError:
            stem = "preset"
        if client is not None:
            client.send_file_download(f"{stem}.toml", store.dumps(self.editor.preset).encode(),
                                      save_immediately=True)

    def upload(self, filename: str, content: bytes, client: Any) -> bool:
        """Validate an uploaded preset; show it (restarting the run) or refuse it unchanged."""
        source = Path(filename).name or "upload"
        try:
            try:
                text = content.decode("utf-8")
            except UnicodeDecodeError:
                raise store.PresetError([f"{source}: invalid TOML: not UTF-8 text"]) from None
            preset = store.loads(text, source)
        except store.PresetError as exc:
            notify(client, f"Upload refused: {source}", "\n".join(exc.problems), ok=False)
            return False
        stem = Path(source).stem
        self.editor.replace(preset, f"{stem} (uploaded)")
        with self.editor.syncing():
            self.name.value = stem
        notify(client, "Preset uploaded", f"{source}: the run restarted with it.")
        return True
