"""The rendering methods of the notes, one Renderer subclass each (``methods/<m>.py`` with its
``kernels/<m>.cl``): the registry, and the only place that maps a method's name to its class.
The CLI, clrender.compare, clrender.render and the tests all go through ``make_renderer``."""

from __future__ import annotations

from typing import Any

from ..errors import ClrenderError
from ..render import Renderer
from ..scene import METHODS, Scene
from .distributed import DistributedRenderer
from .hybrid import HybridRenderer
from .illumination_map import IlluminationMapRenderer
from .path import PathRenderer
from .photon import PhotonRenderer
from .raycast import RaycastRenderer
from .scanline import ScanlineRenderer
from .sppm import SPPMRenderer
from .whitted import WhittedRenderer

REGISTRY: dict[str, type[Renderer]] = {
    cls.name: cls
    for cls in (
        RaycastRenderer,
        WhittedRenderer,
        DistributedRenderer,
        PathRenderer,
        ScanlineRenderer,
        HybridRenderer,
        PhotonRenderer,
        SPPMRenderer,
        IlluminationMapRenderer,
    )
}
assert tuple(REGISTRY) == METHODS, "clrender.scene.METHODS lists the methods in the registry's order"


def names() -> tuple[str, ...]:
    return tuple(REGISTRY)


def get(name: str) -> type[Renderer]:
    """The Renderer class of a method, by its name."""
    if name not in REGISTRY:
        raise ClrenderError(f"unknown method {name!r}: choose one of {', '.join(REGISTRY)}")
    return REGISTRY[name]


def make_renderer(scene: Scene, method: str | None = None, **options: Any) -> Renderer:
    """The renderer of ``method`` (default: the scene's) for ``scene``. ``options`` are the
    Renderer's (max_depth, device, device_scene) and the method's own (path: variants;
    scanline and hybrid: affine; sppm: camera_samples)."""
    cls = get(method or scene.settings.method)
    try:
        return cls(scene, **options)
    except TypeError as err:
        if "unexpected keyword argument" not in str(err):
            raise
        option = str(err).split("argument", 1)[1].strip(" '")
        raise ClrenderError(f"{cls.name}: the method has no option {option!r}") from None
