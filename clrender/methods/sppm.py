"""Stochastic progressive photon mapping (Hachisuka & Jensen 2009; pbrt-v4's update rules with
alpha = 2/3): per iteration one visible point per pixel, one photon pass, and the per-pixel
update of N, R and tau; consistent, so it converges to the path-traced image. Each iteration
also takes several camera samples per pixel for the direct part (emission and shadow rays: about
one per 0.2 photons a pixel, at most 32), so antialiasing and soft shadows keep pace with the
photons. :class:`clrender.photon.SPPMRenderer` orchestrates it; ``render(spp)`` runs spp
iterations."""

from __future__ import annotations

from ..scene import Settings

ENTRY = "sppm.cl"
KERNEL = "sppm_camera"
ALWAYS_JITTER = True


def defines(settings: Settings) -> dict[str, object]:
    from ..photon import photon_defines

    return photon_defines(settings)


def make_renderer(scene, method: str | None = None, **kw):
    from ..photon import SPPMRenderer

    return SPPMRenderer(scene, method or "sppm", **kw)
