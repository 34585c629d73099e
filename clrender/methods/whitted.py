"""Whitted recursive ray tracing (slides 6-20): shadow, reflection and refraction rays up to
the ray-depth limit, combined by the enhanced illumination equation. kernels/whitted.cl runs
on the lane core on CPU devices: each sample's camera rays of 8 or 16 pixels traced as one
packet, then each pixel's ray tree alone (the same image at every width)."""

from __future__ import annotations

from ..render import LaneRenderer
from ..scene import Settings

STACK_SIZE = 16  # pending rays per sample; depth-first order needs at most max_depth + 1


class WhittedRenderer(LaneRenderer):
    name = "whitted"
    entry = "whitted.cl"
    kernel_name = "render_whitted"
    eye_media_kernel = "whitted_eye_media"  # the media around the camera (kernels/media.cl), once per render

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        return {"MAX_DEPTH": settings.max_depth, "WHITTED_STACK": STACK_SIZE}
