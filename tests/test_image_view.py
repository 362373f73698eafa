"""Tests of the image-plane view (app.gui.widgets.image_view): geometry and colours, not stored pictures."""

from __future__ import annotations

import numpy as np

from app.gui.widgets import image_view as iv
from app.gui.widgets.image_view import ImageView


def near(img: np.ndarray, col: float, row: float, color: tuple[int, int, int], r: int = 1) -> bool:
    c, rr = int(round(col)), int(round(row))
    patch = img[max(rr - r, 0): rr + r + 1, max(c - r, 0): c + r + 1]
    return bool((patch == color).all(axis=-1).any())


def test_size_keeps_the_camera_aspect() -> None:
    v = ImageView((582, 512), out_width=291)
    img = v.render(None, None)
    assert img.shape == (256, 291, 3) and img.dtype == np.uint8


def test_border_and_centre_are_drawn() -> None:
    v = ImageView((600, 400), out_width=300)
    img = v.render(None, None)
    assert (img[0, :] == iv.BORDER).all() and (img[:, -1] == iv.BORDER).all()
    assert (img[100, 150] == iv.CENTRE).all()  # image point (0, 0) is the centre


def test_hand_and_target_land_where_the_camera_convention_says() -> None:
    v = ImageView((600, 400), out_width=300)  # 0.5 output px per image px
    img = v.render(target_px=(100.0, -50.0), hand_px=(-200.0, 120.0))
    # x right, y down, origin at the centre (150, 100) of the output.
    assert (img[round(100 + 120 * 0.5), round(150 - 200 * 0.5)] == iv.HAND).all()
    assert near(img, 150 + 100 * 0.5, 100 - 50 * 0.5, iv.TARGET, r=v.width // 60 + 2)
    # The error vector joins them: its midpoint is drawn.
    mid = v.to_pixels(np.array([(-200 + 100) / 2, (120 - 50) / 2]))
    assert near(img, mid[0], mid[1], iv.ERROR)


def test_trails_are_continuous_lines() -> None:
    v = ImageView((400, 400), out_width=200)
    trail = np.array([[-150.0, 0.0], [150.0, 0.0]])
    img = v.render(None, None, hand_trail_px=trail)
    row = img[100]
    cols = np.flatnonzero((row == iv.HAND_TRAIL).all(axis=-1))
    # A horizontal trail from x = -150 to 150 px covers output columns 25..175 without gaps
    # (the centre cross may overdraw a few).
    assert cols.min() <= 26 and cols.max() >= 174
    assert len(cols) >= 150 - 2 * (v.width // 40) - 2


def test_points_outside_the_image_or_not_finite_are_ignored() -> None:
    v = ImageView((400, 300), out_width=200)
    base = v.render(None, None)
    img = v.render(target_px=(1e6, 1e6), hand_px=(float("nan"), 0.0),
                   target_trail_px=np.array([[1e5, 1e5], [2e5, 2e5]]))
    # Only the error vector could enter the picture; nothing crashed and the frame stays valid.
    assert img.shape == base.shape
    assert not (img == iv.TARGET).all(axis=-1).any()
    assert not (img == iv.HAND).all(axis=-1).any()


def test_image_mode_draws_the_camera_frame_the_detection_and_lost_frames() -> None:
    v = ImageView((600, 400), out_width=300)  # half scale
    frame = np.full((400, 600), 30, np.uint8)
    frame[190:211, 390:411] = 230  # a bright blob at image (100, 0): view pixel (200, 100)
    img = v.render((0.0, 0.0), (100.0, 0.0), frame=frame, detection_px=(100.0, 0.0),
                   lost_px=np.array([[-200.0, 150.0]]))
    assert (img[20, 20] == (30, 30, 30)).all()  # the frame is the background, not the view's
    assert near(img, 200 + 6, 100, iv.DETECTION)  # the cross's arm right of the detection
    assert near(img, 50, 175, iv.LOST, r=2)  # image (-200, 150) -> view (50, 175)
    assert (img[0, :] == iv.BORDER).all()
