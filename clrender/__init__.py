"""clrender: ray casting, Whitted ray tracing and more, with every hot loop in OpenCL.

scene = clrender.load("scenes/cornell_whitted.toml")
img = clrender.render(scene, method="whitted", spp=1, seed=0)
clrender.save(img, "out.png")
"""

from .api import render, render_cube_map
from .device import get_device, list_devices
from .errors import ClrenderError, SceneError
from .imageio import load_image, save
from .methods import make_renderer
from .notebook import LivePreview, RenderedImage
from .render import Renderer, RenderStats
from .scene import Scene, load, load_dict

__all__ = [
    "ClrenderError",
    "LivePreview",
    "RenderedImage",
    "Renderer",
    "RenderStats",
    "Scene",
    "SceneError",
    "get_device",
    "list_devices",
    "load",
    "load_dict",
    "load_image",
    "make_renderer",
    "render",
    "render_cube_map",
    "save",
]
