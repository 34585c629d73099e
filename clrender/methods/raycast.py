"""Ray casting (slides 4-5): one primary ray, closest hit, local shading, no shadow rays."""

from __future__ import annotations

from ..render import Renderer
from ..scene import Settings


class RaycastRenderer(Renderer):
    name = "raycast"
    entry = "raycast.cl"
    kernel_name = "render_raycast"

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        return {"MAX_DEPTH": 0, "HAS_REFLECTION": False, "HAS_REFRACTION": False}
