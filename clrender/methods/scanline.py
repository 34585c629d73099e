"""Scanline rendering (slides 36-42): rasterised visibility, the ray tracers' shading, shadow
maps for shadows and environment maps for reflections and refractions. Rendered by
clrender.raster.ScanlineRenderer (make_renderer below; clrender.render dispatches to it)."""

from __future__ import annotations

from ..scene import Settings

ENTRY = "scanline.cl"
KERNEL = "render_scanline"


def defines(settings: Settings) -> dict[str, object]:
    return {"MAX_DEPTH": 0}


def make_renderer(scene, method: str | None = None, **kw):
    """clrender.render and the CLI dispatch here: the raster passes need their own Renderer."""
    from ..raster import ScanlineRenderer

    return ScanlineRenderer(scene, method or "scanline", **kw)
