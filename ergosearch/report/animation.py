# SPDX-License-Identifier: GPL-3.0-or-later
"""The report's animation: the domain figure over every written time, as a GIF (pillow) and an
H.264 MP4 where ffmpeg is on PATH; each written whole or not at all, never through a link."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from PIL import Image

from ergosearch.io.safewrite import atomic_write
from ergosearch.report.figures import domain_figure, plt
from ergosearch.report.run import Progress, Run

__all__ = ["animate", "encode_mp4", "ffmpeg"]


def ffmpeg() -> str | None:
    """The ffmpeg executable on PATH, or None."""
    return shutil.which("ffmpeg")


def encode_mp4(frames: list[np.ndarray], path: Path, fps: float, root: Path | None = None) -> Path:
    """Encode RGB frames (H,W,3) uint8 to an H.264 MP4 with ffmpeg (must be on PATH), whole or not
    at all (`io.safewrite.atomic_write`; `root`: the case it belongs to)."""
    exe = ffmpeg()
    if exe is None:
        raise ValueError("ffmpeg is not on PATH")
    h, w = frames[0].shape[:2]

    def encode(tmp: Path) -> None:
        cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
               "-r", f"{fps:g}", "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264",
               "-pix_fmt", "yuv420p", "-f", "mp4", str(tmp)]
        proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes() for f in frames),
                              capture_output=True)
        if proc.returncode != 0:
            raise ValueError(f"{path}: ffmpeg failed ({proc.stderr.decode(errors='replace').strip()[:300]})")

    return atomic_write(path, encode, root)


def _rgb(fig: Figure) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def animate(run: Run, stem: Path, progress: Progress | None = None) -> list[Path]:
    """The domain figure over every written time: <stem>.gif (pillow), and <stem>.mp4 where ffmpeg
    is on PATH. Returns the files written."""
    say = progress or (lambda what, done, total: None)
    times = run.times
    frames = []
    for i, t in enumerate(times):
        say("animation", i, len(times))
        fig = domain_figure(run, run.frame(t))
        fig.set_dpi(100)
        frames.append(_rgb(fig))
        plt.close(fig)
    say("animation", len(times), len(times))
    h = min(f.shape[0] for f in frames)
    w = min(f.shape[1] for f in frames)
    frames = [f[:h, :w] for f in frames]
    ms = int(np.clip(12000 / max(len(frames), 1), 150, 600))
    images = [Image.fromarray(f).quantize(colors=255, method=Image.Quantize.MEDIANCUT) for f in frames]
    gif = atomic_write(stem.with_suffix(".gif"), lambda tmp: images[0].save(
        tmp, format="GIF", save_all=True, append_images=images[1:], duration=ms, loop=0, optimize=False), run.path)
    out = [gif]
    if ffmpeg() is not None:
        say("animation (mp4)", len(times), len(times))
        out.append(encode_mp4(frames, stem.with_suffix(".mp4"), 1000.0 / ms, run.path))
    return out
