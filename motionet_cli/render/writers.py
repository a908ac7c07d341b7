"""Writing rendered frames: MP4 (OpenCV, mp4v), GIF (Pillow, or imageio when Pillow is
missing) and PNG. Every writer is atomic (`model.atomic`): the result appears under its
name only once complete, so an interrupted render leaves nothing half-written.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from model.errors import InputError
from model.atomic import atomic_path, write_bytes_atomic

from .draw import PALETTE, Palette

# GIF frame delays are whole hundredths of a second and most viewers slow anything under
# 20 ms down to 100 ms, so GIFs are written at no more than 25 frames per second.
GIF_MAX_FPS = 25.0
GIF_MAX_FRAMES = 300  # beyond this the frame rate drops further, to keep the file small


@contextlib.contextmanager
def video_writer(path: str | Path, fps: float, size: tuple[int, int]) -> Iterator[Callable[[np.ndarray], None]]:
    """Yield `write(frame)` for BGR uint8 frames `(h, w, 3)` of `size` (w, h); the MP4 (mp4v)
    at `path` appears when the block ends without error.

    OpenCV picks the container from the file name, so the frames go to a hidden file with the
    target's suffix beside it, which then takes the place of `atomic_path`'s temporary file.
    """
    path = Path(path)
    w, h = size
    with atomic_path(path) as tmp:
        real = tmp.with_name(tmp.name + path.suffix)
        writer = cv2.VideoWriter(str(real), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (int(w), int(h)))
        try:
            if not writer.isOpened():
                raise InputError("cannot write an MP4 here (OpenCV's mp4v encoder did not open)", path)

            def write(frame: np.ndarray) -> None:
                if frame.shape != (h, w, 3) or frame.dtype != np.uint8:
                    raise ValueError(f"frame {frame.shape} {frame.dtype}, expected {(h, w, 3)} uint8")
                writer.write(frame)

            yield write
            writer.release()
            os.replace(real, tmp)
        finally:
            writer.release()
            if real.exists():
                real.unlink()


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float, size: tuple[int, int]) -> int:
    """Stream `frames` into an MP4 at `path`; returns the number of frames written."""
    n = 0
    with video_writer(path, fps, size) as write:
        for frame in frames:
            write(frame)
            n += 1
    return n


def encode_png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return data.tobytes()


def write_png(path: str | Path, image: np.ndarray) -> None:
    """A BGR uint8 image as PNG at `path`."""
    write_bytes_atomic(Path(path), encode_png(image))


def gif_step(fps: float, num_frames: int) -> int:
    """Keep every n-th frame: at most GIF_MAX_FPS and GIF_MAX_FRAMES."""
    return max(1, math.ceil(fps / GIF_MAX_FPS - 1e-9), math.ceil(num_frames / GIF_MAX_FRAMES - 1e-9))


def _palette_image(palette: Palette):
    """A Pillow "P" image whose palette holds every colour the renderer uses and its
    anti-aliased blends with the background (one fixed palette: no per-frame flicker)."""
    from PIL import Image

    bg = np.array(palette.background, dtype=np.float64)[::-1]  # BGR -> RGB
    colours = [palette.grid, palette.grid_axis, palette.left, palette.right, palette.centre,
               palette.contact, palette.text, palette.separator, (0, 0, 0), (255, 255, 255)]
    swatch = [bg]
    for c in colours:
        rgb = np.array(c, dtype=np.float64)[::-1]
        swatch += [bg + (rgb - bg) * a for a in np.linspace(0.125, 1.0, 8)]
        swatch += [rgb * a for a in np.linspace(0.0, 0.875, 8)]  # blends with the black outline
    rgb = np.clip(np.round(np.array(swatch)), 0, 255).astype(np.uint8)[:256]
    flat = np.zeros((256, 3), dtype=np.uint8)
    flat[: len(rgb)] = rgb
    flat[len(rgb):] = rgb[0]
    pal = Image.new("P", (1, 1))
    pal.putpalette(flat.reshape(-1).tolist())
    return pal


def write_gif(path: str | Path, frames: Iterable[np.ndarray], fps: float, palette: Palette = PALETTE) -> int:
    """BGR uint8 frames (already subsampled, see `gif_step`) as a looping GIF at `fps`.

    Frames are mapped to one fixed palette (1 byte per pixel) as they come; the GIF encoder
    needs them all before writing. Returns the number of frames."""
    path = Path(path)
    duration_ms = 1000.0 / fps
    try:
        from PIL import Image
    except ImportError:
        return _write_gif_imageio(path, frames, duration_ms)
    pal = _palette_image(palette)
    images = [Image.fromarray(np.ascontiguousarray(f[:, :, ::-1])).quantize(palette=pal, dither=Image.Dither.NONE)
              for f in frames]
    if not images:
        raise ValueError("no frames to write")
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], loop=0,
                       duration=duration_ms, optimize=False, disposal=1)
    return len(images)


def _write_gif_imageio(path: Path, frames: Iterable[np.ndarray], duration_ms: float) -> int:
    try:
        import imageio.v3 as iio
    except ImportError:
        raise InputError("writing a GIF needs Pillow (pip install pillow) or imageio", path) from None
    rgb = [np.ascontiguousarray(f[:, :, ::-1]) for f in frames]
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.stack(rgb), extension=".gif", duration=duration_ms, loop=0)
    return len(rgb)
