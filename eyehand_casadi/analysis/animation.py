"""A movie of a solution, like the paper's supplementary movie.

Each frame shows the hands (left blue, right red) with their paths so far, the gaze and its path
(dashed), the fovea as a circle around the gaze, the obstacles (black squares) and the target,
a 2-sigma ellipse of each uncertain element's belief (axis-aligned, half-axes 2 sqrt(var_x) and
2 sqrt(var_y) from the diagonal variance, centred on the element's mean), and a clock.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from matplotlib.animation import FFMpegWriter, PillowWriter
from matplotlib.patches import Circle, Ellipse, Rectangle

from eyehand_casadi.model import layout

from .metrics import DEFAULT_FOVEA_RADIUS, as_arrays
from eyehand_casadi.io import atomic_write

from .plots import ELEMENT_COLOURS, HAND_COLOURS, new_figure, obstacle_size_of

DEFAULT_MAX_FRAMES = 100
# 20 frames/s: 100 frames of a 3 s trial play in 5 s, slow enough to follow the saccades.
DEFAULT_FPS = 20


def frame_indices(n_samples: int, max_frames: int | None = DEFAULT_MAX_FRAMES) -> np.ndarray:
    """Sample indices of the frames: min(max_frames, n_samples) indices evenly spread over
    0..n_samples-1, always including the first and the last (all samples when max_frames is None).
    """
    if n_samples < 1:
        raise ValueError("no samples")
    m = n_samples if max_frames is None else max(1, min(int(max_frames), n_samples))
    if m == 1:
        return np.array([0])
    # spacing >= 1, so the rounded indices are distinct
    return np.round(np.linspace(0, n_samples - 1, m)).astype(int)


def _writer(path: Path, fps: float):
    """(matplotlib writer, its name) for the movie's suffix: .gif Pillow, .mp4 ffmpeg."""
    suffix = path.suffix.lower()
    if suffix == ".gif":
        return PillowWriter(fps=fps), "pillow"
    if suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise RuntimeError(f"cannot write {path}: MP4 needs ffmpeg on the PATH, which was not "
                               "found; install ffmpeg or write a .gif")
        return FFMpegWriter(fps=fps), "ffmpeg"
    raise ValueError(f"unsupported movie format {path.suffix!r}: use .gif or .mp4")


class _Scene:
    """The movie's artists on one axes: obstacles, target, the uncertain elements' 2-sigma
    ellipses, hand trails and dots, the gaze's trail, dot and fovea, and the clock."""

    def __init__(self, ax, size: float, fovea_radius: float):
        self.size = size
        # static-position elements are drawn at their (constant) mean; updated anyway in case it moves
        self.obst = [ax.add_patch(Rectangle((0, 0), size, size, color="black", zorder=3))
                     for _ in layout.OBSTACLES]
        (self.target,) = ax.plot([], [], marker="*", ms=14, color="tab:green", ls="none", zorder=4)
        self.ellipses = [ax.add_patch(Ellipse((0, 0), 0, 0, fill=False, lw=1.0, ec=ELEMENT_COLOURS[name],
                                              alpha=0.9, zorder=2)) for name in layout.UNCERTAIN_ELEMENTS]
        self.trails, self.dots = [], []
        for hname in ("hand1", "hand2"):
            self.trails.append(ax.plot([], [], color=HAND_COLOURS[hname], lw=1.5)[0])
            self.dots.append(ax.plot([], [], "o", color=HAND_COLOURS[hname], ms=7, zorder=5)[0])
        (self.gaze_trail,) = ax.plot([], [], "k--", lw=0.8)
        (self.gaze_dot,) = ax.plot([], [], "k+", ms=10, mew=2, zorder=6)
        self.fovea = ax.add_patch(Circle((0, 0), fovea_radius, fill=False, ec="black", lw=1.2, zorder=6))
        self.clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, ha="left", va="top", fontsize=10,
                             family="monospace")

    def draw(self, k: int, t: np.ndarray, mean: np.ndarray, var: np.ndarray | None) -> None:
        s, size = mean[k], self.size
        for patch, io in zip(self.obst, layout.OBSTACLES):
            patch.set_xy((s[io] - size / 2, s[io + 1] - size / 2))
        self.target.set_data([s[layout.TARGET]], [s[layout.TARGET + 1]])
        for e, (ell, ix) in enumerate(zip(self.ellipses, layout.UNCERTAIN_STATE_INDEX)):
            ell.set_center((s[ix], s[ix + 1]))
            if var is not None:
                ell.width = 4.0 * np.sqrt(max(var[k, 2 * e], 0.0))   # 2 sigma each side
                ell.height = 4.0 * np.sqrt(max(var[k, 2 * e + 1], 0.0))
        for (tr, dot), ih in zip(zip(self.trails, self.dots), (layout.HAND1, layout.HAND2)):
            tr.set_data(mean[: k + 1, ih], mean[: k + 1, ih + 1])
            dot.set_data([s[ih]], [s[ih + 1]])
        g = layout.GAZE
        self.gaze_trail.set_data(mean[: k + 1, g], mean[: k + 1, g + 1])
        self.gaze_dot.set_data([s[g]], [s[g + 1]])
        self.fovea.set_center((s[g], s[g + 1]))
        self.clock.set_text(f"t = {t[k]:5.2f} s")


def animate(solution, path="movie.gif", fps: float = DEFAULT_FPS, fovea_radius: float | None = None,
            max_frames: int | None = DEFAULT_MAX_FRAMES, dpi: int = 80,
            figsize=(5.0, 5.0)) -> tuple[str, dict]:
    """Write the movie of `solution` to `path` (GIF, or MP4 when it ends in .mp4), atomically.

    GIF uses matplotlib's PillowWriter; MP4 uses FFMpegWriter and needs `ffmpeg` on the PATH
    (RuntimeError otherwise).  Frames are subsampled to at most `max_frames` (default 100, None =
    every sample).  fovea_radius: the circle drawn around the gaze; None takes
    solution["fovea_radius"] if present, else 0.035 (eta of eq. 6).
    Returns (path, info) with info = {n_frames, frame_indices, fps, writer}.
    """
    path = Path(path)
    writer, writer_name = _writer(path, fps)
    arr = as_arrays(solution)
    t, mean = arr["t"], arr["mean"]
    var = arr.get("variance")
    if fovea_radius is None:
        fr = solution.get("fovea_radius") if hasattr(solution, "get") else None
        fovea_radius = DEFAULT_FOVEA_RADIUS if fr is None else float(np.asarray(fr))
    idx = frame_indices(t.size, max_frames)

    fig = new_figure(figsize)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.98)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    scene = _Scene(ax, obstacle_size_of(solution), fovea_radius)

    def write(tmp: str) -> None:
        with writer.saving(fig, tmp, dpi):
            for k in idx:
                scene.draw(int(k), t, mean, var)
                writer.grab_frame()

    atomic_write(path, write)
    return str(path), {"n_frames": int(idx.size), "frame_indices": idx.tolist(), "fps": float(fps),
                       "writer": writer_name}
