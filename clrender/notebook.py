"""Images that show themselves in Jupyter, and a live preview for progressive renders.

img = clrender.render(scene, spp=64)        # a RenderedImage: a numpy array that Jupyter
img                                           # displays as an sRGB PNG
r = clrender.Renderer(scene, "path")
r.render_progressive(time_limit=30, callback=clrender.LivePreview(r))
"""

from __future__ import annotations

import io
import time
from typing import Any

import numpy as np

from .imageio import linear_to_srgb


def png_bytes(image: np.ndarray, exposure: float = 0.0) -> bytes:
    """An H x W x 3 linear image as sRGB PNG bytes (exposure in stops, clamped to [0, 1])."""
    from PIL import Image

    rgb = np.nan_to_num(np.asarray(image, np.float64)[..., :3], nan=0.0, posinf=1.0, neginf=0.0)
    codes = np.rint(linear_to_srgb(np.clip(rgb * 2.0**exposure, 0.0, 1.0)) * 255.0).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(codes, "RGB").save(buf, format="PNG")
    return buf.getvalue()


class RenderedImage(np.ndarray):
    """H x W x 3 float32 linear radiance, as any numpy array, that Jupyter shows as a picture."""

    def __array_wrap__(self, array, context=None, return_scalar=False):
        # Reductions (img.mean(), img.max()) give plain numbers, not 0-d images.
        result = super().__array_wrap__(array, context, return_scalar)
        return result[()] if isinstance(result, np.ndarray) and result.ndim == 0 else result

    def _repr_png_(self) -> bytes | None:
        if self.ndim != 3 or self.shape[2] not in (3, 4) or self.size == 0:
            return None  # a slice or a reduction of an image: shown as an array
        return png_bytes(np.asarray(self))


def as_image(array: np.ndarray) -> RenderedImage:
    return np.asarray(array).view(RenderedImage)


class LivePreview:
    """A progress callback that redraws the image in a Jupyter output cell, at most every
    ``every`` seconds (reading the film back costs a device-to-host copy per redraw)."""

    def __init__(self, renderer: Any, every: float = 1.0, exposure: float = 0.0) -> None:
        from IPython.display import display  # Jupyter only: the import says so if it is missing

        self.renderer, self.every, self.exposure = renderer, every, exposure
        self.handle = display(None, display_id=True)
        self.last = -float("inf")

    def __call__(self, progress: Any) -> None:
        now = time.perf_counter()
        if now - self.last < self.every:
            return
        self.last = now
        from IPython.display import Image

        image = self.renderer.snapshot(progress.spp)
        self.handle.update(Image(data=png_bytes(image, self.exposure), format="png"))
