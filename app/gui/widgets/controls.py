"""GUI controls generated from the pydantic models: label, range, step and hint come from the field.

:func:`add_control` looks at one model field (its type and ``field_info``) and adds the matching
viser control: a dropdown for a Literal, a checkbox for a bool, a 3-vector for a 3-tuple, a slider
for a field with a dashboard range, and for gains spanning decades (``ui.log``) an exact number
box paired with a log10 slider. Every control edits its dotted key through the PresetEditor;
a refused value is reported to the tab that typed it and the control snaps back.
"""

from __future__ import annotations

import math
import threading
import time
import typing
from collections.abc import Callable
from typing import Any, get_args

import viser
from pydantic import BaseModel

from handeye_core.params import Preset, field_info
from handeye_core.presets import get_key

from app.gui.widgets.notify import notify
from app.server import viser_api
from app.runtime.editor import PresetEditor

Keys = Callable[[str], list[str]]  # which dotted keys a change of one key writes (link X/Y)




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


#: Significant digits a number box shows (viser derives its decimals from the step alone, so
#: 1.66666 read 1.7; a fixed 6 decimals read 2000.000000).
NUMBER_DIGITS = 6


def decimals_for(value: float, step: float | None = None) -> int:
    """Decimals that show ``value`` to NUMBER_DIGITS significant digits (and ``step``'s own)."""
    def dec(x: float) -> int:
        text = f"{float(x):.{NUMBER_DIGITS}g}"
        if "e" in text:
            mant, exp = text.split("e")
            return max(0, len(mant.split(".")[1]) if "." in mant else 0) - int(exp)
        return len(text.split(".")[1]) if "." in text else 0
    return max(dec(value), dec(step) if step else 0)


def show_number(handle: Any, value: float) -> None:
    """Set a number box's decimals for ``value`` (call before writing the value)."""
    digits = decimals_for(value, getattr(handle, "step", None))
    if handle.precision != digits:
        handle.precision = digits

#: A browser edit of a handle is left alone this long before the server confirms its value to
#: every tab: long enough not to fight a drag or typing, short enough that tabs agree within 1 s.
SETTLE_S = 0.3
#: An edit that reached the server but whose callback has not run this long is given up on (viser
#: hands no callback to its pool when the tab is gone).
PENDING_MAX_S = 10.0


def resend(handle: Any) -> None:
    """Send ``handle``'s value to every tab, even when the server already holds it (a tab may
    still show its own edit that the server did not keep)."""
    viser_api.resend(handle)


class Control:
    """One model field on screen: its dotted key, the handles showing it, and their upkeep.

    Threads: viser runs a handle's callbacks in a pool, several at once. A browser edit reads the
    handle *inside* the editor's lock (so the last edit to arrive is the last one applied: latest
    wins) and never writes back into that handle while the edit may still be in flight. The
    accepted value (or the valid one, after a refused edit) is confirmed to every tab by
    :meth:`confirm` once the handle has been quiet for ``SETTLE_S``; the dashboard's render thread
    calls it. Changes from the server (load, link X/Y, tests) write the handles at once.
    """

    def __init__(self, key: str, editor: PresetEditor):
        self.key = key
        self.editor = editor
        self.handles: list[Any] = []
        self.shown: Callable[[Preset], list[Any]] = lambda preset: []  # value of each handle
        self._lock = threading.Lock()  # guards the three fields below
        self._edited: dict[int, float] = {}  # handle index -> monotonic time of its last browser edit
        self._pending: dict[int, list[float]] = {}  # handle index -> arrivals not yet applied
        self._owed = False  # a browser edited: a confirmation to every tab is owed

    def arrived(self, handle: Any) -> None:
        """A tab's edit of ``handle`` has just reached the server (viser's event loop, right after
        it stored the value and before it hands the callback to its pool): until that callback
        has applied it, no confirmation may overwrite the handle. A pool that runs the callback
        late (a loaded machine) otherwise let :meth:`confirm` send the older value to the tab
        that had just typed, which then switched twice."""
        now = time.monotonic()
        with self._lock:
            i = self.handles.index(handle)
            self._edited[i] = now
            self._pending.setdefault(i, []).append(now)
            self._owed = True

    def on_edit(self, handle: Any, event: Any, apply: Callable[[], None]) -> None:
        """A handle's callback: ``apply()`` reads the handle and submits it (under the editor lock)."""
        try:
            if self.editor.is_syncing():
                return
            if event.client is not None:
                with self._lock:
                    self._edited[self.handles.index(handle)] = time.monotonic()
                    self._owed = True
            with self.editor.lock:
                apply()
        finally:
            if event.client is not None:
                with self._lock:
                    waiting = self._pending.get(self.handles.index(handle))
                    if waiting:
                        waiting.pop(0)

    def _recent(self, i: int, now: float) -> bool:
        with self._lock:
            t = self._edited.get(i)
            return t is not None and now - t < SETTLE_S

    def sync(self, preset: Preset) -> None:
        """Show ``preset`` in the handles not edited in a browser within ``SETTLE_S``."""
        now = time.monotonic()
        for i, (h, v) in enumerate(zip(self.handles, self.shown(preset))):
            if self._recent(i, now):
                continue  # its edit may still be in flight: confirm() shows the outcome
            _write(h, v)

    def confirm(self, now: float | None = None) -> bool:
        """After browser edits have settled, send the value in use to every tab; True if sent."""
        now = time.monotonic() if now is None else now
        with self._lock:
            for waiting in self._pending.values():  # an arrival whose callback never ran
                waiting[:] = [t for t in waiting if now - t < PENDING_MAX_S]  # (no tab) expires
            if (not self._owed or any(now - t < SETTLE_S for t in self._edited.values())
                    or any(self._pending.values())):
                return False
            self._owed = False
            self._edited.clear()
        with self.editor.lock, self.editor.syncing():
            for h, v in zip(self.handles, self.shown(self.editor.preset)):
                if not _write(h, v):
                    resend(h)
        return True


def _write(handle: Any, value: Any) -> bool:
    """Set a handle (widening a slider to keep an out-of-range value visible); True if it changed."""
    if isinstance(handle, viser.GuiSliderHandle):
        if value < handle.min:
            handle.min = value
        if value > handle.max:
            handle.max = value
    if isinstance(handle, viser.GuiNumberHandle):
        show_number(handle, value)
    if handle.value == value:
        return False
    handle.value = value
    return True


def _literal_options(annotation: Any) -> tuple[str, ...] | None:
    if typing.get_origin(annotation) is typing.Literal:
        return tuple(str(a) for a in typing.get_args(annotation))
    return None


def add_control(gui: viser.GuiApi, editor: PresetEditor, model: type[BaseModel], name: str,
                key: str, *, label: str | None = None, keys: Keys | None = None,
                reset: bool = False) -> Control:
    """Add the control of ``model.name`` (at dotted ``key`` of the preset) to ``gui``.

    ``keys(key)`` lists the keys one change writes (default: just ``key``); ``reset=True`` restarts
    the run on change (for what only defines a start, such as the noise seed).
    """
    info = field_info(model, name)
    annotation = model.model_fields[name].annotation
    label = label or label_of(model, name)
    hint = hint_of(model, name)
    value = get_key(editor.preset, key)
    ctl = Control(key, editor)
    write_keys = keys or (lambda k: [k])

    def submit(new_value: Any, client: viser.ClientHandle | None) -> None:
        problems = editor.change({k: new_value for k in write_keys(key)}, reset=reset)
        if problems:
            notify(client, f"Refused: {label}", "\n".join(problems), ok=False)

    options = _literal_options(annotation)
    ui = info["ui"]
    if options is not None:
        h = gui.add_dropdown(label, options, initial_value=str(value), hint=hint)
    elif annotation is bool:
        h = gui.add_checkbox(label, bool(value), hint=hint)
    elif isinstance(value, tuple) and len(value) == 3:
        h = gui.add_vector3(label, tuple(float(v) for v in value), step=_step_of(ui, 1.0),
                            hint=hint)
    elif isinstance(value, tuple):  # other lengths (Broyden's j0): comma-separated numbers
        return _add_tuple_text(gui, ctl, label, hint, value, submit)
    elif ui is not None and ui.get("log"):
        return _add_log_control(gui, ctl, label, hint, float(value), ui, submit)
    elif ui is not None:
        is_int = annotation is int
        cast = int if is_int else float
        lo, hi = min(cast(ui["min"]), value), max(cast(ui["max"]), value)
        h = gui.add_slider(label, lo, hi, cast(ui["step"]), cast(value), hint=hint,
                           marks=_end_marks(lo, hi))
    else:
        h = gui.add_number(label, value, hint=hint)
        show_number(h, value)
    ctl.handles = [h]

    def shown(preset: Preset) -> list[Any]:
        v = get_key(preset, key)
        if options is not None:
            return [str(v)]
        return [tuple(float(x) for x in v) if isinstance(v, tuple) else v]

    ctl.shown = shown

    def apply() -> None:
        v = h.value
        submit(list(v) if isinstance(v, tuple) else v, event_client.get())

    _connect(ctl, h, apply)
    return ctl


class _EventClient(threading.local):
    """The tab whose callback runs in this thread (None for a change made by the server)."""

    client: Any = None

    def get(self) -> Any:
        return self.client


event_client = _EventClient()


def stop_forwarding(handle: Any, on_arrival: Callable[[], None] | None = None) -> None:
    """Stop viser forwarding a tab's raw edit of ``handle`` to the other tabs; ``on_arrival()``
    runs instead, on viser's event loop, as each edit arrives.

    viser 1.1.1 sends every browser edit to every other tab the moment it arrives
    (``sync_other_clients`` in ``GuiApi._handle_gui_updates``), before the server has decided
    anything. When two tabs edit at once the edits cross: a tab receives the other tab's edit
    after its own, although the server took its own last, shows it, and switches again when
    :meth:`Control.confirm` sends the value in use (the "double switch"; see
    docs/architecture-threads.md). Without the forward, the confirmation, sent once the edits
    have settled, is the one message that changes the other tabs. viser 1.1.1 (pinned) has no
    public switch for this; ``sync_cb`` is its per-handle forwarding hook (None: none), called
    right after it stored the edit's value and before it hands the callbacks to its pool.
    """
    viser_api.set_forwarding(handle, on_arrival)


def _connect(ctl: Control, handle: Any, apply: Callable[[], None]) -> None:
    """Route ``handle``'s callback through ``ctl.on_edit`` with the event's tab at hand; the
    other tabs learn of the edit from :meth:`Control.confirm` only (:func:`stop_forwarding`),
    once its callback has applied it (:meth:`Control.arrived`)."""
    stop_forwarding(handle, lambda: ctl.arrived(handle))

    @handle.on_update
    def _(event: viser.GuiEvent) -> None:
        previous = event_client.client
        event_client.client = event.client
        try:
            ctl.on_edit(handle, event, apply)
        finally:
            event_client.client = previous


def _step_of(ui: dict | None, default: float) -> float:
    return float(ui["step"]) if ui is not None and "step" in ui else default


def _end_marks(lo: float, hi: float) -> tuple[tuple[float, str], ...]:
    """Slider end labels in 3 significant digits (-3.14, not -3.141593)."""
    return ((lo, f"{round_sig(lo):g}"), (hi, f"{round_sig(hi):g}"))


def _add_log_control(gui: viser.GuiApi, ctl: Control, label: str, hint: str, value: float,
                     ui: dict, submit: Callable[[Any, viser.ClientHandle | None], None]) -> Control:
    """An exact number box plus a log10 slider over the field's dashboard range."""
    lo, hi = math.log10(ui["min"]), math.log10(ui["max"])
    number = gui.add_number(label, value, step=ui["step"], hint=hint)
    show_number(number, value)  # 1.66666 shown whole, not rounded to the step's digits
    slider = gui.add_slider(f"log₁₀ {label}", round(lo, 2), round(hi, 2), 0.01,
                            round(min(max(math.log10(value), lo), hi), 2),
                            hint=f"coarse setting of {label} on a log scale: the value is 10^slider",
                            marks=_end_marks(round(lo, 2), round(hi, 2)))
    ctl.handles = [number, slider]

    def shown(preset: Preset) -> list[Any]:
        v = float(get_key(preset, ctl.key))
        s = slider.value
        if v > 0:
            want = round(min(max(math.log10(v), slider.min), slider.max), 2)
            # Leave the slider alone while it already shows this value to 0.01 decade.
            if abs(want - s) > 0.005:
                s = want
        return [v, s]

    ctl.shown = shown
    _connect(ctl, number, lambda: submit(float(number.value), event_client.get()))
    _connect(ctl, slider, lambda: submit(round_sig(10.0 ** float(slider.value)),
                                         event_client.get()))
    return ctl


def format_tuple(value: tuple) -> str:
    """(0.9, 0.0, 0.0, 0.9) -> "0.9, 0, 0, 0.9"."""
    return ", ".join(f"{float(v):g}" for v in value)


def _add_tuple_text(gui: viser.GuiApi, ctl: Control, label: str, hint: str, value: tuple,
                    submit: Callable[[Any, viser.ClientHandle | None], None]) -> Control:
    """A text box of comma-separated numbers for a tuple field (viser has no 4-vector input)."""
    n = len(value)
    text = gui.add_text(label, format_tuple(value), hint=f"{hint}; {n} comma-separated numbers")
    ctl.handles = [text]
    ctl.shown = lambda preset: [format_tuple(get_key(preset, ctl.key))]

    def apply() -> None:
        client = event_client.get()
        try:
            numbers = [float(v) for v in str(text.value).replace(";", ",").split(",")]
            if len(numbers) != n:
                raise ValueError
        except ValueError:
            notify(client, f"Refused: {label}",
                   f"{ctl.key}: needs {n} comma-separated numbers (got {text.value!r})", ok=False)
            with ctl.editor.syncing():  # a server change snaps back now, a tab's edit on confirm()
                ctl.sync(ctl.editor.preset)
            return
        submit(numbers, client)

    _connect(ctl, text, apply)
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
