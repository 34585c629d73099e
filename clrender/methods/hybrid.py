"""Hybrid rendering: rasterised primary visibility (a G-buffer) with Whitted's shadow,
reflection and refraction rays traced from it (kernels/hybrid.cl includes whitted.cl)."""

from __future__ import annotations

from ..scene import Settings
from .scanline import RasterRenderer
from .whitted import STACK_SIZE, WhittedRenderer


class HybridRenderer(RasterRenderer):
    name = "hybrid"
    entry = "hybrid.cl"
    kernel_name = "render_hybrid"
    eye_media_kernel = WhittedRenderer.eye_media_kernel
    shadow_maps_used = False
    exact_spheres = True

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        return {"MAX_DEPTH": settings.max_depth, "WHITTED_STACK": STACK_SIZE}
