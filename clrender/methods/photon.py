"""Photon mapping (slides 30-36): a global and a caustic photon map traced from the lights, read
at the first non-specular surface the camera sees through specular bounces; direct light by
shadow rays; optional final gathering (``final_gather`` rays, ``fg_spacing`` for an FG map).

Not a one-kernel image method: :class:`clrender.photon.PhotonRenderer` orchestrates the photon
pass, the grid builds and the camera passes; ``clrender.render`` dispatches to it."""

from __future__ import annotations

from ..scene import Settings

ENTRY = "photon_gather.cl"
KERNEL = "render_photon"
ALWAYS_JITTER = True


def defines(settings: Settings) -> dict[str, object]:
    from ..photon import photon_defines

    return photon_defines(settings)


def make_renderer(scene, method: str | None = None, **kw):
    from ..photon import PhotonRenderer

    return PhotonRenderer(scene, method or "photon", **kw)
