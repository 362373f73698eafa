"""`handeye-dashboard report`: every figure written, readable, not blank; a page with only local links.

Oracles: the PNG files themselves (decoded by Pillow, matplotlib's own dependency), the HTML parsed
by the standard library, the paper's published Fig. 5 numbers typed in from its text.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
from PIL import Image  # noqa: E402  (matplotlib depends on Pillow)

from app.cli.main import main  # noqa: E402
from app.report.figures import envelope  # noqa: E402


class Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[str] = []

    def handle_starttag(self, tag, attrs) -> None:
        for key, value in attrs:
            if key in ("src", "href") and value:
                self.refs.append(value)


def local_refs(page: Path) -> list[str]:
    parser = Links()
    parser.feed(page.read_text(encoding="utf-8"))
    return parser.refs


def assert_figure(png: Path) -> None:
    img = np.asarray(Image.open(png).convert("L"), dtype=float)
    h, w = img.shape
    # 3.5 in at 300 dpi, trimmed to the drawing: a column-width figure at print resolution
    assert 800 <= w <= 1300 and 500 <= h <= 1400, (png.name, w, h)
    ink = (img < 200).mean()
    assert 0.01 < ink < 0.5, (png.name, ink)  # drawn on, not a flat page, not a black one
    assert img.std() > 20


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report")
    assert main(["report", "paper-simulation", "ibvs-circle", "--out", str(out),
                 "--duration", "12"]) == 0
    return out


def test_report_writes_every_figure_as_png_and_svg(report: Path) -> None:
    for stem in ("fig2_image_plane", "fig3_error", "fig4_control"):
        assert_figure(report / f"{stem}.png")
        svg = report / f"{stem}.svg"
        assert svg.read_text(encoding="utf-8").lstrip().startswith("<?xml")
        assert svg.stat().st_size < 300_000  # long traces are decimated for drawing
    assert not (report / "fig5_samples.png").exists()  # no step task among these presets


def test_index_html_links_only_files_that_exist_and_holds_the_tomls(report: Path) -> None:
    page = report / "index.html"
    refs = local_refs(page)
    assert any(r.endswith(".png") for r in refs) and "metrics.csv" in refs
    for ref in refs:
        assert "/" not in ref and ":" not in ref, ref  # relative, same folder: opens from disk
        assert (report / ref).is_file(), ref
    text = page.read_text(encoding="utf-8")
    assert "[controller.x]" in text and 'kind = &quot;ibvs&quot;' in text


def test_metrics_csv_has_one_row_per_preset_from_the_whole_run(report: Path) -> None:
    rows = list(csv.DictReader((report / "metrics.csv").open(encoding="utf-8")))
    assert [r["run"] for r in rows] == ["paper-simulation", "ibvs-circle"]
    assert all(int(r["steps"]) == 12_000 for r in rows)  # 12 s at 1 ms: not decimated


def test_paper_report_puts_fig5_published_samples_beside_the_reproduced(tmp_path: Path) -> None:
    assert main(["report", "--paper", "--out", str(tmp_path), "--duration", "10"]) == 0
    assert_figure(tmp_path / "sec42_fig5_samples.png")
    assert_figure(tmp_path / "sec41_fig2_image_plane.png")
    text = (tmp_path / "index.html").read_text(encoding="utf-8")
    # Fig. 5 as published: (17, 4) at sample 0, (71, 79) at 9, (200, 207) at 16.
    for published in ("(17.0, 4.0)", "(71.0, 79.0)", "(200.0, 207.0)", "(113.0, 108.0)"):
        assert published in text
    assert "hand at sample 9" in text and "catches up quickly" in text


def test_envelope_keeps_the_extremes_and_bounds_the_points() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(100_000) * 1e-3
    y = np.sin(t) + rng.normal(0, 0.1, t.size)
    y[54_321] = 9.0
    td, yd = envelope(t, y, 1000)
    assert len(td) <= 1000 and td[0] == t[0] and td[-1] == t[-1]
    assert yd.max() == y.max() and yd.min() == y.min()
    assert np.all(np.diff(td) > 0)


def test_without_matplotlib_the_core_imports_and_report_says_which_extra(tmp_path: Path) -> None:
    code = ("import sys; sys.modules['matplotlib'] = None\n"
            "import handeye_core.session, handeye_core.sim\nfrom app.cli.main import main\n"
            f"sys.exit(main(['report', 'paper-simulation', '--out', r'{tmp_path}']))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install -e ".[report]"' in lines[0]


def test_report_margins_hold_at_their_values_and_a_preset_without_is_said(tmp_path: Path) -> None:
    """`report --margins`: margins.json and a table per group; the delay margin of the LADRC
    holds in a fresh run and fails one frame past; the ADRC, which catches up only after 7 s,
    holds nothing in 3 s runs and its row says so instead of failing the report."""
    import json

    from handeye_core.presets import load_builtin
    from handeye_core.sim import Simulation
    from handeye_core.sweep import with_values

    out = tmp_path / "r"
    assert main(["report", "ladrc-circle", "paper-simulation", "--out", str(out), "--duration",
                 "3", "--set", "metrics.settle_s=1.5", "--margins"]) == 0
    got = json.loads((out / "margins.json").read_text())
    ladrc = next(v for k, v in got.items() if k.endswith(": ladrc-circle"))
    adrc = next(v for k, v in got.items() if k.endswith(": paper-simulation"))
    assert "does not hold the rule itself" in adrc["problem"]
    base = load_builtin("ladrc-circle", overrides={"scenario.duration_s": 3.0,
                                                   "metrics.settle_s": 1.5})
    for delay, ok in ((ladrc["delay_frames_max"], True),
                      (ladrc["details"]["delay_frames_max"]["outside"], False)):
        p = with_values(base, {"camera.delay_frames": delay})
        m = Simulation(p, record=False).run().metrics
        assert (m.status == "finished" and m.catch_up_s is not None
                and max(m.steady_rms_px) <= 5.0) is ok
    from handeye_core.certificate import certify

    apart = json.loads(json.dumps(certify(base, 5.0).to_dict()))
    for d in (apart, ladrc["certificate"]):
        d.pop("elapsed_s")
    assert ladrc["certificate"] == apart
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "Margins of the nonlinear loop" in page and "does not hold the rule itself" in page
    lo, hi = ladrc["certificate"]["jhat_factor"]
    assert f"{lo:.4g} – {hi:.4g} (exact)" in page
    assert all((out / ref).exists() for ref in local_refs(out / "index.html"))
