"""Real-browser tests: Playwright driving Debian's Chromium against one shared dashboard server.

Skipped, with the reason shown, when playwright or /usr/bin/chromium is missing (.ci/run installs
chromium). One server, one browser and one page are shared by the module to keep this fast.
"""

from __future__ import annotations


import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from devtools.chromium import CHROMIUM, CHROMIUM_ARGS
from handeye_core import presets as store
from helpers import wait_for


try:
    from playwright.sync_api import expect, sync_playwright
except ImportError:  # pragma: no cover - depends on the machine
    sync_playwright = None

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(sync_playwright is None, reason="playwright (python) is not installed"),
    pytest.mark.skipif(not CHROMIUM.exists(),
                       reason=f"{CHROMIUM} is missing (apt-get install chromium)"),
]


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory):
    import viser

    from app.gui.dashboard import Dashboard

    from app.runtime.paths import default_presets_dir

    # The default user folder, as `handeye-dashboard` in a checkout uses it ($XDG_DATA_HOME points
    # at a temporary folder for the tests, see conftest.py).
    folder = default_presets_dir()
    folder.mkdir(parents=True, exist_ok=True)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    # 10 Hz pushes: software-rendered Chromium on 2 CI cores stays responsive to typing.
    dash = Dashboard(server, store.load_builtin("paper-simulation"), "paper-simulation", folder,
                     render_hz=10.0)
    dash.start()
    yield dash, server, folder
    dash.stop()
    server.stop()


@pytest.fixture(scope="module")
def page(app):
    _, server, _ = app
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
        pg = browser.new_page(viewport={"width": 1500, "height": 900})
        pg.goto(f"http://127.0.0.1:{server.get_port()}")
        pg.set_default_timeout(30_000)
        pg.get_by_role("button", name="Play", exact=True).wait_for(timeout=60_000)
        yield pg
        browser.close()


def by_id(page, handle):
    return page.locator(f'[id="{handle._impl.uuid}"]')


def row_input(page, handle):
    """The input of a control's row (text inputs carry no id of their own)."""
    label = page.locator(f'label[for="{handle._impl.uuid}"]')
    return label.locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input")


def test_page_loads_and_the_3d_canvas_renders(app, page) -> None:
    dash, server, _ = app
    expect(page.locator("canvas").first).to_be_visible()
    wait_for(lambda: len(server.get_clients()) == 1, what="the tab to connect")
    client = next(iter(server.get_clients().values()))
    frame = client.get_render(height=240, width=320)
    assert frame.shape[:2] == (240, 320)
    rgb = np.asarray(frame)[..., :3].astype(float)
    # A rendered scene (grid, arm, frustum) is not one flat colour.
    assert rgb.std() > 5.0
    wait_for(lambda: dash.runner.view().t > 0.2, what="the simulation to run")


def test_a_gain_typed_in_the_browser_reaches_the_simulation_and_the_saved_preset(app, page) -> None:
    dash, _, folder = app
    number = dash.gains.controls["controller.x.k0"].handles[0]
    box = by_id(page, number)
    # force: the panel re-renders while the run goes on; skip Playwright's "stable" wait.
    box.fill("123.5", force=True)
    box.press("Enter")
    wait_for(lambda: dash.runner.sim.preset.controller.x.k0 == 123.5, what="k0 in the sim")
    assert dash.runner.sim.preset.controller.y.k0 == 60.0
    expect(page.get_by_text("1 gain(s) differ", exact=False)).to_be_visible()
    page.get_by_role("tab", name="Presets").click()
    name = row_input(page, dash.presets.name)
    name.fill("browser-test", force=True)
    name.press("Enter")
    wait_for(lambda: dash.presets.name.value == "browser-test", what="the name to arrive")
    page.get_by_role("button", name="Save preset", exact=True).click()
    path = folder / "browser-test.toml"
    wait_for(path.exists, what="the saved file")
    assert store.load(path).controller.x.k0 == 123.5
    page.get_by_role("tab", name="Gains").click()


def test_a_broken_upload_shows_a_notification_and_changes_nothing(app, page, tmp_path) -> None:
    dash, _, _ = app
    before = dash.editor.preset
    page.get_by_role("tab", name="Presets").click()
    bad = store.builtin_text("paper-simulation").replace("j_hat = 0.9", "j_hat = 0.0", 1)
    upload = page.locator(f'[id="file_upload_{dash.presets.upload_button._impl.uuid}"]')
    upload.set_input_files(files=[{"name": "bad.toml", "mimeType": "application/toml",
                                   "buffer": bad.encode()}])
    note = page.locator(".mantine-Notification-root", has_text="controller.x.j_hat")
    expect(note).to_be_visible(timeout=15_000)
    expect(note).to_contain_text("bad.toml")
    # Only the refusal: viser's own "File uploaded successfully." toast is removed.
    page.wait_for_timeout(1000)
    expect(page.get_by_text("File uploaded successfully.")).to_have_count(0)
    assert dash.editor.preset == before
    assert dash.runner.sim.preset == before
    page.get_by_role("tab", name="Gains").click()


def test_choosing_a_comparison_preset_shows_its_metrics_column(app, page) -> None:
    dash, _, _ = app
    page.get_by_role("tab", name="Compare & tune").click()
    box = page.get_by_label("Compare with", exact=True)
    box.click(force=True)
    page.get_by_role("option", name="ibvs-circle (built-in)", exact=True).click()
    wait_for(lambda: dash.runner.view().ghost is not None, what="the comparison run")
    assert dash.runner.view().ghost.name == "ibvs-circle"
    expect(page.get_by_text("ibvs-circle (ibvs)", exact=False).first).to_be_visible()
    page.get_by_role("tab", name="Gains").click()


REPO = Path(__file__).resolve().parent.parent


def _shipped() -> dict[str, tuple[bytes, int]]:
    return {p.name: (p.read_bytes(), p.stat().st_mode) for p in (REPO / "presets").iterdir()
            if p.is_file()}


def test_a_preset_saved_in_a_checkout_validates_and_leaves_the_builtins_alone(app, page) -> None:
    dash, _, folder = app
    before = _shipped()
    page.get_by_role("tab", name="Presets").click()
    page.get_by_label("Preset", exact=True).click(force=True)
    page.get_by_role("option", name="paper-simulation-tuned (built-in)", exact=True).click()
    page.get_by_role("button", name="Load preset", exact=True).click()
    wait_for(lambda: dash.editor.loaded_name == "paper-simulation-tuned", what="the load")
    # The suggested name is one Save accepts: no typing needed.
    wait_for(lambda: dash.presets.name.value == "my-paper-simulation-tuned", what="the name")
    expect(row_input(page, dash.presets.name)).to_have_value("my-paper-simulation-tuned")
    page.get_by_role("tab", name="Gains").click()
    box = by_id(page, dash.gains.controls["controller.x.k0"].handles[0])
    box.fill("150", force=True)
    box.press("Enter")
    wait_for(lambda: dash.runner.sim.preset.controller.x.k0 == 150.0, what="k0 in the sim")
    page.get_by_role("tab", name="Presets").click()
    page.get_by_role("button", name="Save preset", exact=True).click()
    path = folder / "my-paper-simulation-tuned.toml"
    wait_for(path.exists, what="the saved file")
    expect(page.locator(".mantine-Notification-root", has_text="Preset saved")).to_be_visible()
    assert path.stat().st_mode & 0o777 == 0o666 & ~_umask()
    result = subprocess.run([sys.executable, "-m", "app.cli", "validate", str(path)], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 passed, 0 failed" in result.stdout
    assert _shipped() == before  # presets/ holds only what ships, unchanged
    assert folder not in (REPO / "presets").parents and folder != REPO / "presets"
    page.get_by_role("tab", name="Gains").click()


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old
