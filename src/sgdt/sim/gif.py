"""Writing episode frames as an animated GIF, atomically."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np


def write_gif(path: str | Path, frames: list[np.ndarray], fps: int = 6) -> Path:
    from PIL import Image

    from sgdt.io import atomic_write_bytes

    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(1000 / fps), loop=0, optimize=True)
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)
