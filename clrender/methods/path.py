"""Monte Carlo path tracing (slides 25-26): next-event estimation and BSDF sampling combined
by MIS, Russian roulette; Mitsuba 3's `path` semantics (max_depth counts segments). On CPU
devices scenes of Lambertian triangles run the eight-lane kernel (kernels/path_lanes.cl)."""

from __future__ import annotations

import numpy as np

from ..render import ImageKernel, Renderer
from ..scene import Settings

# Scene features kernels/path_lanes.cl does not implement.
_LANES_EXCLUDED = (
    "HAS_SPHERES",
    "HAS_PLANES",
    "HAS_VERTEX_NORMALS",
    "HAS_REFLECTION",
    "HAS_REFRACTION",
    "HAS_MOTION",
    "HAS_TEXTURES",
    "HAS_ENVMAP",
    "HAS_PLASTIC",
    "HAS_CONDUCTORS",
    "HAS_THIN",
    "HAS_MASK",
    "HAS_BLEND",
)

GENERAL = ImageKernel("path.cl", "render_path")
LANES = ImageKernel("path_lanes.cl", "render_path_lanes", {"PATH_LANES": True, "RAY_PACKET": 8}, 8)


def lanes_supported(dscene, is_cpu: bool) -> bool:
    """kernels/path_lanes.cl renders the scene exactly as path.cl: a CPU device, triangles
    only, Lambertian materials (kd and emission), area lights only, none of the excluded
    features."""
    if not is_cpu or not dscene.defines.get("HAS_TRIANGLES"):
        return False
    if any(dscene.defines.get(name) for name in _LANES_EXCLUDED):
        return False
    scene = dscene.scene
    if scene.lights:  # point and directional lights
        return False
    # kr, kt and textures are excluded scene-wide (HAS_REFLECTION, HAS_TEXTURES); glossy lobes and
    # Fresnel per material.
    used = np.unique(dscene.arrays.tri_mat)
    return not any(scene.materials[i].fresnel or np.max(scene.materials[i].ks) > 0 for i in used)


class PathRenderer(Renderer):
    """``variants=False`` keeps the general kernel where the lanes kernel would apply (for
    comparisons)."""

    name = "path"
    entry = GENERAL.entry
    kernel_name = GENERAL.name
    always_jitter = True  # a box filter: every sample lands uniformly inside its pixel

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        return {"MAX_DEPTH": settings.max_depth, "RR_DEPTH": settings.rr_depth, "HIDE_EMITTERS": settings.hide_emitters}

    def __init__(self, scene, *, variants: bool = True, **options) -> None:
        self.variants = variants
        super().__init__(scene, **options)

    def choose_kernel(self) -> ImageKernel:
        """The eight-lane kernel where it applies (CPU devices, see lanes_supported)."""
        lanes = self.variants and lanes_supported(self.dscene, self.device.is_cpu) and not self.settings.hide_emitters
        return LANES if lanes else GENERAL
