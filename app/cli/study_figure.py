"""robustness.png: the robustness study's map, one panel per preset (and per distance).

Each panel is the yaw x pitch grid of one preset at one camera distance, coloured by the pose's
steady RMS (mean over seeds of the worse axis), on one colour scale shared by every panel (log
when the values span more than a decade) so the controllers compare at a glance. Cells where a
run diverged are marked with a red x, cells that never caught the target with a black o, cells
not run (a stopped study) get a grey ?, cells out of view (the camera does not see the hand or
the target at the start: no test of the controller, handeye_core.poses.view_problem) a magenta
diamond on grey; the nominal pose is outlined in white.

matplotlib is an optional extra (``pip install -e ".[report]"``): it is imported only here.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from handeye_core.presets import atomic_writer
from handeye_core.study import PresetMap


def have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _edges(values: tuple[float, ...]) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 5.0, v[0] + 5.0])
    mid = (v[:-1] + v[1:]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def render(maps: list[PresetMap], path: str | Path, title: str = "") -> Path:
    """Draw the maps into a PNG at ``path`` (written atomically); returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, Normalize

    n_rows = len(maps)
    n_cols = max(len(m.distances) for m in maps)
    finite = np.concatenate([m.rms[np.isfinite(m.rms)] for m in maps]) if maps else np.array([])
    if finite.size and finite.min() > 0 and finite.max() / finite.min() > 10:
        norm = LogNorm(finite.min(), finite.max())
    elif finite.size:
        norm = Normalize(finite.min(), max(finite.max(), finite.min() + 1e-9))
    else:
        norm = Normalize(0, 1)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(3.6 * n_cols + 1.2, 3.2 * n_rows),
                             squeeze=False, constrained_layout=True)
    mesh = None
    for r, m in enumerate(maps):
        for c in range(n_cols):
            ax = axes[r][c]
            if c >= len(m.distances):
                ax.axis("off")
                continue
            rms = np.ma.masked_invalid(m.rms[c])
            cmap = matplotlib.colormaps["viridis"].with_extremes(bad="#d9d9d9")
            mesh = ax.pcolormesh(_edges(m.yaw), _edges(m.pitch), rms, cmap=cmap, norm=norm,
                                 shading="flat")
            small = len(m.yaw) <= 9 and len(m.pitch) <= 9
            for i, p in enumerate(m.pitch):
                for j, y in enumerate(m.yaw):
                    state = m.state[c, i, j]
                    if state == "diverged":
                        ax.plot(y, p, "x", color="red", ms=9, mew=2)
                    elif state == "never caught":
                        ax.plot(y, p, "o", mfc="none", mec="black", ms=8, mew=1.5)
                    elif state == "no value":
                        ax.plot(y, p, "s", mfc="none", mec="grey", ms=7)
                    elif state == "out of view":
                        ax.plot(y, p, "D", mfc="none", mec="magenta", ms=8, mew=1.5)
                    elif state == "missing":
                        ax.text(y, p, "?", ha="center", va="center", fontsize=9, color="grey")
                    elif small and np.isfinite(m.rms[c, i, j]):
                        v = float(m.rms[c, i, j])
                        light = norm(v) < 0.6
                        ax.text(y, p, f"{v:.2g}", ha="center", va="center", fontsize=7,
                                color="white" if light else "black")
            if 0.0 in m.yaw and 0.0 in m.pitch and m.distances[c] in (m.nominal_mm, None):
                dy = (_edges(m.yaw)[1] - _edges(m.yaw)[0]) / 2
                dp = (_edges(m.pitch)[1] - _edges(m.pitch)[0]) / 2
                ax.add_patch(plt.Rectangle((-dy, -dp), 2 * dy, 2 * dp, fill=False, ec="white",
                                           lw=1.5))
            here = m.state[c]  # this distance's poses
            oov = int((here == "out of view").sum())
            caught = int(np.isin(here, ("ok", "no value")).sum())
            ax.set_title(f"{m.name} ({m.controller}), {m.distances[c]:g} mm\n"
                         f"caught {caught}/{here.size - oov}"
                         f"{f', {oov} out of view' if oov else ''}", fontsize=9)
            ax.set_xlabel("yaw offset, deg")
            ax.set_ylabel("pitch offset, deg")
            ax.set_xticks(m.yaw if len(m.yaw) <= 9 else m.yaw[::2])
            ax.set_yticks(m.pitch if len(m.pitch) <= 9 else m.pitch[::2])
            ax.tick_params(labelsize=8)
    if mesh is not None:
        cb = fig.colorbar(mesh, ax=axes, shrink=0.8)
        cb.set_label("steady RMS, px (worse axis, mean over seeds)")
    legend = "Camera-pose robustness (steady RMS px)\nx diverged, o never caught, ? not run, " \
             "white box: nominal pose"
    if any((m.state == "out of view").any() for m in maps):
        legend += "\nmagenta diamond: out of view (hand or target outside the image at start)"
    fig.suptitle(title or legend, fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")  # the colour bar label too
    plt.close(fig)
    with atomic_writer(path, binary=True) as handle:
        handle.write(buf.getvalue())
    return Path(path)
