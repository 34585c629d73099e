"""Ray casting (slides 4-5): one primary ray, closest hit, local shading, no shadow rays."""

from __future__ import annotations

from ..scene import Settings

ENTRY = "raycast.cl"
KERNEL = "render_raycast"


def defines(settings: Settings) -> dict[str, object]:
    return {"MAX_DEPTH": 0, "HAS_REFLECTION": False, "HAS_REFRACTION": False}
