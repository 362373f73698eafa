"""GUI controls generated from the pydantic models: label, range, step and hint come from the field.

:func:`add_control` looks at one model field (its type and ``field_info``) and adds the matching
viser control: a dropdown for a Literal, a checkbox for a bool, a 3-vector for a 3-tuple, a slider
for a field with a dashboard range, and for gains spanning decades (``ui.log``) an exact number
box paired with a log10 slider. Every control edits its dotted key through the PresetEditor;
a refused value is reported to the tab that typed it and the control snaps back.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, get_args

import viser
from pydantic import BaseModel

from handeye_core.params import Preset, field_info
from handeye_core.presets import get_key

from app.runtime.editor import PresetEditor

Keys = Callable[[str], list[str]]  # which dotted keys a change of one key writes (link X/Y)


def notify_problems(client: viser.ClientHandle | None, title: str, problems: list[str]) -> None:
    """Show refused input to the tab that sent it (a change made by the server has no tab)."""
    body = "\n".join(problems)
    targets = [client] if client is not None else []
    for c in targets:
        c.add_notification(title, body, color="red", auto_close_seconds=8.0)


def hint_of(model: type[BaseModel], name: str) -> str:
    """The hint of a field: its meaning, unit and valid bounds, from the model."""
    info = field_info(model, name)
    bounds = [f"{op} {info[k]:g}" for k, op in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤"))
              if k in info]
    text = info["description"]
    if bounds:
        text += f"; valid: {', '.join(bounds)}"
    return f"{text} ({info['name']})"


_UNIT_SUFFIXES = ("_rad_s", "_deg_s", "_mm_s2", "_mm_s", "_px_s", "_frames", "_px", "_mm", "_deg",
                  "_rad", "_s")


def label_of(model: type[BaseModel], name: str) -> str:
    """A readable label from the field's name and unit: ``duration_s`` -> "duration (s)"."""
    unit = field_info(model, name)["unit"]
    stem = name
    for suffix in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            stem = name[: -len(suffix)]
            break
    text = stem.replace("_", " ")
    return f"{text} ({unit})" if unit and unit != "1" else text


def round_sig(x: float, digits: int = 3) -> float:
    """x rounded to ``digits`` significant digits (a log slider gives 12.6, not 12.589254...)."""
    if x == 0 or not math.isfinite(x):
        return x
    return round(x, digits - 1 - int(math.floor(math.log10(abs(x)))))


@dataclass
class Control:
    """One model field on screen: its dotted key and the handles showing it."""

    key: str
    handles: list[Any] = field(default_factory=list)
    sync: Callable[[Preset], None] = lambda preset: None


def _literal_options(annotation: Any) -> tuple[str, ...] | None:
    if typing.get_origin(annotation) is typing.Literal:
        return tuple(str(a) for a in typing.get_args(annotation))
    return None


def add_control(gui: viser.GuiApi, editor: PresetEditor, model: type[BaseModel], name: str,
                key: str, *, label: str | None = None, keys: Keys | None = None,
                reset: bool = False) -> Control:
    """Add the control of ``model.name`` (at dotted ``key`` of the preset) to ``gui``.

    ``keys(key)`` lists the keys one change writes (default: just ``key``); ``reset=True`` restarts
    the run on change (for what only defines a start, such as the scenario kind).
    """
    info = field_info(model, name)
    annotation = model.model_fields[name].annotation
    label = label or label_of(model, name)
    hint = hint_of(model, name)
    value = get_key(editor.preset, key)
    ctl = Control(key)
    write_keys = keys or (lambda k: [k])

    def submit(new_value: Any, client: viser.ClientHandle | None) -> None:
        problems = editor.change({k: new_value for k in write_keys(key)}, reset=reset)
        if problems:
            notify_problems(client, f"Refused: {label}", problems)

    options = _literal_options(annotation)
    ui = info["ui"]
    if options is not None:
        h = gui.add_dropdown(label, options, initial_value=str(value), hint=hint)
        ctl.handles = [h]
    elif annotation is bool:
        h = gui.add_checkbox(label, bool(value), hint=hint)
        ctl.handles = [h]
    elif isinstance(value, tuple) and len(value) == 3:
        h = gui.add_vector3(label, tuple(float(v) for v in value), step=1.0, hint=hint)
        ctl.handles = [h]
    elif isinstance(value, tuple):  # other lengths (Broyden's j0): comma-separated numbers
        return _add_tuple_text(gui, editor, ctl, label, hint, value, submit)
    elif ui is not None and ui.get("log"):
        return _add_log_control(gui, editor, ctl, label, hint, float(value), ui, submit)
    elif ui is not None:
        is_int = annotation is int
        cast = int if is_int else float
        lo, hi = min(cast(ui["min"]), value), max(cast(ui["max"]), value)
        h = gui.add_slider(label, lo, hi, cast(ui["step"]), cast(value), hint=hint)
        ctl.handles = [h]
    else:
        h = gui.add_number(label, value, hint=hint)
        ctl.handles = [h]

    handle = ctl.handles[0]

    @handle.on_update
    def _(event: viser.GuiEvent) -> None:
        if editor.is_syncing():
            return
        v = handle.value
        if isinstance(v, tuple):
            v = list(v)
        submit(v, event.client)

    def sync(preset: Preset) -> None:
        v = get_key(preset, key)
        if isinstance(handle, viser.GuiSliderHandle):  # keep an out-of-range value visible
            if v < handle.min:
                handle.min = v
            if v > handle.max:
                handle.max = v
        handle.value = str(v) if options is not None else v

    ctl.sync = sync
    return ctl


def _add_log_control(gui: viser.GuiApi, editor: PresetEditor, ctl: Control, label: str, hint: str, value: float,
                     ui: dict, submit: Callable[[Any, viser.ClientHandle | None], None]) -> Control:
    """An exact number box plus a log10 slider over the field's dashboard range."""
    lo, hi = math.log10(ui["min"]), math.log10(ui["max"])
    number = gui.add_number(label, value, step=ui["step"], hint=hint)
    slider = gui.add_slider(f"log₁₀ {label}", round(lo, 2), round(hi, 2), 0.01,
                            round(min(max(math.log10(value), lo), hi), 2),
                            hint=f"coarse setting of {label} on a log scale: the value is 10^slider")
    ctl.handles = [number, slider]
    editor_syncing = editor.is_syncing

    @number.on_update
    def _(event: viser.GuiEvent) -> None:
        if editor_syncing():
            return
        submit(float(number.value), event.client)

    @slider.on_update
    def _(event: viser.GuiEvent) -> None:
        if editor_syncing():
            return
        submit(round_sig(10.0 ** float(slider.value)), event.client)

    def sync(preset: Preset) -> None:
        v = float(get_key(preset, ctl.key))
        number.value = v
        if v > 0:
            s = round(min(max(math.log10(v), slider.min), slider.max), 2)
            # Leave the slider alone while it already shows this value to 0.01 decade.
            if abs(s - slider.value) > 0.005:
                slider.value = s

    ctl.sync = sync
    return ctl



def format_tuple(value: tuple) -> str:
    """(0.9, 0.0, 0.0, 0.9) -> "0.9, 0, 0, 0.9"."""
    return ", ".join(f"{float(v):g}" for v in value)


def _add_tuple_text(gui: viser.GuiApi, editor: PresetEditor, ctl: Control, label: str, hint: str,
                    value: tuple, submit: Callable[[Any, viser.ClientHandle | None], None]) -> Control:
    """A text box of comma-separated numbers for a tuple field (viser has no 4-vector input)."""
    n = len(value)
    text = gui.add_text(label, format_tuple(value), hint=f"{hint}; {n} comma-separated numbers")
    ctl.handles = [text]

    @text.on_update
    def _(event: viser.GuiEvent) -> None:
        if editor.is_syncing():
            return
        try:
            numbers = [float(v) for v in str(text.value).replace(";", ",").split(",")]
            if len(numbers) != n:
                raise ValueError
        except ValueError:
            notify_problems(event.client, f"Refused: {label}",
                            [f"{ctl.key}: needs {n} comma-separated numbers (got {text.value!r})"])
            with editor.syncing():
                text.value = format_tuple(get_key(editor.preset, ctl.key))
            return
        submit(numbers, event.client)

    def sync(preset: Preset) -> None:
        v = format_tuple(get_key(preset, ctl.key))
        if text.value != v:
            text.value = v

    ctl.sync = sync
    return ctl


def add_model_controls(gui: viser.GuiApi, editor: PresetEditor, model: type[BaseModel],
                       prefix: str, *, keys: Keys | None = None) -> dict[str, Control]:
    """A control for every field of ``model`` at dotted ``prefix``; sub-models become folders."""
    out: dict[str, Control] = {}
    for name, info in model.model_fields.items():
        key = f"{prefix}.{name}"
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            with gui.add_folder(info.description or name, expand_by_default=True):
                out.update(add_model_controls(gui, editor, ann, key, keys=keys))
        elif any(isinstance(a, type) and issubclass(a, BaseModel) for a in get_args(ann)):
            continue  # an optional table (controller.ibvs.calibration): set in the preset file
        else:
            out[key] = add_control(gui, editor, model, name, key, keys=keys)
    return out
