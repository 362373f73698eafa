"""The paper's figures drawn with matplotlib (the optional ``report`` extra), one set per group.

- Fig. 2: image-plane trajectories of hand and target, the image border, start and catch-up;
- Figs. 3 and 4: error e = p - p* and control u per axis against time;
- Fig. 5: the sampled image positions of the hand, numbered by frame (step tasks only).

Sized for a paper column: 3.5 in wide, 8 pt text; saved as PNG (300 dpi) and SVG (text kept as
text). Long traces are decimated for drawing only (a min/max envelope per bucket, so noise and peaks
stay visible); the metrics are computed elsewhere from the whole trace.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError as exc:  # pragma: no cover - depends on the install
    raise ImportError('the report needs matplotlib: pip install -e ".[report]"') from exc

from handeye_core.metrics import Metrics
from handeye_core.params import Preset
from handeye_core.trace import Trace

#: Okabe-Ito: distinguishable in colour-blind vision and in greyscale print.
COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000")
WIDTH_IN = 3.5
MAX_POINTS = 1500  # drawn points per curve (envelope buckets); SVGs stay about 100 kB
STYLE = {
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.linewidth": 0.9,
    "axes.linewidth": 0.6, "grid.linewidth": 0.4, "grid.alpha": 0.35,
    "svg.fonttype": "none", "savefig.dpi": 300, "figure.dpi": 100,
    "font.family": "DejaVu Sans", "legend.frameon": False, "svg.hashsalt": "handeye",
}


@dataclass(frozen=True)
class Curve:
    """One run to draw: its label, preset, whole trace and metrics."""

    label: str
    preset: Preset
    trace: Trace
    metrics: Metrics


@dataclass
class Published:
    """Points the paper publishes, drawn as hollow squares on Fig. 5."""

    hand: dict[int, tuple[float, float]] = field(default_factory=dict)  # sample -> (x, y) px


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray,
                                                                                  np.ndarray]:
    """Decimate a time series for drawing: per bucket its min and max, in time order."""
    n = len(t)
    if n <= max_points:
        return t, y
    buckets = max_points // 2
    edges = np.linspace(0, n, buckets + 1).astype(int)
    idx: list[int] = []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = y[a:b]
        lo, hi = a + int(np.argmin(seg)), a + int(np.argmax(seg))
        idx.extend(sorted({lo, hi}))
    idx[0], idx[-1] = 0, n - 1
    sel = np.asarray(idx)
    return t[sel], y[sel]


def thin(points: np.ndarray, max_points: int = MAX_POINTS) -> np.ndarray:
    """Every k-th point of a 2-D path (first and last kept), for drawing."""
    n = len(points)
    if n <= max_points:
        return points
    idx = np.unique(np.r_[np.linspace(0, n - 1, max_points).round().astype(int), n - 1])
    return points[idx]


def _save(fig, out: Path, stem: str) -> list[Path]:
    paths = [out / f"{stem}.png", out / f"{stem}.svg"]
    fig.savefig(paths[0], bbox_inches="tight", pad_inches=0.03)
    fig.savefig(paths[1], bbox_inches="tight", pad_inches=0.03, metadata={"Date": None})
    plt.close(fig)
    return paths


def _catch_index(c: Curve) -> int | None:
    if c.metrics.catch_up_s is None:
        return None
    return int(np.searchsorted(c.trace["t"], c.metrics.catch_up_s - 1e-12))


def fig_image_plane(curves: Sequence[Curve], out: Path, stem: str) -> list[Path]:
    """Fig. 2: hand (solid) and target (dashed) in the image, with the border; y points down."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(WIDTH_IN, WIDTH_IN * 0.88))
        w, h = curves[0].preset.camera.image_size_px
        ax.add_patch(plt.Rectangle((-w / 2, -h / 2), w, h, fill=False, lw=0.8, ec="0.35"))
        drawn_targets: list[np.ndarray] = []
        for i, c in enumerate(curves):
            col = COLOURS[i % len(COLOURS)]
            tr = c.trace
            target = np.column_stack([tr["p_ref_x"], tr["p_ref_y"]])
            if not any(t.shape == target.shape and np.array_equal(t, target) for t in drawn_targets):
                pts = thin(target)
                # On top of the hands: on the circle they cover it once caught up.
                ax.plot(pts[:, 0], pts[:, 1], ls=(0, (3, 2)), lw=0.7, zorder=3 + len(curves),
                        color="0.15" if i == 0 else col,
                        label="target p*" if not drawn_targets else f"target p* ({c.label})")
                drawn_targets.append(target)
            hand = thin(np.column_stack([tr["p_x"], tr["p_y"]]))
            ax.plot(hand[:, 0], hand[:, 1], color=col, label=f"hand p: {c.label}",
                    zorder=2 + len(curves) - i)
            ax.plot(tr["p_x"][0], tr["p_y"][0], "o", ms=4, mfc="white", mec=col, mew=1.0)
            k = _catch_index(c)
            if k is not None and k < len(tr):
                ax.plot(tr["p_x"][k], tr["p_y"][k], "*", ms=7, color=col, mec="black", mew=0.3)
        ax.plot([], [], "o", ms=4, mfc="white", mec="0.2", label="start")
        ax.plot([], [], "*", ms=7, color="0.5", mec="black", mew=0.3,
                label=f"catch-up (|e| < {curves[0].preset.metrics.catch_px:g} px)")
        ax.set_xlim(-w / 2 - 10, w / 2 + 10)
        ax.set_ylim(h / 2 + 10, -h / 2 - 10)  # image rows grow downwards
        ax.set_aspect("equal")
        ax.set_xlabel("image x (px)")
        ax.set_ylabel("image y (px)")
        ax.grid(True)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, handlelength=1.8,
                  columnspacing=1.0)
        return _save(fig, out, stem)


def _per_axis(curves: Sequence[Curve], out: Path, stem: str, columns: tuple[str, str],
              ylabel: str, what) -> list[Path]:
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 1, figsize=(WIDTH_IN, 3.2), sharex=True)
        for axis, ax, col_name in zip("xy", axes, columns):
            for i, c in enumerate(curves):
                t, y = envelope(c.trace["t"], what(c.trace, axis))
                # The first preset on top: a noisy comparison run must not bury it.
                ax.plot(t, y, color=COLOURS[i % len(COLOURS)], label=c.label,
                        zorder=2 + len(curves) - i, alpha=1.0 if i == 0 else 0.75)
            ax.axhline(0.0, color="0.3", lw=0.5)
            ax.set_ylabel(ylabel.format(axis=axis))
            ax.grid(True)
        axes[-1].set_xlabel("time t (s)")
        axes[0].legend(loc="upper right", ncol=min(len(curves), 3))
        fig.align_ylabels(axes)
        return _save(fig, out, stem)


def fig_error(curves: Sequence[Curve], out: Path, stem: str) -> list[Path]:
    """Fig. 3: image error e = p - p* per axis against time."""
    return _per_axis(curves, out, stem, ("x", "y"), "$e_{axis}$ = $p_{axis} - p^*_{axis}$ (px)",
                     lambda tr, a: tr[f"p_{a}"] - tr[f"p_ref_{a}"])


def fig_control(curves: Sequence[Curve], out: Path, stem: str) -> list[Path]:
    """Fig. 4: the control u per axis (hand velocity command) against time."""
    return _per_axis(curves, out, stem, ("x", "y"), "$u_{axis}$ (mm/s)",
                     lambda tr, a: tr[f"u_{a}"])


def fig_samples(curves: Sequence[Curve], out: Path, stem: str,
                published: Published | None = None) -> list[Path]:
    """Fig. 5: the hand's image position at every camera frame, numbered; the targets as crosses."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(WIDTH_IN, WIDTH_IN * 0.85))
        every = 1
        for i, c in enumerate(curves):
            col = COLOURS[i % len(COLOURS)]
            tr = c.trace
            n = len(tr)
            every = max(1, int(np.ceil(n / 40)))  # at most about 40 numbers per run
            ax.plot(tr["p_x"], tr["p_y"], "-", lw=0.5, color=col, alpha=0.5)
            ax.plot(tr["p_x"], tr["p_y"], "o", ms=2.6, color=col, label=f"hand p: {c.label}")
            last = None
            for k in range(0, n, every):
                here = np.array([tr["p_x"][k], tr["p_y"][k]])
                if last is not None and np.hypot(*(here - last)) < 9.0 and k != n - 1:
                    continue  # numbers of crowded samples would overprint
                ax.annotate(str(k), tuple(here), xytext=(3, -3), textcoords="offset points",
                            fontsize=6, color=col)
                last = here
            targets = np.unique(np.column_stack([tr["p_ref_x"], tr["p_ref_y"]]), axis=0)
            ax.plot(targets[:, 0], targets[:, 1], "x", ms=6, mew=1.2, color=col,
                    label=f"target p*: {c.label}" if len(curves) > 1 else "target p*")
        if published is not None and published.hand:
            pts = np.array(list(published.hand.values()))
            ax.plot(pts[:, 0], pts[:, 1], "s", ms=6, mfc="none", mec="black", mew=0.8,
                    label="paper (Fig. 5)")
            for k, (x, y) in published.hand.items():
                ax.annotate(str(k), (x, y), xytext=(-9, 4), textcoords="offset points",
                            fontsize=6, color="black")
        ax.set_aspect("equal", adjustable="datalim")
        ax.invert_yaxis()
        ax.set_xlabel("image x (px)")
        ax.set_ylabel("image y (px)")
        ax.grid(True)
        title = "frame numbers" if every == 1 else f"every {every}th frame numbered"
        ax.set_title(f"Sampled hand positions ({title})")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
        return _save(fig, out, stem)
