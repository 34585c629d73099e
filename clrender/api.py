"""The one-call API: ``clrender.render(scene, method, spp)`` and environment cube maps, through
the method registry (clrender.methods) or a dask cluster (clrender.distributed)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .device import Device
from .distributed import render as render_on_cluster
from .methods import make_renderer
from .notebook import as_image
from .scene import Scene
from .textures import Environment, cube_face_frame
from .validate import check_request


def render(
    scene: Scene,
    method: str | None = None,
    spp: int | None = None,
    seed: int | None = None,
    *,
    max_depth: int | None = None,
    device: Device | str | None = None,
    client: Any = None,
) -> np.ndarray:
    """Render a scene; returns an H x W x 3 float32 array of linear radiance (a RenderedImage,
    which Jupyter displays). With ``client`` (a ``dask.distributed.Client``) the samples are
    rendered on its workers (clrender/distributed.py; ``device`` names theirs)."""
    check_request(spp=spp, seed=seed, max_depth=max_depth)
    if client is not None:
        spec = device.info.spec if isinstance(device, Device) else device
        return as_image(render_on_cluster(scene, client, method, spp, seed, max_depth=max_depth, device=spec)[0])
    return as_image(make_renderer(scene, method, max_depth=max_depth, device=device).render(spp, seed))


def render_cube_map(scene: Scene, centre, size: int, method: str = "whitted", spp: int = 1, **options: Any):
    """An environment cube map (textures.Environment) of the scene seen from ``centre``: six
    90 degree pinhole renders, one per face (kernels/envmap.cl's face conventions) -- the
    "rendering images that imitate the reflection seen by the surfaces" of slide 37. Leave the
    reflecting object out of ``scene``."""
    centre = np.asarray(centre, np.float64)
    images = []
    for k in range(6):
        f, u, _ = cube_face_frame(k)
        cam = dataclasses.replace(
            scene.camera,
            eye=centre,
            look_at=centre + f,
            up=u,
            fov=90.0,
            width=size,
            height=size,
            aperture=0.0,
            end_eye=None,
            end_look_at=None,
            window=None,
        )
        images.append(make_renderer(dataclasses.replace(scene, camera=cam), method, **options).render(spp))
    return Environment("cube", images, [None] * 6, np.ones(3), np.eye(3), "bilinear")
