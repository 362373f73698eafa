"""The response charts' look, shared by the dashboard's Live panel and the rig's page.

Both draw image error e = p - p* and the control u per axis against time with viser's uPlot: the
same colours, series (live x, y; the compared run dashed, the pinned run dotted; the change lines
on their own 0..1 scale; an invisible series per hover key) and scales.
"""

from __future__ import annotations

from typing import Any

X_COLOR, Y_COLOR = "#1f77b4", "#d62728"
COMPARED_X_COLOR, COMPARED_Y_COLOR = "#7fb2d9", "#ea9393"  # faded x / y for the comparison run
REF_X_COLOR, REF_Y_COLOR = "#0b2f52", "#6b0f0f"  # dark x / y for the pinned reference
MARK_COLOR = "#8a8a8a"
_DASH, _REF_DASH = (6.0, 4.0), (2.0, 3.0)


def short_key(key: str) -> str:
    """A chart-legend name for a dotted key: ``controller.x.k0`` -> ``x.k0``."""
    return key.removeprefix("controller.")


def series(unit: str, compared: str | None, pinned: bool, keys: tuple[str, ...]) -> tuple[dict, ...]:
    """Live x, y; the compared run's x, y (dashed) and the pinned run's (dotted) when present;
    the change lines; one invisible series per hover key (only its legend value shows)."""
    out = [{"label": "t [s]"},
           {"label": f"x [{unit}]", "stroke": X_COLOR, "width": 1.5},
           {"label": f"y [{unit}]", "stroke": Y_COLOR, "width": 1.5}]
    if compared is not None:
        out += [{"label": f"{compared} x", "stroke": COMPARED_X_COLOR, "width": 1.2, "dash": _DASH},
                {"label": f"{compared} y", "stroke": COMPARED_Y_COLOR, "width": 1.2, "dash": _DASH}]
    if pinned:
        out += [{"label": "pinned x", "stroke": REF_X_COLOR, "width": 1.4, "dash": _REF_DASH},
                {"label": "pinned y", "stroke": REF_Y_COLOR, "width": 1.4, "dash": _REF_DASH}]
    # On a time scale uPlot formats a string "value" as a date template: a plain text shows as is
    # (here: nothing), so the legend does not print the marker's -1 / 2 data.
    out.append({"label": "│ change", "stroke": MARK_COLOR, "width": 1.0, "scale": "mark",
                "value": " ", "points": {"show": False}})
    for i, key in enumerate(keys):
        out.append({"label": short_key(key), "stroke": "rgba(0,0,0,0)", "width": 0.0,
                    "scale": f"key{i}", "points": {"show": False}})
    return tuple(out)


def scales(keys: tuple[str, ...]) -> dict:
    """uPlot scales for series(..., keys): x in seconds, the change lines' 0..1, one per hover key."""
    out: dict[str, Any] = {"x": {"time": False}, "mark": {"range": [0.0, 1.0], "time": True}}
    for i in range(len(keys)):
        out[f"key{i}"] = {"auto": True}
    return out
