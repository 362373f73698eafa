"""Compare: a second run of a comparison preset's controller, in lockstep with the live run.

The dropdown lists "none", the presets folder and the built-ins. Choosing one publishes its
``controller`` section to the runner (:meth:`app.runtime.runner.Runner.set_compared`); the
runner builds the compared run as the live preset with only that section replaced, restarts both at t = 0 and
steps them together, so they share the scenario, the noise sequence and every later live change of
scenario, noise, camera and robot. The compared run is drawn faded and dashed in the
image-plane view, the 3D scene and the charts, and gets a column in the metrics table.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import viser

from handeye_core import presets as store

from app.gui.widgets.controls import SETTLE_S, resend
from app.gui.widgets.notify import notify
from app.runtime.editor import PresetEditor
from app.gui.panels.presets import PresetsPanel, load_choice
from app.runtime.runner import Runner

NONE = "none"


class ComparePanel:
    """The "Compare" folder of the Compare & tune tab."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, runner: Runner,
                 presets: PresetsPanel, presets_dir: Path):
        self.editor, self.runner, self.presets = editor, runner, presets
        self.presets_dir = Path(presets_dir)
        self._lock = threading.Lock()  # guards current and _refused_at (callbacks run at once)
        self.current = NONE
        self._refused_at: float | None = None  # a refused choice's time: the revert is owed
        self.dropdown = gui.add_dropdown(
            "Compare with", self.options(), initial_value=NONE,
            hint="run this preset's controller beside the live one, on the same scenario and "
                 "noise (both restart at t = 0); drawn dashed / faded")
        self.status = gui.add_markdown("No compared run.")
        self.dropdown.on_update(lambda e: self.choose(self.dropdown.value, e.client))
        presets.on_refresh.append(self.refresh)

    def options(self) -> tuple[str, ...]:
        return (NONE, *self.presets.options())

    def refresh(self) -> None:
        opts = self.options()
        with self._lock:
            current = self.current
        with self.editor.syncing():
            self.dropdown.options = opts
            if current in opts:
                self.dropdown.value = current

    def choose(self, choice: str, client: Any) -> bool:
        """Compare with ``choice`` (or stop comparing with "none"). False if refused.

        A refused choice is not written back into the dropdown here: this runs in the dropdown's
        own callback, while the tab's edit may still be in flight (written back now, a late echo
        of the refused choice could stay on screen). :meth:`confirm` puts the choice in use back
        in every tab once the dropdown has been quiet for SETTLE_S.
        """
        if self.editor.is_syncing():
            return False
        with self._lock:
            return self._choose(choice, client)

    def _choose(self, choice: str, client: Any) -> bool:
        if choice == NONE:
            self.runner.set_compared(None)
            self.current = NONE
            self.status.content = "No compared run."
            return True
        try:
            name, preset = load_choice(self.presets_dir, choice)
        except store.PresetError as exc:
            notify(client, f"Cannot compare with {choice}", "\n".join(exc.problems), ok=False)
            self._refused_at = time.monotonic()
            return False
        self.runner.set_compared(preset.controller, name)
        self.current = choice
        self.status.content = (f"Comparing with **{name}** (`{preset.controller.kind}` controller, "
                               "dashed / faded), on the live scenario, noise, camera and robot. "
                               "Both runs restarted at t = 0.")
        return True

    def confirm(self, now: float | None = None) -> bool:
        """(render thread) After a refused choice has settled, show every tab the choice in use;
        True if sent."""
        now = time.monotonic() if now is None else now
        with self._lock:
            if self._refused_at is None or now - self._refused_at < SETTLE_S:
                return False
            self._refused_at, current = None, self.current
        with self.editor.syncing():
            if self.dropdown.value != current:
                self.dropdown.value = current
            else:
                resend(self.dropdown)  # the tab that chose may still show its refused choice
        return True
