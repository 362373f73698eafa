"""The C controller of a preset: handeye_controller.h and handeye_controller.c, C99, <math.h> only.

Each law's C is its own template (``Law.c``: the ``C`` of its module, laws/<kind>.py) that mirrors
its numba source line by line and names every float of its packed parameters (``SLOTS``). The numbers written are the
law's own ``pack(preset)`` (what the kernel reads, bit for bit, as shortest round-trip decimals)
and the names, units and meanings come from the pydantic models, so the C cannot disagree with
the simulation about a gain: generation stops if the template names fewer or more floats than the
law packs, if a field the slot names does not hold the packed value, or if a field of the law's
model is carried by no slot (a gain added to the model and not to the template).

The C state is the law's state row (laws/<kind>.py STATE), its slots named by macros; the
public reset/step add what the kernel's frame loop does around the law: the law starts at rest at
the first frame, on that frame's target (the LADRC's feed-forward remembers it).
"""

from __future__ import annotations

import re
import textwrap
from importlib.metadata import PackageNotFoundError, version

from .. import law_table
from ..controllers import Law, controller_for
from ..params import Preset

HEADER, SOURCE = "handeye_controller.h", "handeye_controller.c"
_READY = "0x48414e44u"  # "HAND": a zeroed or never-reset struct is not ready
_ASCII = {"α": "alpha", "δ": "delta", "ω": "omega", "λ": "lambda", "ε": "eps", "Ĵ": "J^",
          "²": "^2", "⁻¹": "^-1", "·": "*", "–": "-", "—": "-", "…": "..."}


class TemplateMismatch(RuntimeError):
    """A law's C template no longer matches its packed parameters or its model (a bug: mend the
    template in handeye_core/export/)."""


def ascii_text(text: str) -> str:
    """Text that is safe inside a C block comment, whatever a preset holds: Greek letters spelled
    out, every other character outside printable ASCII (control characters, newlines, NUL,
    non-ASCII) a space, a backslash a slash (a backslash before a newline would splice lines,
    even in a comment), and no ``/*`` or ``*/`` (which would end the comment or nest one), nor
    ``??`` (C99's trigraphs: ``??/`` is a backslash)."""
    for k, v in _ASCII.items():
        text = text.replace(k, v)
    text = "".join(ch if " " <= ch <= "~" else " " for ch in text).replace("\\", "/")
    while "*/" in text or "/*" in text or "??" in text:
        text = text.replace("*/", "* /").replace("/*", "/ *").replace("??", "? ?")
    return text


def _slot_lines(law: Law, preset: Preset) -> list[str]:
    """One C initialiser line per packed float, checked against the model (TemplateMismatch)."""
    slots = law.c.SLOTS
    packed = law.pack(preset)
    where = f"the C template of {law.kind}"
    if len(slots) != len(packed):
        raise TemplateMismatch(f"{where} names {len(slots)} packed floats, laws/"
                               f"{law.kind}.py pack() gives {len(packed)}")
    fields = law_table.law_fields(law)
    carried = {f for s in slots for f in s.fields}
    if set(fields) - carried or carried - set(fields):
        raise TemplateMismatch(f"{where}: fields of {law.table} in no slot: "
                               f"{sorted(set(fields) - carried)}; slots naming no field: "
                               f"{sorted(carried - set(fields))}")
    lines = []
    for i, (slot, value) in enumerate(zip(slots, packed)):
        if slot.direct:
            own = law_table.field_value(preset, law, slot.name)
            if float(own) != value:
                raise TemplateMismatch(f"{where}: p[{i}] is named {slot.name} = {own!r}, "
                                       f"pack() gives {value!r}")
            model = law_table.field_model(law, slot.name)
            info = model.model_fields[slot.name.rsplit(".", 1)[-1]]
            what = info.description or ""
            line = f"{law.table}.{slot.name}: {what}"
        else:
            sources = ", ".join(f"{law.table}.{f}" for f in slot.fields)
            line = f"{law.table}.{slot.name} = {slot.what} (from {sources})"
        lines.append(f"    {float(value)!r}, /* p[{i}] {ascii_text(line)} */")
    return lines


def _state_macros(law: Law) -> str:
    return "\n".join(f"#define HANDEYE_CONTROLLER_{re.sub(r'[^0-9A-Za-z]', '_', n).upper()} {i}"
                     for i, n in enumerate(law.STATE))


def _version() -> str:
    try:
        return version("handeye")
    except PackageNotFoundError:  # a source checkout that was not installed
        return "unknown"


def _stepping(preset: Preset, law: Law) -> str:
    """How the law's observer is stepped, in words: its module's ``stepping`` (the LADRC's: Euler
    or exact), else Euler."""
    return law.stepping(preset) if law.stepping is not None else "Euler"


def _banner(preset: Preset, source: str, law: Law, digest: str) -> str:
    description = ascii_text(preset.meta.description) or "(no description)"
    wrapped = textwrap.fill(description, 92, initial_indent=" *   ", subsequent_indent=" *   ")
    sub = preset.controller.substeps
    plural = "s" if sub > 1 else ""
    ax, ay = preset.robot.axis_map
    stepping = _stepping(preset, law)
    return f"""/* {HEADER}: a tuned hand-eye controller, generated by `handeye-dashboard export`
 * (handeye {_version()}); do not edit, export the preset again.
 *
 * preset:  {ascii_text(source)}
{wrapped}
 * law:     {law.kind} (laws/{law.kind}.py), {sub} {stepping} substep{plural} per camera frame
 * frame:   {preset.frame_dt_s!r} s: call handeye_controller_step once per frame at this period
 * digest:  {digest} of the controller table the law reads (kind, substeps, frame period,
 *          every gain); handeye_core.Controller.from_preset(...).digest gives the same.
 *
 * C99 with <math.h> only, no allocation, no global state: one handeye_controller per controlled
 * point (static or on the stack). Units: pm and ref in px (the measured hand and the target in
 * the image, origin at its centre, x right, y down), u in mm/s on the driven robot axes:
 * u_x on {ax}, u_y on {ay} (robot.axis_map). The command is cut to the limits (the preset's
 * robot.speed_limit_mm_s, and what handeye_controller_set_limits adds: your robot's speed, the
 * bounds its workspace leaves each axis this frame) and the law is fed what it sent (the
 * anti-windup, controller.feed_applied = {str(preset.controller.feed_applied).lower()}); if the robot clips on its own, tell the
 * law with handeye_controller_applied. Stop the robot on any return other than
 * HANDEYE_CONTROLLER_OK.
 *
 * It equals the simulated controller to the last bit without floating-point contraction (a*b+c
 * fused into one fma rounds once, the simulation rounds twice): {SOURCE} turns it off itself
 * (#pragma GCC optimize for GCC, #pragma STDC FP_CONTRACT elsewhere); say so on the command line
 * too where you can, and keep fast-math off:
 *     cc -std=c99 -O2 -ffp-contract=off -c {SOURCE}
 */"""


def generate(preset: Preset, source: str = "<preset>") -> dict[str, str]:
    """{file name: text} of the C controller of ``preset`` (a law with a template, see
    export.check_exportable)."""
    law = controller_for(preset.controller.kind)
    template = law.c
    digest = law_table.digest(preset)
    slots = "\n".join(_slot_lines(law, preset))
    n_state = len(law.STATE)
    h = preset.frame_dt_s / preset.controller.substeps  # the kernel's PF_H (members.py)
    limit = preset.robot.speed_limit_mm_s
    speed = repr(float(limit)) if limit > 0.0 else "INFINITY"
    feed = "1.0" if preset.controller.feed_applied else "0.0"
    u_x, u_y = law.STATE.index("u_x"), law.STATE.index("u_y")  # what its observer integrates
    header = f"""{_banner(preset, source, law, digest)}
#ifndef HANDEYE_CONTROLLER_H
#define HANDEYE_CONTROLLER_H

#ifdef __cplusplus
extern "C" {{
#endif

#define HANDEYE_CONTROLLER_KIND "{law.kind}"
#define HANDEYE_CONTROLLER_DIGEST "{digest}"
#define HANDEYE_CONTROLLER_FRAME_PERIOD_S {preset.frame_dt_s!r}
#define HANDEYE_CONTROLLER_SUBSTEPS {preset.controller.substeps}

/* Return codes of handeye_controller_step; on any but OK the command is 0 */
#define HANDEYE_CONTROLLER_OK 0
#define HANDEYE_CONTROLLER_NOT_RESET 1 /* never reset, reset on a non-finite pm, or diverged */
#define HANDEYE_CONTROLLER_BAD_INPUT 2 /* a non-finite pm or ref: the state is left as it was */
#define HANDEYE_CONTROLLER_DIVERGED 3 /* the command is not finite: the state is left as it was
                                       * before the step; reset before stepping on */

/* Slots of the law's state c[] (laws/{law.kind}.py STATE) */
{_state_macros(law)}
#define HANDEYE_CONTROLLER_N_STATE {n_state}

typedef struct handeye_controller {{
    double c[{n_state}]; /* the law's state, see the slots above (px, px/s, mm/s) */
    double rest_x, rest_y; /* the measurement of the last reset, px */
    int fresh; /* 1 from a reset to the first step */
    unsigned ready; /* set by a reset, cleared by a diverged step */
    double lim[6]; /* speed mm/s, lo_x, hi_x, lo_y, hi_y mm/s, feed (handeye_core/command.py) */
}} handeye_controller;

/* Start at rest on the measurement (pm_x, pm_y) px, as the simulation does at its first frame;
 * the limits go back to the preset's (robot.speed_limit_mm_s, no bounds). */
void handeye_controller_reset(handeye_controller *c, double pm_x, double pm_y);

/* Limits from the next step on, until the next reset: speed_mm_s > 0 cuts |u| (with the preset's
 * robot.speed_limit_mm_s, the lower; INFINITY: the preset's alone), and each axis's command is
 * kept in [lo, hi] mm/s with lo <= 0 <= hi (a workspace face: (face - hand) / frame period;
 * -INFINITY, INFINITY: none). Returns HANDEYE_CONTROLLER_BAD_INPUT, changing nothing, on a
 * speed not > 0 or bounds that do not hold 0. */
int handeye_controller_set_limits(handeye_controller *c, double speed_mm_s, double lo_x,
                                  double hi_x, double lo_y, double hi_y);

/* The command (u_x, u_y) mm/s the robot really applied after the last step: the law's observer
 * integrates it from the next step on (not with controller.feed_applied = false). */
int handeye_controller_applied(handeye_controller *c, double u_x, double u_y);

/* One camera frame: the measurement pm and the target ref (px) in, the command (u_x, u_y) mm/s
 * out. Returns HANDEYE_CONTROLLER_OK, or a code above with *u_x = *u_y = 0. */
int handeye_controller_step(handeye_controller *c, double pm_x, double pm_y, double ref_x,
                            double ref_y, double *u_x, double *u_y);

#ifdef __cplusplus
}}
#endif

#endif /* HANDEYE_CONTROLLER_H */
"""
    body = f"""/* {SOURCE}: the controller declared in {HEADER} (preset {ascii_text(source)},
 * law {law.kind}, digest {digest}); generated by `handeye-dashboard export`, do not edit. */
#include <math.h>

#include "{HEADER}"

/* The simulation rounds a*b+c twice; a fused multiply-add rounds once and changes the last bits */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("fp-contract=off")
#else
#pragma STDC FP_CONTRACT OFF
#endif

#define READY {_READY}
#define SUBSTEPS {preset.controller.substeps}

/* The law's packed parameters, in the order of laws/{law.kind}.py pack() */
static const double P[{len(law.pack(preset))}] = {{
{slots}
}};
static const double FDT = {preset.frame_dt_s!r}; /* frame period, s */
static const double H = {h!r}; /* substep = FDT / SUBSTEPS, s */
static const double SPEED = {speed}; /* robot.speed_limit_mm_s (INFINITY: none) */
static const double FEED = {feed}; /* controller.feed_applied */

/* command.limit: the applied command (*ax, *ay) of (ux, uy) under the limits lim: the speed norm
 * lim[0], then each axis's bounds lim[1..2], lim[3..4] */
static void limit(const double *lim, double ux, double uy, double *ax, double *ay)
{{
    double s = sqrt(ux * ux + uy * uy), k;
    if (s > lim[0]) {{
        k = lim[0] / s;
        ux = ux * k;
        uy = uy * k;
    }}
    if (ux < lim[1]) {{
        ux = lim[1];
    }} else if (ux > lim[2]) {{
        ux = lim[2];
    }}
    if (uy < lim[3]) {{
        uy = lim[3];
    }} else if (uy > lim[4]) {{
        uy = lim[4];
    }}
    *ax = ux;
    *ay = uy;
}}

/* command.fed: the command (*ax, *ay) a law's state keeps of its own (ux, uy): the applied one
 * (limit) when the feed flag lim[5] is set (the anti-windup), else its own. Inline: a law that
 * keeps no command leaves it unused without a warning. */
static inline void fed(const double *lim, double ux, double uy, double *ax, double *ay)
{{
    if (lim[5] != 0.0) {{
        limit(lim, ux, uy, ax, ay);
    }} else {{
        *ax = ux;
        *ay = uy;
    }}
}}
{template.LAW}
void handeye_controller_reset(handeye_controller *c, double pm_x, double pm_y)
{{
    reset(c->c, P, pm_x, pm_y, pm_x, pm_y);
    c->rest_x = pm_x;
    c->rest_y = pm_y;
    c->fresh = 1;
    c->ready = isfinite(pm_x) && isfinite(pm_y) ? READY : 0u;
    c->lim[0] = FEED != 0.0 ? SPEED : INFINITY;
    c->lim[1] = c->lim[3] = -INFINITY;
    c->lim[2] = c->lim[4] = INFINITY;
    c->lim[5] = FEED;
}}

int handeye_controller_set_limits(handeye_controller *c, double speed_mm_s, double lo_x,
                                  double hi_x, double lo_y, double hi_y)
{{
    if (!(speed_mm_s > 0.0) || !(lo_x <= 0.0 && 0.0 <= hi_x && lo_y <= 0.0 && 0.0 <= hi_y)) {{
        return HANDEYE_CONTROLLER_BAD_INPUT;
    }}
    c->lim[0] = speed_mm_s < SPEED ? speed_mm_s : SPEED;
    c->lim[1] = lo_x;
    c->lim[2] = hi_x;
    c->lim[3] = lo_y;
    c->lim[4] = hi_y;
    return HANDEYE_CONTROLLER_OK;
}}

int handeye_controller_applied(handeye_controller *c, double u_x, double u_y)
{{
    if (c->ready != READY) {{
        return HANDEYE_CONTROLLER_NOT_RESET;
    }}
    if (!(isfinite(u_x) && isfinite(u_y))) {{
        return HANDEYE_CONTROLLER_BAD_INPUT;
    }}
    if (FEED != 0.0) {{
        c->c[{u_x}] = u_x;
        c->c[{u_y}] = u_y;
    }}
    return HANDEYE_CONTROLLER_OK;
}}

int handeye_controller_step(handeye_controller *c, double pm_x, double pm_y, double ref_x,
                            double ref_y, double *u_x, double *u_y)
{{
    double dx, dy, ux, uy, before[{n_state}];
    int k;
    *u_x = *u_y = 0.0;
    if (c->ready != READY) {{
        return HANDEYE_CONTROLLER_NOT_RESET;
    }}
    if (!(isfinite(pm_x) && isfinite(pm_y) && isfinite(ref_x) && isfinite(ref_y))) {{
        return HANDEYE_CONTROLLER_BAD_INPUT;
    }}
    for (k = 0; k < {n_state}; k++) {{
        before[k] = c->c[k];
    }}
    if (c->fresh) {{ /* the kernel resets the law at its first frame, on that frame's target */
        reset(c->c, P, c->rest_x, c->rest_y, ref_x, ref_y);
    }}
    update(c->c, P, ref_x, ref_y, pm_x, pm_y, FDT, H, SUBSTEPS, c->lim, &dx, &dy);
    limit(c->lim, dx, dy, &ux, &uy); /* frame.control: the law's command under the limits */
    if (!(isfinite(ux) && isfinite(uy))) {{
        for (k = 0; k < {n_state}; k++) {{ /* the state as it was before the step */
            c->c[k] = before[k];
        }}
        c->ready = 0u;
        return HANDEYE_CONTROLLER_DIVERGED;
    }}
    c->fresh = 0;
    *u_x = ux;
    *u_y = uy;
    return HANDEYE_CONTROLLER_OK;
}}
"""
    return {HEADER: header, SOURCE: body}
