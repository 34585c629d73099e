"""Distributed ray tracing (slides 22-25): Whitted's structure with distributed rays: jittered
pixel samples (anti-aliasing), area-light samples (soft shadows), GGX-jittered reflection and
refraction (glossy and blurred), a thin lens (depth of field) and shutter time (motion blur)."""

from __future__ import annotations

from ..scene import Settings
from . import whitted

ENTRY = whitted.ENTRY
KERNEL = whitted.KERNEL
EYE_MEDIA_KERNEL = whitted.EYE_MEDIA_KERNEL
ALWAYS_JITTER = True  # every sample draws its own pixel position, lens point and time


def defines(settings: Settings) -> dict[str, object]:
    return {**whitted.defines(settings), "DISTRIBUTED": True}
