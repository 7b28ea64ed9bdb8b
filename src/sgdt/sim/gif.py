"""Writing episode frames as an animated GIF, atomically."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from sgdt.io import atomic_write_bytes


def annotate(frame: np.ndarray, lines: list[str], max_lines: int = 4) -> np.ndarray:
    """``frame`` (H, W, 3) with ``lines`` of text on a dark band across its top."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    draw = ImageDraw.Draw(image)
    try:
        font = ImageFont.load_default(size=14)
    except TypeError:  # Pillow < 10.1: one bitmap size
        font = ImageFont.load_default()
    shown = lines[:max_lines] + ([f"... {len(lines) - max_lines} more"]
                                 if len(lines) > max_lines else [])
    height = 6 + 18 * len(shown)
    draw.rectangle((0, 0, image.width, height), fill=(25, 25, 30))
    for i, line in enumerate(shown):
        text = line if len(line) <= 95 else line[:92] + "..."
        draw.text((8, 4 + 18 * i), text, fill=(240, 240, 240), font=font)
    return np.asarray(image)


def write_gif(path: str | Path, frames: list[np.ndarray], fps: int = 6) -> Path:
    from PIL import Image


    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(1000 / fps), loop=0, optimize=True)
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)
