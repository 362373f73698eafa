"""The ADRC gains of both axes: folders "X axis" then "Y axis", each grouped TD / ESO / NLSEF / Ĵ.

Every control is generated from :class:`handeye_core.params.AxisGains` (range, step, hint); this
module only adds the paper's symbols and the grouping. "Link X and Y" writes a change of one axis
to both; a line above the folders says which gains differ from the loaded preset.
"""

from __future__ import annotations

import viser

from handeye_core.params import GAIN_NAMES, AxisGains, Preset

from .controls import Control, add_control
from .editor import PresetEditor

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


def other_axis_key(key: str) -> str:
    """controller.x.k0 <-> controller.y.k0."""
    section, axis, name = key.split(".")
    return f"{section}.{'y' if axis == 'x' else 'x'}.{name}"


class GainsPanel:
    """The gains tab: link checkbox, differences line, one folder per axis."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor):
        self.editor = editor
        self.controls: dict[str, Control] = {}
        self.link = gui.add_checkbox(
            "Link X and Y", False,
            hint="when on, a gain changed on one axis is set on both (turning it on copies X to Y)")
        self.diff = gui.add_markdown("")
        for axis, label in (("x", "X axis"), ("y", "Y axis")):
            with gui.add_folder(label, expand_by_default=axis == "x"):
                for group, names in GROUPS:
                    with gui.add_folder(group, expand_by_default=True):
                        for name in names:
                            key = f"controller.{axis}.{name}"
                            self.controls[key] = add_control(
                                gui, editor, AxisGains, name, key, label=SYMBOLS[name],
                                keys=self._keys)
        self.link.on_update(self._on_link)
        editor.add_listener(self.sync)
        self.sync(editor.preset)

    def _keys(self, key: str) -> list[str]:
        return [key, other_axis_key(key)] if self.link.value else [key]

    def _on_link(self, event: viser.GuiEvent) -> None:
        if self.editor.is_syncing() or not self.link.value:
            return
        x = self.editor.preset.controller.x
        problems = self.editor.change({f"controller.y.{n}": getattr(x, n) for n in GAIN_NAMES})
        if event.client is not None and not problems:
            event.client.add_notification("X and Y linked", "The Y axis now has the X axis gains.",
                                          auto_close_seconds=4.0)

    def sync(self, preset: Preset) -> None:
        """Show ``preset`` in every control and refresh the differences line."""
        for ctl in self.controls.values():
            ctl.sync(preset)
        self.diff.content = self.differences_text()

    def differences_text(self) -> str:
        diffs = self.editor.gain_differences()
        name = self.editor.loaded_name
        if not diffs:
            return f"Gains as in preset **{name}**."
        shown = ", ".join(f"{k} {a:g}→{b:g}" for k, a, b in diffs[:6])
        more = f" and {len(diffs) - 6} more" if len(diffs) > 6 else ""
        return f"**{len(diffs)} gain(s) differ** from **{name}**: {shown}{more}."
