"""How the project drives headless Chromium (screenshots, benchmarks, browser tests).

Debian's package (``apt-get install chromium``), never a browser downloaded by Playwright. The
flags keep it off this machine's closed network; WebGL still renders, in software.
"""

from __future__ import annotations

from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync")


def launch(playwright):
    """Debian's Chromium, headless, through a started Playwright (``sync_playwright().start()``)."""
    return playwright.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))


#: Frames per second a test page's 3D view is drawn at most (``new_page``'s default).
TEST_WEBGL_HZ = 2.0

# WebGL draws (and clears) at most ``hz`` times a second: in the tasks between, they do nothing,
# so the canvas is not redrawn and keeps showing its last frame; a task that resizes a canvas
# draws in full. Everything else on the page (three.js's loop, React, Mantine, uPlot,
# Playwright's own checks) runs at its natural rate.
# Why: without a GPU, viser's 3D view is drawn in software, and while the run plays (a scene
# update every 100 ms keeps viser's on-demand loop drawing) one tab's Chromium used 166 % of
# this 2-core machine, its GPU process 140 %, whatever the view's size; with this cap at 2 Hz,
# 57-60 % (at 5 Hz 70-78 %, at 1 Hz 46-57 %; measured). That starved the server under test and the page's own
# frames, so clicks waited past their timeouts. Hiding the canvas with CSS saved nothing:
# three.js kept drawing at the old size.
_WEBGL_CAP_JS = """((minMs) => {
  let decided = false, allowed = true, last = -Infinity;
  const allow = () => {  // one decision per task: a three.js render is one synchronous task
    if (!decided) {
      decided = true;
      const now = performance.now();
      allowed = now - last >= minMs;
      if (allowed) last = now;
      queueMicrotask(() => { decided = false; });
    }
    return allowed;
  };
  // A canvas resized in this task (viser's get_render resizes the renderer, draws and reads the
  // pixels back, then restores it) is drawn in full: a resize also clears the drawing buffer.
  for (const dim of ["width", "height"]) {
    const d = Object.getOwnPropertyDescriptor(HTMLCanvasElement.prototype, dim);
    Object.defineProperty(HTMLCanvasElement.prototype, dim, {
      get: d.get, configurable: true, enumerable: d.enumerable,
      set(v) {
        if (v !== d.get.call(this)) {
          allow();
          allowed = true;
          last = performance.now();
        }
        d.set.call(this, v);
      },
    });
  }
  const names = ["clear", "clearBufferfv", "clearBufferiv", "clearBufferuiv", "clearBufferfi",
                 "drawArrays", "drawElements", "drawArraysInstanced", "drawElementsInstanced",
                 "drawRangeElements", "blitFramebuffer"];
  for (const C of [window.WebGLRenderingContext, window.WebGL2RenderingContext]) {
    if (!C) continue;
    for (const n of names) {
      const f = C.prototype[n];
      if (typeof f === "function") C.prototype[n] = function (...a) { if (allow()) return f.apply(this, a); };
    }
  }
})(%r)"""


def new_page(browser, *, webgl_hz: float | None = TEST_WEBGL_HZ, **context):
    """A new page of ``browser`` (Playwright ``new_page`` arguments in ``context``) whose WebGL
    canvases are redrawn at most ``webgl_hz`` times a second (None: at the browser's own rate,
    for figures of the page's own speed)."""
    page = browser.new_page(**context)
    if webgl_hz is not None:
        page.add_init_script(_WEBGL_CAP_JS % (1000.0 / webgl_hz))
    return page


def open_dashboard(browser, port: int, width: int = 1500, height: int = 900, *,
                   timeout_ms: float = 30_000, webgl_hz: float | None = TEST_WEBGL_HZ,
                   **context):
    """A new page on the dashboard at ``port`` (``new_page``'s WebGL cap), once its GUI is up
    (the Play button shows).

    Toasts (e.g. "Software WebGL rendering detected") let mouse clicks through, so they never
    swallow a click meant for the control under them.
    """
    page = new_page(browser, webgl_hz=webgl_hz, viewport={"width": width, "height": height},
                    **context)
    page.goto(f"http://127.0.0.1:{port}")
    page.set_default_timeout(timeout_ms)
    page.get_by_role("button", name="Play", exact=True).wait_for(timeout=max(timeout_ms, 60_000))
    page.add_style_tag(content=".mantine-Notification-root { pointer-events: none !important; }")
    return page
