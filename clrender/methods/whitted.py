"""Whitted recursive ray tracing (slides 6-20): shadow, reflection and refraction rays up to
the ray-depth limit, combined by the enhanced illumination equation."""

from __future__ import annotations

from ..scene import Settings

ENTRY = "whitted.cl"
KERNEL = "render_whitted"
EYE_MEDIA_KERNEL = "whitted_eye_media"  # the media around the camera (kernels/media.cl), once per render
STACK_SIZE = 16  # pending rays per sample; depth-first order needs at most max_depth + 1


def defines(settings: Settings) -> dict[str, object]:
    return {"MAX_DEPTH": settings.max_depth, "WHITTED_STACK": STACK_SIZE}
