"""The controller: its kind, then the ADRC gains of both axes or the chosen baseline's table.

A "Controller" dropdown picks ``controller.kind`` (every law of the registry); the switch applies
live (the core starts the new law at rest on the next measurement). For adrc: tabs "X axis"
then "Y axis", each with one tab per block TD / ESO / NLSEF / Ĵ (so the Gains tab is at most one
screen and the run controls above stay in view). For a baseline: the folder of its table
(``[controller.ibvs]`` ...). Every control is generated from the models of
:mod:`handeye_core.params` (range, step, hint); this module only adds the paper's symbols and the
grouping. "Link X and Y" writes a change of one axis to both (every law's x and y tables, read
from the registry); a line above the folders says which gains differ from the loaded preset.
"""

from __future__ import annotations

import viser

from handeye_core.controllers import CONTROLLERS
from handeye_core.law_table import field_value, law_fields
from handeye_core.params import GAIN_NAMES, AxisGains, ControllerParams, Preset

from app.gui.panels.bandwidths import bandwidths_markdown
from app.gui.widgets.notify import notify
from app.gui.widgets.controls import Control, add_control, add_model_controls
from app.runtime.editor import PresetEditor

#: The paper's symbol of each gain (eq. 12-13).
SYMBOLS: dict[str, str] = {
    "r": "r", "alpha0": "α₀", "delta0": "δ₀",
    "b1": "b₁", "alpha1": "α₁", "delta1": "δ₁", "b2": "b₂", "alpha2": "α₂", "delta2": "δ₂",
    "k0": "k₀", "alpha": "α", "delta": "δ", "j_hat": "Ĵ",
}
#: The blocks of the ADRC (tracking differentiator, extended state observer, nonlinear feedback).
GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("TD (tracking differentiator)", ("r", "alpha0", "delta0")),
    ("ESO (extended state observer)", ("b1", "alpha1", "delta1", "b2", "alpha2", "delta2")),
    ("NLSEF (feedback law)", ("k0", "alpha", "delta")),
    ("Ĵ (Jacobian estimate)", ("j_hat",)),
)
assert sorted(n for _, names in GROUPS for n in names) == sorted(GAIN_NAMES)


#: The laws with a table of their own (controller.ibvs, ...): those without the axis gains.
BASELINE_MODELS: dict[str, type] = {law.kind: law.model for law in CONTROLLERS.values()
                                    if not law.axis_gains}


def linked_y(preset: Preset) -> dict[str, object]:
    """Every law's y-axis field set to its x-axis value (controller.y.k0 = controller.x.k0,
    controller.ladrc.y.b0 = ...x.b0, ...): the fields of the registry's laws under an x table."""
    out: dict[str, object] = {}
    for law in CONTROLLERS.values():
        for name in law_fields(law):
            if name.startswith("x."):
                out[f"{law.table}.y.{name[2:]}"] = field_value(preset, law, name)
    return out


def other_axis_key(key: str) -> str | None:
    """controller.x.k0 <-> controller.y.k0, controller.ladrc.x.b0 <-> ...y.b0; None if no axis."""
    parts = key.split(".")
    for i, part in enumerate(parts[1:-1], start=1):
        if part in ("x", "y"):
            parts[i] = "y" if part == "x" else "x"
            return ".".join(parts)
    return None


class GainsPanel:
    """The gains tab: link checkbox, differences line, one folder per axis."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor):
        self.editor = editor
        self.controls: dict[str, Control] = {}
        self.link = gui.add_checkbox(
            "Link X and Y", False,
            hint="when on, a gain changed on one axis is set on both (turning it on copies X to Y)")
        self.diff = gui.add_markdown("")
        self.kind = add_control(gui, editor, ControllerParams, "kind", "controller.kind",
                                label="Controller")
        # The axes side by side as tabs, and in each the ADRC's blocks as tabs again: the Y axis
        # is one click away, and the longest block (ESO) fits under the run controls and the tab
        # bar at 1280 x 800, so Play / Pause never scroll away while gains are worked.
        self.axis_tabs = gui.add_tab_group()
        self.adrc_folders = [self.axis_tabs]  # shown for adrc only
        self.block_tabs: dict[str, viser.GuiTabGroupHandle] = {}
        for axis, label in (("x", "X axis"), ("y", "Y axis")):
            with self.axis_tabs.add_tab(label):
                self.block_tabs[axis] = blocks = gui.add_tab_group()
                for group, names in GROUPS:
                    short, _, meaning = group.partition(" (")
                    with blocks.add_tab(short):
                        gui.add_markdown(f"*{meaning.rstrip(')')}*")
                        for name in names:
                            key = f"controller.{axis}.{name}"
                            self.controls[key] = add_control(
                                gui, editor, AxisGains, name, key, label=SYMBOLS[name],
                                keys=self._keys)
        self.baseline_controls: dict[str, Control] = {}  # controller.ibvs.gain, ...
        self.baseline_folders: dict[str, viser.GuiFolderHandle] = {}
        for kind, model in BASELINE_MODELS.items():
            table = CONTROLLERS[kind].table
            with gui.add_folder(f"{kind} ([{table}])") as folder:
                self.baseline_controls.update(add_model_controls(gui, editor, model, table,
                                                                 keys=self._keys))
            self.baseline_folders[kind] = folder
        # read-only (bandwidths.py), under the gains: above them it pushed the ESO block's last
        # control under the fold at 1280 x 800
        self.bandwidths = gui.add_markdown("")
        self.link.on_update(self._on_link)
        editor.add_listener(self.sync)
        self.sync(editor.preset)

    def _keys(self, key: str) -> list[str]:
        other = other_axis_key(key)
        return [key, other] if self.link.value and other is not None else [key]

    def _on_link(self, event: viser.GuiEvent) -> None:
        if self.editor.is_syncing() or not self.link.value:
            return
        problems = self.editor.change(linked_y(self.editor.preset))
        if not problems:
            notify(event.client, "X and Y linked", "The Y axis now has the X axis gains.")

    def sync(self, preset: Preset) -> None:
        """Show ``preset`` in every control and refresh the differences line."""
        self.kind.sync(preset)
        for ctl in (*self.controls.values(), *self.baseline_controls.values()):
            ctl.sync(preset)
        kind = preset.controller.kind
        for folder in self.adrc_folders:  # the law whose gains are controller.x and .y
            folder.visible = CONTROLLERS[kind].axis_gains
        for name, folder in self.baseline_folders.items():
            folder.visible = kind == name
        self.diff.content = self.differences_text()
        self.bandwidths.content = bandwidths_markdown(preset)

    def differences_text(self) -> str:
        diffs = self.editor.gain_differences()
        name = self.editor.loaded_name
        other = [d for d in self.editor.other_differences() if d.startswith("controller.")]
        extra = f" Also differs: {', '.join(other)}." if other else ""
        if not diffs:
            return f"Gains as in preset **{name}**.{extra}"
        shown = ", ".join(f"{k} {a:g}→{b:g}" for k, a, b in diffs[:6])
        more = f" and {len(diffs) - 6} more" if len(diffs) > 6 else ""
        return f"**{len(diffs)} gain(s) differ** from **{name}**: {shown}{more}.{extra}"
