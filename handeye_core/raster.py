"""Image mode's camera, compiled: imaging.py's render and blob detector, in a window round it.

The kernel (kernel.py) calls :func:`measure` once a camera frame of an image-mode member, so an
image member steps in the kernel like a projection member. It is imaging.py's chain, rule for
rule, with OpenCV's integer arithmetic written out, so the detection equals OpenCV's
(tests/test_raster.py: within 1e-6 px, and the same frames pixel for pixel):

- the rim: imaging.rim_points (the disc facing the camera, RIM_MIN..RIM_MAX vertices);
- the disc's coverage: the rim filled at SUPER x SUPER sub-pixels as ``cv2.fillPoly`` (LINE_8,
  shift 8) fills it (its scan-line rule and the 8-connected lines of its edges), counted per
  pixel and averaged as ``cv2.resize(..., INTER_AREA)`` does, then the grey level in float32 as
  imaging.Renderer._fill rounds it;
- the defocus blur: ``cv2.GaussianBlur`` on 8 bits, OpenCV's bit-exact fixed-point kernel
  (:func:`blur_taps`, 8 fractional bits) and rounding, border replicated, in the same window;
- the sensor noise: Gaussian, rounded to whole DN and saturated as ``cv2.randn`` + ``cv2.add``,
  but from its own seeded stream (a counter hash of the seed, the frame and the pixel) and drawn
  only in the window: the same statistics as OpenCV's, not its numbers;
- the detection: threshold half-way (OpenCV's integer threshold), the blob with the largest
  bounding box among the 8-connected components (``cv2.findContours``' outer blobs), its
  thresholded area in that box, the border and area rules, and the centroid of the grey levels
  above background in the box plus ``2 + ceil(3 blur)`` px (``cv2.moments``).

Outside the window the frame is the uniform background, which no rule of the detector can see
(it is below the threshold and adds nothing above background), so only the window is drawn.
The one place it is not OpenCV's pixel for pixel is a rim cut by the image border, where OpenCV
clips the polygon's edges to the drawing (the verdict there is the same: "outside the image").

Everything here runs as plain Python too (the kernel's interpreted twin, interpret.py): integer
arithmetic is written so it gives the same numbers in both (C's truncating division spelled out,
masks instead of overflow), float32 is numpy's float32. No function allocates: the caller hands
in one int64 scratch array of :func:`scratch_size` elements.
"""

from __future__ import annotations

import math

import numpy as np

from .camera import IN_FRONT_MM
from .jit import njit

SHIFT = 8  # fractional bits of the polygon's vertices (1/256 px), as imaging.py
SUPER = 8  # sub-pixels per pixel (per axis) of the coverage
MAX_SUPER_PX = 2_000_000  # a larger disc is drawn with fewer sub-pixels
RIM_MIN, RIM_MAX = 32, 256  # vertices of the projected rim
FAR_PX = 1.0e5  # a rim further out than this is not drawn
MAX_TAPS = 121  # the longest blur kernel: blur_px <= 20 (params.MarkerParams)

# why a frame has no detection (FOUND: it has one); imaging.Detection.why's words
FOUND, BEHIND, OUTSIDE, TOO_SMALL, NOT_FOUND = range(5)
WHY = ("", "behind the camera", "outside the image", "too small", "not found")

# the marker's packed constants (pack_marker): N_MK floats
MK_SIZE, MK_LEVEL, MK_BG, MK_BLUR, MK_NOISE, MK_MIN_AREA, MK_W, MK_H, MK_SEED, MK_KSIZE = range(10)
MK_TAPS = 10  # MAX_TAPS raw taps of the blur kernel (1/256)
N_MK = MK_TAPS + MAX_TAPS

N_LUT = 96  # the levels' table: lut[c] for c covered sub-pixels (c <= SUPER^2), then:
SPAN_A, SPAN_B = 72, 80  # a pixel row's sub-row spans (first, last sub-pixel), SUPER each
LUT_TAG = 95  # the sub-pixel count the levels are of
_XY_SHIFT = 16  # OpenCV's drawing fixed point (drawing.cpp)
_XY_ONE = 1 << _XY_SHIFT
_M32 = 0xFFFFFFFF


# -- packing (Python) ---------------------------------------------------------------------------
def blur_taps(sigma: float) -> list[int]:
    """OpenCV's Gaussian kernel for 8-bit images (GaussianBlur with ksize (0, 0)), in 1/256:
    ksize = round(6 sigma + 1) | 1, the exact Gaussian normalised to sum 1, then rounded to 8
    fractional bits with the error carried from tap to tap and the centre tap making the sum
    exactly 256 (smooth.dispatch.cpp: getGaussianKernelBitExact, getGaussianKernelFixedPoint_ED)."""
    n = int(round(sigma * 3 * 2 + 1)) | 1  # cvRound: half to even, as Python's round
    if n == 1:
        return [256]
    scale2 = -0.125 / (sigma * sigma)  # x below is twice the offset from the centre
    half = (n - 1) // 2
    values = []
    total = 0.0
    x = 1 - n
    for _ in range(half):
        t = math.exp(float(x * x) * scale2)
        values.append(t)
        total += t
        x += 2
    total = total * 2.0 + 1.0
    mul = 1.0 / total
    taps = [0] * n
    err = 0.0
    fixed = 0
    for i in range(half):
        adj = values[i] * mul * 256.0 + err
        v = round(adj)
        err = adj - v
        taps[i] = taps[n - 1 - i] = v
        fixed += v
    taps[half] = 256 - 2 * fixed
    return taps


def pack_marker(mk: np.ndarray, marker, width: int, height: int, seed: int) -> None:
    """Write a marker (params.MarkerParams) seen by a width x height camera into mk (N_MK)."""
    mk[:] = 0.0
    mk[MK_SIZE], mk[MK_LEVEL], mk[MK_BG] = marker.size_mm, marker.level, marker.background
    mk[MK_BLUR], mk[MK_NOISE], mk[MK_MIN_AREA] = marker.blur_px, marker.sensor_noise_dn, \
        marker.min_area_px
    mk[MK_W], mk[MK_H], mk[MK_SEED] = width, height, seed
    taps = blur_taps(marker.blur_px) if marker.blur_px > 0.0 else [256]
    mk[MK_KSIZE] = len(taps)
    mk[MK_TAPS:MK_TAPS + len(taps)] = taps


N_FBUF = 4 * RIM_MAX  # float64 scratch of :func:`measure`: the unit circle and the rim


@njit(cache=True)
def scratch_size(width, height):
    """int64 scratch elements :func:`measure` needs for a width x height camera."""
    px = width * height
    return N_LUT + 4 * (SUPER * height + 2) + 2 * (width + 2) + 2 * px + 7 * (px // 2 + height + 1) \
        + 2 * height + 4 + MAX_TAPS


# -- small exact helpers ------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _rint(v):
    """v rounded half to even (cvRound, np.round), as an int."""
    r = math.floor(v)
    d = v - r
    if d > 0.5 or (d == 0.5 and r % 2 != 0):
        r += 1
    return int(r)


@njit(cache=True, inline="always")
def _tdiv(a, b):
    """a / b truncated toward zero (C integer division), b != 0. Through a double, which is
    exact here (|a| < 2^45, |b| < 2^16: a quotient's distance to the next integer, at least
    1 / |b|, is far above the division's rounding), and much cheaper than an integer division."""
    return int(float(a) / float(b))


@njit(cache=True, inline="always")
def _hash32(x):
    """A 32-bit integer hash (every product stays below 2^63)."""
    x = ((x >> 16) ^ x) & _M32
    x = (x * 0x45D9F3B) & _M32
    x = ((x >> 16) ^ x) & _M32
    x = (x * 0x45D9F3B) & _M32
    return ((x >> 16) ^ x) & _M32


@njit(cache=True)
def _clip_line(w, h, x1, y1, x2, y2):
    """OpenCV's clipLine of the segment to [0, w) x [0, h): (visible, x1, y1, x2, y2)."""
    right, bottom = w - 1, h - 1
    c1 = (x1 < 0) + (x1 > right) * 2 + (y1 < 0) * 4 + (y1 > bottom) * 8
    c2 = (x2 < 0) + (x2 > right) * 2 + (y2 < 0) * 4 + (y2 > bottom) * 8
    if (c1 & c2) == 0 and (c1 | c2) != 0:
        if c1 & 12:
            a = 0 if c1 < 8 else bottom
            x1 += int(float(a - y1) * (x2 - x1) / (y2 - y1))
            y1 = a
            c1 = (x1 < 0) + (x1 > right) * 2
        if c2 & 12:
            a = 0 if c2 < 8 else bottom
            x2 += int(float(a - y2) * (x2 - x1) / (y2 - y1))
            y2 = a
            c2 = (x2 < 0) + (x2 > right) * 2
        if (c1 & c2) == 0 and (c1 | c2) != 0:
            if c1:
                a = 0 if c1 == 1 else right
                y1 += int(float(a - x1) * (y2 - y1) / (x2 - x1))
                x1 = a
                c1 = 0
            if c2:
                a = 0 if c2 == 1 else right
                y2 += int(float(a - x2) * (y2 - y1) / (x2 - x1))
                x2 = a
                c2 = 0
    return (c1 | c2) == 0, x1, y1, x2, y2


@njit(cache=True)
def _line(cols, rows, x1, y1, x2, y2, llo, lhi):
    """The pixels of OpenCV's 8-connected Line (LineIterator, left to right) from (x1, y1) to
    (x2, y2) in a cols x rows drawing: each row's leftmost and rightmost into llo, lhi."""
    if x1 < 0 or x1 >= cols or x2 < 0 or x2 >= cols or y1 < 0 or y1 >= rows or y2 < 0 \
            or y2 >= rows:
        ok, x1, y1, x2, y2 = _clip_line(cols, rows, x1, y1, x2, y2)
        if not ok:
            return
    ddx, ddy = x2 - x1, y2 - y1
    if ddx < 0:  # left to right
        ddx, ddy = -ddx, -ddy
        x1, y1, x2, y2 = x2, y2, x1, y1
    sx, sy = 1, 1
    if ddy < 0:
        ddy, sy = -ddy, -1
    vert = ddy > ddx
    if vert:
        ddx, ddy = ddy, ddx
    err = ddx - (ddy + ddy)
    x, y = x1, y1
    for _ in range(ddx + 1):
        if x < llo[y]:
            llo[y] = x
        if x > lhi[y]:
            lhi[y] = x
        minor = err < 0
        err += -(ddy + ddy) + (ddx + ddx if minor else 0)
        if vert:
            y += sy
            if minor:
                x += sx
        else:
            x += sx
            if minor:
                y += sy


# -- the render --------------------------------------------------------------------------------
@njit(cache=True)
def _unit_circle(k, cs):
    """cos and sin of np.linspace(0, 2 pi, k, endpoint=False) into cs[0:k], cs[k:2k]."""
    step = 2.0 * math.pi / k
    for i in range(k):
        th = i * step + 0.0
        cs[i] = math.cos(th)
        cs[k + i] = math.sin(th)


@njit(cache=True)
def _rim(mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx, fy, wx, wy, wz,
         cs, k_now, rim):
    """imaging.rim_points into rim (x[0:k], y[k:2k], OpenCV px): (k, in front). cs holds the
    unit circle of k_now vertices and is recomputed when k changes."""
    x = wx * r00 + wy * r01 + wz * r02 + tx
    y = wx * r10 + wy * r11 + wz * r12 + ty
    z = wx * r20 + wy * r21 + wz * r22 + tz
    if not z > IN_FRONT_MM:
        return k_now, False
    dist = math.sqrt(x * x + y * y + z * z)
    nx, ny, nz = x / dist, y / dist, z / dist
    if abs(ny) < 0.9:  # a = n x e_y (or n x e_x near the vertical), b = n x a
        ax, ay, az = -nz, 0.0, nx
    else:
        ax, ay, az = 0.0, nz, -ny
    na = math.sqrt(ax ** 2 + ay ** 2 + az ** 2)
    ax, ay, az = ax / na, ay / na, az / na
    bx, by, bz = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax
    d = mk[MK_SIZE]
    r = 0.5 * d
    k = int(min(max(RIM_MIN, 4 * math.ceil(fx * d / z)), RIM_MAX))
    if k != k_now:
        _unit_circle(k, cs)
    cx, cy = (mk[MK_W] - 1) / 2.0, (mk[MK_H] - 1) / 2.0
    for i in range(k):
        c, s = cs[i], cs[k + i]
        qx = x + r * (c * ax + s * bx)
        qy = y + r * (c * ay + s * by)
        qz = z + r * (c * az + s * bz)
        if not qz > IN_FRONT_MM:
            return k, False
        rim[i] = fx * qx / qz + cx
        rim[k + i] = fy * qy / qz + cy
    return k, True


@njit(cache=True)
def _levels(k, level, bg, lut):
    """The grey level of a pixel with c of its k x k sub-pixels covered, lut[c]: cv2.resize
    INTER_AREA (the sum times 1/k^2 in float32, rounded), then imaging.Renderer._fill's float32
    bg + (level - bg) * cover / 255, rounded."""
    scale = np.float32(1.0) / np.float32(k * k)
    for c in range(k * k + 1):
        u = min(max(_rint(float(np.float32(255 * c) * scale)), 0), 255)
        cover = np.float32(u) / np.float32(255.0)
        v = np.float32(bg) + np.float32(level - bg) * cover
        lut[c] = _rint(float(v))


@njit(cache=True)
def _fill(rim, n, lo_x, lo_y, sx, sy, k, img, ox, oy, iw, flo, fhi, llo, lhi, part, run, lut,
          rlo, rhi):
    """The disc of rim (n vertices) drawn with its coverage into the window image img (row
    length iw, the fill window's pixel (0, 0) at (ox, oy) of it): cv2.fillPoly's pixels at k x k
    sub-pixels of the sx x sy window from image pixel (lo_x, lo_y), then lut per pixel. rlo,
    rhi: each window row's first and last pixel that is not background (set on the disc's)."""
    cols, rows = sx * k, sy * k
    for y in range(rows):
        flo[y], fhi[y], llo[y], lhi[y] = 1 << 62, -(1 << 62), 1 << 62, -(1 << 62)
    # CollectPolyEdges: vertices in 1/256 sub-px, scan lines rounded, x in 16.16 fixed point;
    # each edge's 8-connected line between its rounded ends is drawn too
    ymin, ymax = 1 << 62, -(1 << 62)
    xmin, xmax = 1 << 62, -(1 << 62)
    nedges = 0
    vx0 = _rint((((rim[n - 1] - lo_x) + 0.5) * k - 0.5) * 256.0)
    vy0 = _rint((((rim[2 * n - 1] - lo_y) + 0.5) * k - 0.5) * 256.0)
    for i in range(n):
        vx1 = _rint((((rim[i] - lo_x) + 0.5) * k - 0.5) * 256.0)
        vy1 = _rint((((rim[n + i] - lo_y) + 0.5) * k - 0.5) * 256.0)
        p0x, p0y = vx0 << (_XY_SHIFT - SHIFT), (vy0 + 128) >> SHIFT
        p1x, p1y = vx1 << (_XY_SHIFT - SHIFT), (vy1 + 128) >> SHIFT
        vx0, vy0 = vx1, vy1
        t0x, t1x = (p0x + (_XY_ONE >> 1)) >> _XY_SHIFT, (p1x + (_XY_ONE >> 1)) >> _XY_SHIFT
        _line(cols, rows, t0x, p0y, t1x, p1y, llo, lhi)
        c0x, c0y, c1x, c1y = p0x, p0y, p1x, p1y
        if t0x < 0 or t0x >= cols or t1x < 0 or t1x >= cols or p0y < 0 or p0y >= rows \
                or p1y < 0 or p1y >= rows:
            _, a0x, a0y, a1x, a1y = _clip_line(cols, rows, t0x, p0y, t1x, p1y)
            if a0y != a1y:
                c0x, c0y, c1x, c1y = a0x << _XY_SHIFT, a0y, a1x << _XY_SHIFT, a1y
        if p0y == p1y:
            continue
        dx = _tdiv(c1x - c0x, c1y - c0y)
        if p0y < p1y:
            y0, y1, x = p0y, p1y, c0x + (p0y - c0y) * dx
        else:
            y0, y1, x = p1y, p0y, c1x + (p1y - c1y) * dx
        x_end = x + (y1 - y0) * dx
        ymin, ymax = min(ymin, y0), max(ymax, y1)
        xmin, xmax = min(xmin, x, x_end), max(xmax, x, x_end)
        nedges += 1
        # FillEdgeCollection: the edge is active on the scan lines y0 <= y < y1; a convex rim
        # has two active edges on each, and the pixels from the left one's x rounded up to the
        # right one's rounded down are filled
        for y in range(max(y0, 0), min(y1, rows)):
            xy = x + (y - y0) * dx
            left, right = (xy + _XY_ONE - 1) >> _XY_SHIFT, xy >> _XY_SHIFT
            if left < flo[y]:
                flo[y] = left
            if right > fhi[y]:
                fhi[y] = right
    fills = nedges >= 2 and ymax >= 0 and ymin < rows and xmax >= 0 and xmin < (cols << _XY_SHIFT)
    # the coverage: per pixel row, the covered sub-pixels of its k sub-rows, counted per column
    # (the pixels every sub-row covers whole have all k * k; only the rim's are counted)
    sa, sb = SPAN_A, SPAN_B  # the sub-rows' spans, kept in lut
    shift = 3 if k == 8 else (2 if k == 4 else (1 if k == 2 else (0 if k == 1 else -1)))
    for py in range(sy):
        first, last = sx, -1
        inner_a, inner_b = 0, cols - 1  # the sub-pixels every sub-row covers
        for j in range(k):
            y = py * k + j
            a, b = llo[y], lhi[y]
            if fills and flo[y] < cols and fhi[y] >= 0 and flo[y] <= fhi[y]:
                a, b = min(a, max(flo[y], 0)), max(b, min(fhi[y], cols - 1))
            lut[sa + j], lut[sb + j] = a, b
            if a > b:
                inner_a, inner_b = 1, 0
                continue
            if shift >= 0:  # a // k without an integer division (floor, as >>)
                first, last = min(first, a >> shift), max(last, b >> shift)
            else:
                first, last = min(first, a // k), max(last, b // k)
            inner_a, inner_b = max(inner_a, a), min(inner_b, b)
        if first > last:
            continue
        full_a, full_b = last + 1, last  # the whole pixels inside [inner_a, inner_b]
        if inner_a <= inner_b:
            full_a, full_b = -(-inner_a // k), (inner_b + 1) // k - 1
        row = (oy + py) * iw + ox
        for c in range(first, last + 1):
            if full_a <= c <= full_b:
                img[row + c] = lut[k * k]
                continue
            p0, p1 = c * k, c * k + k - 1
            n_c = 0
            for j in range(k):
                a, b = max(lut[sa + j], p0), min(lut[sb + j], p1)
                if b >= a:
                    n_c += b - a + 1
            img[row + c] = lut[n_c]
        rlo[oy + py], rhi[oy + py] = ox + first, ox + last


@njit(cache=True)
def _blur(taps, n, bg, img, iw, bx0, by0, bw, bh, r0, r1, c0, c1, tmp):
    """cv2.GaussianBlur (n taps, 1/256) of the bw x bh block of img from (bx0, by0) in place,
    8-bit fixed point: the row pass exact in 1/256, the column pass in 1/65536 rounded, border
    replicated. Only rows r0..r1 and columns c0..c1 of the block (its coordinates) differ from
    the background bg, so only the pixels within reach of them are computed: the others stay bg,
    which is what the blur gives there (the taps sum to 256)."""
    h = n // 2
    xa, xb = max(c0 - h, 0), min(c1 + h, bw - 1)
    for y in range(max(r0 - 2 * h, 0), min(r1 + 2 * h, bh - 1) + 1):
        out = y * bw
        if y < r0 or y > r1:
            for x in range(xa, xb + 1):
                tmp[out + x] = 256 * bg
            continue
        row = (by0 + y) * iw + bx0
        for x in range(xa, xb + 1):
            acc = 0
            if x >= h and x + h < bw:
                for i in range(n):
                    acc += taps[i] * img[row + x + i - h]
            else:
                for i in range(n):
                    acc += taps[i] * img[row + min(max(x + i - h, 0), bw - 1)]
            tmp[out + x] = acc
    for y in range(max(r0 - h, 0), min(r1 + h, bh - 1) + 1):
        row = (by0 + y) * iw + bx0
        for x in range(xa, xb + 1):
            acc = 0
            if y >= h and y + h < bh:
                for i in range(n):
                    acc += taps[i] * tmp[(y + i - h) * bw + x]
            else:
                for i in range(n):
                    acc += taps[i] * tmp[min(max(y + i - h, 0), bh - 1) * bw + x]
            img[row + x] = min((acc + 32768) >> 16, 255)


@njit(cache=True)
def _noise(mk, img, n, frame):
    """Sensor noise on the n pixels of img: round(sigma z) DN added, saturated at 0 and 255;
    z standard normal by Box-Muller from a hash of (seed, frame, pixel pair)."""
    sigma = mk[MK_NOISE]
    key = _hash32((_hash32(int(mk[MK_SEED]) & _M32) ^ (int(frame) & _M32)) ^ 0x2545F491)
    for i in range(0, n, 2):
        h1 = _hash32(key ^ (i & _M32))
        h2 = _hash32(h1 ^ 0x68E31DA4)
        u1 = (h1 + 0.5) * (1.0 / 4294967296.0)
        u2 = (h2 + 0.5) * (1.0 / 4294967296.0)
        rad = math.sqrt(-2.0 * math.log(u1))
        for j in range(2):
            if i + j < n:
                z = rad * (math.cos(2.0 * math.pi * u2) if j == 0 else math.sin(2.0 * math.pi * u2))
                dn = min(max(_rint(sigma * z), -32768), 32767)
                img[i + j] = min(max(img[i + j] + dn, 0), 255)


@njit(cache=True)
def _find(uf, i):
    while uf[i] != i:
        uf[i] = uf[uf[i]]
        i = uf[i]
    return i


@njit(cache=True)
def _detect(mk, img, iw, ih, wx0, wy0, buf_runs, rlo, rhi):
    """imaging.detect on the window image img (iw x ih from image pixel (wx0, wy0); the frame is
    background outside it, and so is each row outside rlo..rhi): (why, x px, y px, area px) in
    the camera model's coordinates."""
    width, height = int(mk[MK_W]), int(mk[MK_H])
    level, bg = int(mk[MK_LEVEL]), int(mk[MK_BG])
    bright = level > bg
    thr = math.floor(0.5 * (level + bg))  # cv2.threshold on 8 bits compares with floor(thresh)
    cap = iw * ih // 2 + ih + 1
    rr, ra, rb, uf = buf_runs[:cap], buf_runs[cap:2 * cap], buf_runs[2 * cap:3 * cap], \
        buf_runs[3 * cap:4 * cap]
    # the thresholded pixels as runs per row, joined 8-connected (union-find over runs)
    nr = 0
    prev0, prev1 = 0, 0  # runs of the row above: [prev0, prev1)
    for y in range(ih):
        row = y * iw
        start = nr
        x = rlo[y]
        end = rhi[y] + 1
        while x < end:
            v = img[row + x]
            if (v > thr) if bright else (v <= thr):
                a = x
                while x + 1 < end and ((img[row + x + 1] > thr) if bright
                                       else (img[row + x + 1] <= thr)):
                    x += 1
                rr[nr], ra[nr], rb[nr], uf[nr] = y, a, x, nr
                j = prev0
                while j < prev1 and rb[j] < a - 1:
                    j += 1
                while j < prev1 and ra[j] <= x + 1:
                    ri, rj = _find(uf, nr), _find(uf, j)
                    if ri != rj:
                        uf[max(ri, rj)] = min(ri, rj)
                    j += 1
                nr += 1
            x += 1
        prev0, prev1 = start, nr
    if nr == 0:
        return NOT_FOUND, math.nan, math.nan, 0.0
    # the bounding box of each blob (kept at its root, its first run), the largest by box area
    rx0, rx1, ry1 = buf_runs[4 * cap:5 * cap], buf_runs[5 * cap:6 * cap], buf_runs[6 * cap:7 * cap]
    for i in range(nr):
        root = _find(uf, i)
        if root == i:
            rx0[i], rx1[i], ry1[i] = ra[i], rb[i], rr[i]
        else:
            rx0[root], rx1[root] = min(rx0[root], ra[i]), max(rx1[root], rb[i])
            ry1[root] = max(ry1[root], rr[i])
    best_area = -1
    bx0 = by0 = bx1 = by1 = 0
    for i in range(nr):
        if uf[i] != i:
            continue
        a = (rx1[i] - rx0[i] + 1) * (ry1[i] - rr[i] + 1)
        if a > best_area:
            best_area = a
            bx0, by0, bx1, by1 = rx0[i], rr[i], rx1[i], ry1[i]
    area = 0
    for i in range(nr):  # the thresholded pixels in the box (cv2.countNonZero)
        if by0 <= rr[i] <= by1:
            a, b = max(ra[i], bx0), min(rb[i], bx1)
            if b >= a:
                area += b - a + 1
    gx0, gy0 = bx0 + wx0, by0 + wy0  # the box in the image
    bw, bh = bx1 - bx0 + 1, by1 - by0 + 1
    if gx0 == 0 or gy0 == 0 or gx0 + bw == width or gy0 + bh == height:
        return OUTSIDE, math.nan, math.nan, float(area)
    if area < mk[MK_MIN_AREA]:
        return TOO_SMALL, math.nan, math.nan, float(area)
    pad = 2 + int(math.ceil(3.0 * mk[MK_BLUR]))
    xa, ya = max(gx0 - pad, 0), max(gy0 - pad, 0)
    xb, yb = min(gx0 + bw + pad, width), min(gy0 + bh + pad, height)
    m00 = m10 = m01 = 0.0  # integer sums, exact in double whatever their order
    for y in range(max(ya, wy0), min(yb, wy0 + ih)):  # background pixels add nothing
        row = (y - wy0) * iw - wx0
        sy = 0.0
        sxy = 0.0
        for x in range(max(xa, wx0 + rlo[y - wy0]), min(xb, wx0 + rhi[y - wy0] + 1)):
            v = float(img[row + x] - bg) if bright else float(bg - img[row + x])
            sy += v
            sxy += v * (x - xa)
        m00 += sy
        m10 += sxy
        m01 += sy * (y - ya)
    if not m00 > 0.0:
        return NOT_FOUND, math.nan, math.nan, float(area)
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    return FOUND, xa + m10 / m00 - cx, ya + m01 / m00 - cy, float(area)


@njit(cache=True)
def render(mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx, fy, wx, wy, wz,
           frame, fbuf, buf, k_now):
    """Draw the frame of the hand at W mm in a window round the marker (into buf).

    Returns (state, k, x0, y0, iw, ih): state BEHIND when the marker is not in front of the
    camera, NOT_FOUND when the frame is background only, else FOUND with the window's iw x ih
    grey levels in buf's image (_bufs) from image pixel (x0, y0). k is the rim's vertex count
    (its unit circle is kept in fbuf: k_now is the count it holds, 0 for none)."""
    width, height = int(mk[MK_W]), int(mk[MK_H])
    cs, rim = fbuf[:2 * RIM_MAX], fbuf[2 * RIM_MAX:4 * RIM_MAX]
    lut, flo, fhi, llo, lhi, part, run, img, tmp, _, rlo, rhi, taps = _bufs(buf, width, height)
    k, front = _rim(mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx, fy, wx, wy,
                    wz, cs, k_now, rim)
    if not front:
        return BEHIND, k, 0, 0, 0, 0
    xmin, xmax, ymin, ymax = rim[0], rim[0], rim[k], rim[k]
    far = 0.0
    for i in range(k):
        x, y = rim[i], rim[k + i]
        xmin, xmax, ymin, ymax = min(xmin, x), max(xmax, x), min(ymin, y), max(ymax, y)
        far = max(far, abs(x), abs(y))
    if not far < FAR_PX:
        return NOT_FOUND, k, 0, 0, 0, 0
    blur, noise = mk[MK_BLUR], mk[MK_NOISE]
    # the window: the fill's (imaging.Renderer._fill), the blur's, and room for the detector's
    # moments window round the blob when noise can put pixels there
    pad = int(math.ceil(4.0 * blur)) + 2 if blur > 0.0 else 1
    if noise > 0.0:
        pad += 3 + int(math.ceil(3.0 * blur))
    fx0, fy0 = int(math.floor(xmin)), int(math.floor(ymin))
    fx1, fy1 = int(math.ceil(xmax)), int(math.ceil(ymax))
    x0, y0 = max(fx0 - pad, 0), max(fy0 - pad, 0)
    x1, y1 = min(fx1 + pad + 1, width), min(fy1 + pad + 1, height)
    if pad == 1:
        x1, y1 = min(fx1 + 2, width), min(fy1 + 2, height)
    if not (x1 > x0 and y1 > y0):
        return NOT_FOUND, k, 0, 0, 0, 0
    iw, ih = x1 - x0, y1 - y0
    bg = int(mk[MK_BG])
    for i in range(iw * ih):
        img[i] = bg
    for y in range(ih):  # no pixel of any row differs from the background yet
        rlo[y], rhi[y] = iw, -1
    lo_x, lo_y = max(fx0 - 1, 0), max(fy0 - 1, 0)
    hi_x, hi_y = min(fx1 + 2, width), min(fy1 + 2, height)
    if hi_x > lo_x and hi_y > lo_y:
        sx, sy = hi_x - lo_x, hi_y - lo_y
        most = MAX_SUPER_PX // max(sx * sy, 1)  # ks = max(1, min(SUPER, isqrt(most)))
        ks = SUPER
        while ks > 1 and ks * ks > most:
            ks -= 1
        if k_now == 0 or lut[LUT_TAG] != ks:  # the levels of this sub-pixel count
            _levels(ks, int(mk[MK_LEVEL]), bg, lut)
            lut[LUT_TAG] = ks
        _fill(rim, k, lo_x, lo_y, sx, sy, ks, img, lo_x - x0, lo_y - y0, iw, flo, fhi, llo, lhi,
              part, run, lut, rlo, rhi)
        n = int(mk[MK_KSIZE])
        if blur > 0.0 and n > 1:
            bpad = int(math.ceil(4.0 * blur)) + 2
            bx0, by0 = max(fx0 - bpad, 0), max(fy0 - bpad, 0)
            bx1, by1 = min(fx1 + bpad + 1, width), min(fy1 + bpad + 1, height)
            r0, r1, c0, c1 = ih, -1, iw, -1  # what the disc drew, in window coordinates
            for y in range(ih):
                if rlo[y] <= rhi[y]:
                    r0, r1, c0, c1 = min(r0, y), max(r1, y), min(c0, rlo[y]), max(c1, rhi[y])
            if bx1 > bx0 and by1 > by0 and r0 <= r1:
                for i in range(n):
                    taps[i] = int(mk[MK_TAPS + i])
                ox, oy = bx0 - x0, by0 - y0
                _blur(taps, n, bg, img, iw, ox, oy, bx1 - bx0, by1 - by0, r0 - oy, r1 - oy,
                      c0 - ox, c1 - ox, tmp)
                h = n // 2  # what the blur reached
                for y in range(max(r0 - h, oy), min(r1 + h, oy + by1 - by0 - 1) + 1):
                    rlo[y], rhi[y] = max(c0 - h, ox), min(c1 + h, ox + bx1 - bx0 - 1)
    if noise > 0.0:
        _noise(mk, img, iw * ih, frame)
        for y in range(ih):
            rlo[y], rhi[y] = 0, iw - 1
    return FOUND, k, x0, y0, iw, ih


@njit(cache=True, inline="always")
def _bufs(buf, width, height):
    """The int64 scratch arrays carved out of buf (scratch_size(width, height) elements)."""
    px = width * height
    lut = buf[0:N_LUT]
    o = N_LUT
    nrow = SUPER * height + 2
    flo, fhi, llo, lhi = buf[o:o + nrow], buf[o + nrow:o + 2 * nrow], \
        buf[o + 2 * nrow:o + 3 * nrow], buf[o + 3 * nrow:o + 4 * nrow]
    o += 4 * nrow
    part, run = buf[o:o + width + 2], buf[o + width + 2:o + 2 * width + 4]
    o += 2 * (width + 2)
    img, tmp = buf[o:o + px], buf[o + px:o + 2 * px]
    o += 2 * px
    runs = buf[o:o + 7 * (px // 2 + height + 1)]
    o += 7 * (px // 2 + height + 1)
    rlo, rhi = buf[o:o + height + 2], buf[o + height + 2:o + 2 * height + 4]
    o += 2 * height + 4
    taps = buf[o:o + MAX_TAPS]
    return lut, flo, fhi, llo, lhi, part, run, img, tmp, runs, rlo, rhi, taps


@njit(cache=True)
def measure(mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, fx, fy, wx, wy, wz,
            frame, fbuf, buf, k_now):
    """Render and detect the frame of the hand at W mm (world): (why, x px, y px, area px, k).

    why is FOUND with the marker's centroid in the camera model's image coordinates (origin at
    the image centre), else why nothing was found (BEHIND .. NOT_FOUND). The camera is R (row
    major), t mm and fx, fy px; frame numbers the sensor noise's draw. fbuf (N_FBUF float64)
    and buf (scratch_size int64) are scratch; k and k_now as :func:`render`."""
    state, k, x0, y0, iw, ih = render(mk, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty,
                                      tz, fx, fy, wx, wy, wz, frame, fbuf, buf, k_now)
    if state != FOUND:
        return state, math.nan, math.nan, 0.0, k
    _, _, _, _, _, _, _, img, _, runs, rlo, rhi, _ = _bufs(buf, int(mk[MK_W]), int(mk[MK_H]))
    why, x, y, area = _detect(mk, img, iw, ih, x0, y0, runs, rlo, rhi)
    return why, x, y, area, k


def draw(mk: np.ndarray, R: np.ndarray, t: np.ndarray, fx: float, fy: float, w_mm,
         frame: int = 0) -> tuple[np.ndarray, tuple]:
    """The whole 8-bit frame (height, width) the kernel sees of the hand at w_mm, and its
    detection (why, x px, y px, area px): for the dashboard and the tests. Noise is drawn in
    the marker's window only, as in the kernel."""
    width, height = int(mk[MK_W]), int(mk[MK_H])
    fbuf, buf = np.zeros(N_FBUF), np.zeros(scratch_size(width, height), dtype=np.int64)
    r = [float(v) for v in np.asarray(R, dtype=float).ravel()]
    tt = [float(v) for v in t]
    w = [float(v) for v in w_mm]
    state, _, x0, y0, iw, ih = render(mk, *r, *tt, fx, fy, *w, frame, fbuf, buf, 0)
    out = np.full((height, width), int(mk[MK_BG]), dtype=np.uint8)
    if state == FOUND:
        img = _bufs.py_func(buf, width, height)[7]  # (compiled, it returns no views to Python)
        out[y0:y0 + ih, x0:x0 + iw] = img[:iw * ih].reshape(ih, iw)
    det = measure(mk, *r, *tt, fx, fy, *w, frame, fbuf, buf, 0)[:4]
    return out, det
