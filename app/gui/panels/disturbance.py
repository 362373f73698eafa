"""The Disturbances tab: the observer's estimate against the true total disturbance, and Kick.

The chart shows, per image axis, the law's disturbance estimate (the trace's z3 column: the
ADRC's z3, the LADRC's z2) against the true total disturbance f = dp/dt - gain u of its model
(handeye_core.metrics.total_disturbance, from the true motion of the rows on screen), over the
chart window. The IBVS laws have no observer: the tab says so.

Kick adds one [[disturbance]] event to the on-screen preset, starting now (the run's t), through
the editor like any edit: the run applies it from its next frame, the session records it as a
change of the preset, and a replay of the session applies it at the same frame. The event's
fields are the model's (handeye_core.params.DisturbanceParams), with "for" the span of the kinds
that have one.
"""

from __future__ import annotations

import typing
from typing import Any

import numpy as np
import viser

from handeye_core import params as P
from handeye_core.metrics import disturbance_gains, total_disturbance
from handeye_core.presets import to_dict
from handeye_core.trace import INDEX

from app.gui.widgets.charts import X_COLOR, Y_COLOR
from app.runtime.editor import PresetEditor
from app.runtime.runner import RunView

TRUE_F_X, TRUE_F_Y = "#9ecae9", "#f4a6a6"
_SPAN = "t1_s"  # shown as a span from now ("for")
#: What Kick offers first (the model's defaults are "no effect", which a kick is never meant as).
KICK_INITIAL = {"amplitude_mm_s": (0.0, 50.0, 0.0), "rotation_deg": (0.0, 2.0, 0.0),
                "offset_px": (5.0, 0.0), "factor": 1.5}


def _series(gains: tuple[float, float] | None) -> tuple[dict, ...]:
    return ({"label": "t [s]"},
            {"label": "estimate x [px/s]", "stroke": X_COLOR, "width": 1.5},
            {"label": "true f x", "stroke": TRUE_F_X, "width": 1.2, "dash": [6, 3]},
            {"label": "estimate y", "stroke": Y_COLOR, "width": 1.5},
            {"label": "true f y", "stroke": TRUE_F_Y, "width": 1.2, "dash": [6, 3]})


def chart_data(view: RunView) -> tuple[np.ndarray, ...] | None:
    """(t, estimate x, f x, estimate y, f y) of the rows on screen, or None without an observer."""
    gains = disturbance_gains(view.preset.controller)
    rows = view.rows
    if gains is None or rows is None or len(rows) < 3:
        return None
    t = rows[:, INDEX["t"]]
    out = [t[:-1]]
    for axis, gain in zip("xy", gains):
        tm, f = total_disturbance(t, rows[:, INDEX[f"p_{axis}"]], rows[:, INDEX[f"u_{axis}"]],
                                  gain)
        out += [np.interp(tm, t, rows[:, INDEX[f"z3_{axis}"]]), f]
    out[0] = tm
    return tuple(np.ascontiguousarray(a) for a in out)


class DisturbancePanel:
    """The estimate-vs-truth chart and the Kick controls (see the module docstring)."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor, runner: Any):
        self.editor, self.runner = editor, runner
        self._t = 0.0
        empty = (np.array([0.0, 1.0]),) + (np.zeros(2),) * 4
        self.note = gui.add_markdown("")
        self.chart = gui.add_uplot(empty, _series(None), scales={"x": {"time": False}},
                                   aspect=1.6, title="Total disturbance: the observer's estimate "
                                   "(solid) and the truth f = dp/dt − gain·u (dashed)")
        with gui.add_folder("Kick", expand_by_default=True):
            gui.add_markdown("Inject a disturbance now: it becomes a `[[disturbance]]` event of "
                             "the preset (recorded in the session, replayed exactly).")
            fields = P.DisturbanceParams.model_fields
            self.kind = gui.add_dropdown("kind", P.DISTURBANCE_KINDS, initial_value="input",
                                         hint=fields["kind"].description)
            self.inputs: dict[str, Any] = {}
            names = sorted({n for uses in P.DISTURBANCE_FIELDS.values() for n in uses},
                           key=list(fields).index)
            for name in names:
                self.inputs[name] = self._input(gui, name, fields[name])
            self.kick = gui.add_button("Kick now", icon=viser.Icon.BOLT)
            self.status = gui.add_markdown("")
        self.kind.on_update(lambda _e: self._show_fields())
        self.kick.on_click(lambda _e: self._on_kick())
        # A kick is an event of the preset before a Load: its line goes with it.
        editor.add_load_listener(lambda _name: setattr(self.status, "content", ""))
        self._show_fields()

    @staticmethod
    def _input(gui: viser.GuiApi, name: str, info: Any) -> Any:
        """A control for one field of DisturbanceParams, from its type, default and meaning."""
        hint = info.description or ""
        default = KICK_INITIAL.get(name, info.default)
        if name == _SPAN:
            return gui.add_number("for (s)", initial_value=1.0, min=0.0, step=0.01,
                                  hint="how long it lasts; 0 = to the run's end")
        if typing.get_origin(info.annotation) is typing.Literal:
            options = typing.get_args(info.annotation)
            return gui.add_dropdown(name, options, initial_value=default, hint=hint)
        if isinstance(default, tuple) and len(default) == 3:
            return gui.add_vector3(name, initial_value=default, step=0.1, hint=hint)
        if isinstance(default, tuple) and len(default) == 2:
            return gui.add_vector2(name, initial_value=default, step=0.1, hint=hint)
        return gui.add_number(name, initial_value=default, step=0.01, hint=hint)

    def _show_fields(self) -> None:
        uses = P.DISTURBANCE_FIELDS[self.kind.value]
        for name, handle in self.inputs.items():
            handle.visible = name in uses
        if "shape" in uses:
            self.inputs["frequency_hz"].visible = self.inputs["shape"].value == "sine"

    def event(self, t0: float) -> dict:
        """The event the controls describe, starting at t0 (s)."""
        kind = self.kind.value
        event: dict[str, Any] = {"kind": kind, "t0_s": round(t0, 9)}
        for name in P.DISTURBANCE_FIELDS[kind]:
            value = self.inputs[name].value
            if name == _SPAN:
                event[name] = round(t0 + float(value), 9) if float(value) > 0 else 0.0
            else:
                event[name] = list(value) if isinstance(value, tuple) else value
        return event

    def _on_kick(self) -> None:
        preset = self.editor.preset
        events = to_dict(preset).get("disturbance", [])
        if len(events) >= P.MAX_DISTURBANCES:
            self.status.content = (f"**Not kicked**: a run holds at most {P.MAX_DISTURBANCES} "
                                   f"events (remove some in the preset file, or Load it again)")
            return
        new = self.event(self._t)
        merged = sorted([*events, new], key=lambda e: e["t0_s"])
        problems = self.editor.change({"disturbance": merged})
        if problems:
            self.status.content = "**Not kicked**: " + "; ".join(problems)
        else:
            self.status.content = f"kicked: {new['kind']} at t = {self._t:.2f} s"

    def update(self, view: RunView) -> None:
        self._t = view.t
        data = chart_data(view)
        if data is None:
            self.note.content = (f"`{view.preset.controller.kind}` has no disturbance observer: "
                                 f"nothing to compare (the ADRC and the LADRC have one).")
            return
        n = len(view.preset.disturbance)
        self.note.content = (f"{n} event{'s' if n != 1 else ''} in this run"
                             + (": " + ", ".join(f"{d.kind} at {d.t0_s:g} s"
                                                 for d in view.preset.disturbance) if n else ""))
        self.chart.data = data
