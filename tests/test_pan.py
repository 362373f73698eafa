"""The full-run charts' pan range (app.gui.widgets.pan): concurrent pans are none of them lost."""

from __future__ import annotations

import threading

from app.gui.widgets.pan import PanRange


def test_the_shown_span_follows_span_start_and_the_run_end() -> None:
    pan = PanRange()
    assert pan.shown(30.0) is None  # the whole run
    pan.set_span(10.0)
    pan.set_start(5.0)
    assert pan.shown(30.0) == (5.0, 15.0)
    assert pan.shown(12.0) == (2.0, 12.0)  # past the end: the last span up to the end
    assert pan.take_dirty() and not pan.take_dirty()


def test_pans_pressed_at_once_from_many_threads_all_count() -> None:
    pan = PanRange()
    pan.set_span(10.0)
    pan.drawn_to(1000.0)
    go = threading.Barrier(8)

    def press() -> None:
        go.wait()
        for _ in range(5):
            pan.pan("▶", 1000.0)

    threads = [threading.Thread(target=press) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # 40 presses of half a span each (5 s) from 0 s: a press lost to another's would show less.
    assert pan.shown() == (200.0, 210.0)
    pan.pan("⏭", 990.0)
    assert pan.shown() == (990.0, 1000.0)
    pan.pan("⏮", 990.0)
    assert pan.shown() == (0.0, 10.0)
