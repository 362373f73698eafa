"""Write a report folder: the figures (PNG + SVG), metrics.csv and a self-contained index.html.

index.html opens from disk with no server: it links only files of the same folder, by relative
name, and holds everything else (metrics table, each preset's TOML, the paper comparison) inline.
"""

from __future__ import annotations

import csv
import json
import dataclasses
import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from handeye_core import presets as store
from handeye_core.metrics import Metrics
from handeye_core.params import Preset
from handeye_core.scenario_kinds import facts
from handeye_core.sim import Simulation
from handeye_core.trace import Trace

from app.report.paper import Row

FIGURES = (
    ("fig2_image_plane", "Fig. 2 style: image-plane trajectories of hand and target"),
    ("fig3_error", "Fig. 3 style: error e = p - p* per axis"),
    ("fig4_control", "Fig. 4 style: control u per axis"),
    ("fig5_samples", "Fig. 5 style: sampled hand positions, numbered by frame"),
)


@dataclass(frozen=True)
class Run:
    """One preset's run in a report."""

    label: str
    source: str  # where the preset came from (file, built-in name, session)
    preset: Preset
    trace: Trace
    metrics: Metrics
    margins: dict | None = None  # the JSON of its margin search (handeye_core.margins), if asked
    bode: tuple = ()  # its frequency responses (handeye_core.frequency.BodeResult), if asked


@dataclass
class Group:
    """Runs drawn overlaid in one set of figures (file names start with ``prefix``)."""

    title: str
    runs: list[Run]
    prefix: str = ""
    published_rows: list[Row] = field(default_factory=list)
    published_hand: dict[int, tuple[float, float]] = field(default_factory=dict)
    figures: list[tuple[str, str]] = field(default_factory=list)  # (stem, caption) written


def run_preset(label: str, source: str, preset: Preset) -> Run:
    result = Simulation(preset).run()
    return Run(label, source, preset, result.trace, result.metrics)


def metric_columns() -> list[str]:
    cols: list[str] = []
    for f in dataclasses.fields(Metrics):
        if f.name in ("extra", "events"):  # events: one per [[disturbance]], not a column
            continue
        cols += [f"{f.name}_x", f"{f.name}_y"] if f.type == "Pair" else [f.name]
    return cols


def metric_row(m: Metrics) -> dict[str, object]:
    out: dict[str, object] = {}
    for f in dataclasses.fields(Metrics):
        if f.name in ("extra", "events"):
            continue
        value = getattr(m, f.name)
        if f.type == "Pair":
            out[f"{f.name}_x"], out[f"{f.name}_y"] = value
        else:
            out[f.name] = value
    return out


def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def write_report(groups: Sequence[Group], out: Path, title: str = "handeye report") -> list[Path]:
    """Draw every group's figures into ``out`` and write metrics.csv and index.html there."""
    from app.report import figures as F  # matplotlib: only needed here

    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for g in groups:
        curves = [F.Curve(r.label, r.preset, r.trace, r.metrics) for r in g.runs]
        g.figures = []
        for stem, caption in FIGURES:
            name = g.prefix + stem
            if stem == "fig5_samples":
                steps = [c for c in curves if facts(c.preset.scenario.kind).waypoints]
                if not steps:
                    continue  # Fig. 5 is for step tasks
                pub = F.Published(dict(g.published_hand)) if g.published_hand else None
                written += F.fig_samples(steps, out, name, pub)
            else:
                draw = {"fig2_image_plane": F.fig_image_plane, "fig3_error": F.fig_error,
                        "fig4_control": F.fig_control}[stem]
                written += draw(curves, out, name)
            g.figures.append((name, caption))
    written += _bode_figures(groups, out)
    written.append(_write_csv(groups, out / "metrics.csv"))
    searched = {f"{g.title}: {r.label}": r.margins for g in groups for r in g.runs
                if r.margins is not None}
    if searched:
        store.atomic_write_text(out / "margins.json", json.dumps(searched, indent=2) + "\n")
        written.append(out / "margins.json")
    page = out / "index.html"
    store.atomic_write_text(page, render_html(groups, title))
    page.chmod(0o644)  # a page to share (the atomic write's temporary file is private)
    written.append(page)
    return written


def _bode_figures(groups: Sequence[Group], out: Path) -> list[Path]:
    """Each run's Bode plots (one per input: {prefix}bode{k}_{input}.png/.svg, k the run's place
    in its group) as figures of its group, and bode.json with every curve."""
    from app.report.bode_figure import bode_figure

    written: list[Path] = []
    data = {}
    for g in groups:
        for k, r in enumerate(g.runs):
            for res in r.bode:
                req = res.request
                name = f"{g.prefix}bode{k}_{req.input}"
                what = ("target sine -> image " if req.input == "reference"
                        else "velocity sine on the hand -> image ") + req.axis
                written += bode_figure(res, out, name, f"{r.label}: {req.input} -> image "
                                       f"{req.axis}")
                g.figures.append((name, f"Bode plot of {r.label}: {what}, measured through the "
                                        f"kernel (handeye-dashboard bode)"
                                        + (", and the analytic LTI loop" if res.analytic
                                           is not None else "")))
                data.setdefault(f"{g.title}: {r.label}", {})[req.input] = res.to_dict()
    if data:
        store.atomic_write_text(out / "bode.json", json.dumps(data, indent=2, allow_nan=False)
                                + "\n")
        written.append(out / "bode.json")
    return written


def _write_csv(groups: Sequence[Group], path: Path) -> Path:
    cols = ["group", "run", "source"] + metric_columns()
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(cols)
        for g in groups:
            for r in g.runs:
                row = metric_row(r.metrics)
                writer.writerow([g.title, r.label, r.source] + [_cell(row[c]) for c in cols[3:]])
    return path


_CSS = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:1px solid #ccc}
figure{display:inline-block;margin:0.5em;vertical-align:top;max-width:520px}
figure img{width:100%;border:1px solid #eee}figcaption{font-size:0.85em;color:#444}
table{border-collapse:collapse;font-size:0.85em;margin:0.5em 0}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#f4f4f4}
td:first-child,th:first-child{text-align:left}
pre{background:#f8f8f8;border:1px solid #ddd;padding:0.6em;font-size:0.78em;max-height:24em;
overflow:auto}details{margin:0.4em 0}
"""

_SHOWN = (("status", "status"), ("catch_up_s", "catch-up (s)"),
          ("steady_rms_px_x", "steady RMS x (px)"), ("steady_rms_px_y", "steady RMS y (px)"),
          ("steady_max_px_x", "steady max x (px)"), ("steady_max_px_y", "steady max y (px)"),
          ("reach_s", "reach (s)"), ("final_error_px", "final error (px)"),
          ("effort_rms_mm_s_x", "effort RMS x (mm/s)"), ("effort_rms_mm_s_y", "effort RMS y (mm/s)"),
          ("chatter_mm_s2_x", "chatter x (mm/s²)"), ("chatter_mm_s2_y", "chatter y (mm/s²)"),
          ("steps", "steps"))


def _certificate_cell(cert: dict | None) -> str:
    """A run's certified Ĵ factor range in words ("-" when none was asked)."""
    if cert is None:
        return "-"
    if cert["jhat_factor"] is None:
        return f"none: {cert['reason']}"
    lo, hi = cert["jhat_factor"]
    at = f" at E = {cert['e_px']:g} px" if cert["e_px"] is not None else ""
    return f"{lo:.4g} – {hi:.4g} ({cert['kind']}{at})"


def _margins_html(runs: Sequence[Run]) -> str:
    """The table of the runs' margins: each value, and where it first fails."""
    from handeye_core.margins import NAMES

    e = html.escape
    out = ["<h3>Margins of the nonlinear loop</h3><p>The last value of each knob, moved from the "
           "preset's own, at which a run still finishes, catches up and holds its worse-axis "
           "steady RMS within the band; in brackets the next value of the grid, which does not "
           "(<code>handeye-dashboard margins</code>; all of it in "
           "<a href='margins.json'>margins.json</a>). The certificate: the Ĵ factor range of "
           "the local stability certificate (the ADRC's sector LMI at E = the band, the LADRC's "
           "exact linear check; it claims stability, not the band).</p><table><tr><th>run</th>"
           + "".join(f"<th>{e(n)}</th>" for n in NAMES) + "<th>certificate</th></tr>"]
    for r in runs:
        m = r.margins
        if m is None:
            continue
        if "problem" in m:
            out.append(f"<tr><td>{e(r.label)}</td><td colspan='{len(NAMES) + 1}'>"
                       f"{e(m['problem'])}</td></tr>")
            continue
        cells = []
        for n in NAMES:
            d = m["details"][n]
            if d["value"] is None:
                cells.append("n/a")
                continue
            pairs = (zip(d["value"], d["outside"]) if n == "jhat_factor"
                     else [(d["value"], d["outside"])])
            cells.append(" – ".join(f"{v:.4g} ({'end' if o is None else f'{o:.4g}'})"
                                    for v, o in pairs))
        cells.append(_certificate_cell(m.get("certificate")))
        out.append(f"<tr><td>{e(r.label)}</td>" + "".join(f"<td>{e(c)}</td>" for c in cells)
                   + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def render_html(groups: Sequence[Group], title: str) -> str:
    """The report page (only relative links to files of the same folder)."""
    e = html.escape
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{e(title)}"
             f"</title><style>{_CSS}</style></head><body><h1>{e(title)}</h1>",
             "<p>Figures as PNG (click for the SVG). Metrics of the whole runs: "
             "<a href='metrics.csv'>metrics.csv</a>.</p>"]
    for g in groups:
        parts.append(f"<h2>{e(g.title)}</h2>")
        for name, caption in g.figures:
            parts.append(f"<figure><a href='{e(name)}.svg'><img src='{e(name)}.png' "
                         f"alt='{e(caption)}'></a><figcaption>{e(caption)}</figcaption></figure>")
        parts.append("<table><tr><th>run</th>" + "".join(f"<th>{e(h)}</th>" for _, h in _SHOWN)
                     + "</tr>")
        for r in g.runs:
            row = metric_row(r.metrics)
            parts.append(f"<tr><td>{e(r.label)}</td>" + "".join(
                f"<td>{e(_cell(row[k]) or '-')}</td>" for k, _ in _SHOWN) + "</tr>")
        parts.append("</table>")
        if any(r.margins is not None for r in g.runs):
            parts.append(_margins_html(g.runs))
        if g.published_rows:
            parts.append("<h3>Published in the paper, and reproduced</h3><table><tr><th>what</th>"
                         "<th>paper</th><th>reproduced</th><th>how close</th></tr>")
            for pr in g.published_rows:
                parts.append(f"<tr><td>{e(pr.what)}</td><td>{e(pr.published)}</td>"
                             f"<td>{e(pr.reproduced)}</td><td>{e(pr.closeness)}</td></tr>")
            parts.append("</table>")
        for r in g.runs:
            parts.append(f"<details><summary>Preset of {e(r.label)} ({e(r.source)})</summary>"
                         f"<pre>{e(store.dumps(r.preset))}</pre></details>")
    parts.append("<p><small>Made by <code>handeye-dashboard report</code>.</small></p>"
                 "</body></html>\n")
    return "\n".join(parts)
