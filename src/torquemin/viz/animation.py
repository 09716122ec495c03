"""Videos of runs: several methods side by side, the arm moving in real time.

Frames are drawn directly (matplotlib Agg with blitting: the static parts are drawn
once, each frame only redraws the arm, the trail, the markers and the clock) and piped
to the ffmpeg binary that the ``imageio-ffmpeg`` package ships (H.264 MP4). Without
that package or binary the video is an animated GIF written with Pillow (which
matplotlib already needs). A few seconds of motion render in a few seconds.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterator, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from torquemin.errors import UserInputError  # noqa: E402
from torquemin._files import atomic_output  # noqa: E402
from torquemin.core.metrics import over_limit  # noqa: E402
from torquemin.viz.plotting import method_color, method_label  # noqa: E402
from torquemin.core.result import Result  # noqa: E402

#: Pixels of one method's panel; multiples of 16 so that H.264 needs no resizing.
PANEL_PIXELS = (400, 432)
DPI = 80
ENCODERS = ("auto", "mp4", "gif")


def frame_times(duration: float, fps: float, hold: float = 0.0) -> np.ndarray:
    """Times of the frames of a real-time video [s]: ``0, 1/fps, ...`` up to
    ``duration``, then ``hold`` seconds more showing the last state."""
    if fps <= 0:
        raise UserInputError("the frame rate must be > 0 [frames/s]", field="fps")
    count = int(np.floor(duration * fps + 1e-9)) + 1 + int(round(hold * fps))
    return np.minimum(np.arange(count) / fps, duration)


def ffmpeg_exe() -> str | None:
    """The ffmpeg binary of ``imageio-ffmpeg``, or ``None`` if it is unavailable."""
    try:
        import imageio_ffmpeg

        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return None
    return exe if exe and os.path.exists(exe) else None


class _Scene:
    """The figure of one video: a panel per run, with blitted moving parts."""

    def __init__(self, results: Sequence[Result], robot, title: str):
        self.results = results
        self.robot = robot
        w, h = PANEL_PIXELS
        self.fig, axes = plt.subplots(1, len(results), figsize=(w * len(results) / DPI, h / DPI),
                                      dpi=DPI, squeeze=False)
        self.axes = axes[0]
        points = np.vstack([robot.joint_positions(q) for r in results
                            for q in r.q[:: max(1, r.steps // 60)]] + [r.x for r in results])
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre, half = (lo + hi) / 2, 0.55 * (hi - lo).max() + 0.05
        self.over = [over_limit(r) for r in results]
        self.parts = []
        for ax, r in zip(self.axes, results):
            color = method_color(r.method)
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
            ax.set_aspect("equal")
            ax.set_title(method_label(r.method), color=color, fontsize=13, weight="bold")
            ax.set_xlabel("x [m]", fontsize=9)
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)
            ax.plot(r.x_desired[:, 0], r.x_desired[:, 1], color="0.6", ls="--", lw=2)
            ax.plot(0, 0, marker="s", color="k", ms=8)
            start = robot.joint_positions(r.q[0])
            ax.plot(start[:, 0], start[:, 1], color="0.75", lw=2, marker="o", ms=3)
            trail, = ax.plot([], [], color="k", lw=1.2, ls=":", animated=True)
            arm, = ax.plot([], [], color=color, lw=4, marker="o", ms=6, mfc="w", animated=True)
            alarm, = ax.plot([], [], ls="none", marker="o", ms=16, mfc="none", mec="red",
                             mew=3, animated=True)
            self.parts.append((trail, arm, alarm))
        self.axes[0].set_ylabel("y [m]", fontsize=9)
        heading = f"{title}   " if title else ""
        self.fig.text(0.01, 0.985, f"{heading}red ring: joint torque over its limit",
                      ha="left", va="top", fontsize=10)
        self.clock = self.fig.text(0.99, 0.985, "", ha="right", va="top", fontsize=12,
                                   family="monospace", animated=True)
        self.fig.subplots_adjust(left=0.045, right=0.995, bottom=0.11, top=0.9, wspace=0.16)
        self.canvas = self.fig.canvas
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)
        self.size = tuple(int(v) for v in self.canvas.get_width_height())

    def frame(self, t: float) -> np.ndarray:
        """The RGB frame at time ``t`` [s], ``(height, width, 3)`` uint8."""
        self.canvas.restore_region(self.background)
        for r, over, (trail, arm, alarm), ax in zip(self.results, self.over, self.parts,
                                                   self.axes):
            k = min(int(round(t / r.dt)), r.steps - 1)
            joints = self.robot.joint_positions(r.q[k])
            arm.set_data(joints[:, 0], joints[:, 1])
            trail.set_data(r.x[: k + 1, 0], r.x[: k + 1, 1])
            bad = np.flatnonzero(over[k])  # joint i sits at joints[i]
            alarm.set_data(joints[bad, 0], joints[bad, 1])
            for artist in (trail, arm, alarm):
                ax.draw_artist(artist)
        self.clock.set_text(f"t = {t:5.3f} s")
        self.fig.draw_artist(self.clock)
        rgba = np.asarray(self.canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[:, :, :3])

    def close(self) -> None:
        plt.close(self.fig)


def _frames(scene: _Scene, times: np.ndarray) -> Iterator[np.ndarray]:
    for t in times:
        yield scene.frame(float(t))


def _write_mp4(path: Path, scene: _Scene, times: np.ndarray, fps: float) -> None:
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(str(path), scene.size, fps=fps, codec="libx264",
                                         pix_fmt_in="rgb24", quality=6, macro_block_size=16,
                                         output_params=["-f", "mp4"])
    writer.send(None)
    try:
        for frame in _frames(scene, times):
            writer.send(frame)
    finally:
        writer.close()


def _write_gif(path: Path, scene: _Scene, times: np.ndarray, fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT)
              for f in _frames(scene, times)]
    # GIF frame durations are whole hundredths of a second
    duration_ms = max(20, int(round(100.0 / fps)) * 10)
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:],
                   duration=duration_ms, loop=0, optimize=False)


def render_video(results: Sequence[Result], robot: Any, stem: str | os.PathLike, *,
                 fps: float = 30.0, title: str = "", hold: float = 0.5,
                 max_frames: int | None = None, encoder: str = "auto") -> Path:
    """Render ``results`` side by side as a real-time video and return its path.

    stem : output path without suffix; ``.mp4`` or ``.gif`` is added.
    fps : frames per second [1/s]; the video plays in real time.
    hold : seconds the last state stays on screen [s].
    max_frames : stop after this many frames (for quick previews and tests).
    encoder : ``"auto"`` (MP4 if ffmpeg is available, else GIF), ``"mp4"`` or ``"gif"``.
    ``robot`` needs ``joint_positions(q)``. Written atomically.
    """
    if encoder not in ENCODERS:
        raise UserInputError(f"unknown encoder {encoder!r}; allowed: {', '.join(ENCODERS)}",
                             field="encoder")
    if encoder == "auto":
        encoder = "mp4" if ffmpeg_exe() else "gif"
    elif encoder == "mp4" and not ffmpeg_exe():
        raise UserInputError("no ffmpeg binary: pip install torquemin[video], or use the "
                             "gif encoder", field="encoder")
    duration = max(r.t[-1] for r in results)
    times = frame_times(duration, fps, hold)
    if max_frames is not None:
        times = times[:max_frames]
    path = Path(f"{os.fspath(stem)}.{encoder}")
    scene = _Scene(results, robot, title)
    try:
        with atomic_output(path) as tmp:
            (_write_mp4 if encoder == "mp4" else _write_gif)(tmp, scene, times, fps)
    finally:
        scene.close()
    return path
