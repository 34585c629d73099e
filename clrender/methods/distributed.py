"""Distributed ray tracing (slides 22-25): Whitted's structure with distributed rays: jittered
pixel samples (anti-aliasing), area-light samples (soft shadows), GGX-jittered reflection and
refraction (glossy and blurred), a thin lens (depth of field) and shutter time (motion blur).
Its kernel is whitted.cl's, compiled with DISTRIBUTED."""

from __future__ import annotations

from ..scene import Settings
from .whitted import WhittedRenderer


class DistributedRenderer(WhittedRenderer):
    name = "distributed"
    always_jitter = True  # every sample draws its own pixel position, lens point and time

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        return {**super().defines(settings), "DISTRIBUTED": True}
