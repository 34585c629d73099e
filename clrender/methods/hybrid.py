"""Hybrid rendering: rasterised primary visibility (a G-buffer) with Whitted's shadow,
reflection and refraction rays traced from it. Rendered by clrender.raster.ScanlineRenderer
(make_renderer below; clrender.render dispatches to it)."""

from __future__ import annotations

from ..scene import Settings
from . import whitted
from .whitted import STACK_SIZE

ENTRY = "hybrid.cl"
KERNEL = "render_hybrid"
EYE_MEDIA_KERNEL = whitted.EYE_MEDIA_KERNEL  # hybrid.cl includes whitted.cl


def defines(settings: Settings) -> dict[str, object]:
    return {"MAX_DEPTH": settings.max_depth, "WHITTED_STACK": STACK_SIZE}


def make_renderer(scene, method: str | None = None, **kw):
    """clrender.render and the CLI dispatch here: the raster passes need their own Renderer."""
    from ..raster import ScanlineRenderer

    return ScanlineRenderer(scene, method or "hybrid", **kw)
