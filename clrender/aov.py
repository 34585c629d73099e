"""Auxiliary outputs (AOVs) beside a render, and denoising with Intel Open Image Denoise.

``albedo``, ``normal`` and ``depth`` come from the camera rays' first hits (kernels/aov.cl), the
mean of ``AOV_SPP`` samples at the image's own sub-pixel positions, so edges are antialiased as
the image's are. ``variance`` is the per-pixel variance of the image's mean, estimated from the
film's two half-buffers (clrender/progressive.py): (a - b)^2 n_a n_b / n^2 per channel.

Denoising (the ``denoise`` extra: ``pyoidn``) feeds OIDN's RT filter the image with the albedo
and normal AOVs, as OIDN's documentation recommends for the best detail.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from . import metrics
from .camera import camera_defines
from .device_scene import LOCAL_SIZE
from .errors import ClrenderError
from .program import build
from .render import Renderer
from .scene import SAMPLERS

AOVS = ("albedo", "normal", "depth", "variance")
AOV_METHODS = ("raycast", "whitted", "distributed", "path")  # the ray and path tracers (Renderer's film)
AOV_SPP = 16  # samples per pixel of the first-hit AOVs: enough to antialias their edges


def parse_aovs(text: str) -> list[str]:
    """``albedo,normal`` -> ["albedo", "normal"], one-line error for an unknown name."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    for name in names:
        if name not in AOVS:
            raise ClrenderError(f"--aov: unknown AOV {name!r}: choose from {', '.join(AOVS)}")
    if not names:
        raise ClrenderError(f"--aov: no AOV given (choose from {', '.join(AOVS)})")
    return list(dict.fromkeys(names))


def first_hit_aovs(renderer: Renderer, seed: int, spp: int = AOV_SPP) -> dict[str, np.ndarray]:
    """albedo (H x W x 3), normal (H x W x 3) and depth (H x W) of ``renderer``'s scene."""
    dev, ds = renderer.device, renderer.dscene
    program = build(dev, ["aov.cl"], {**ds.defines, **camera_defines(renderer.scene.camera)})
    kernel = program.kernel("render_aov")
    n = renderer.n_pixels
    flags = cl.mem_flags.WRITE_ONLY
    albedo, normal = cl.Buffer(dev.context, flags, 16 * n), cl.Buffer(dev.context, flags, 16 * n)
    depth = cl.Buffer(dev.context, flags, 4 * n)
    sampler = SAMPLERS.index(renderer.settings.sampler) if spp > 1 else -1
    args = [renderer.camera_buf, renderer.world_buf, np.int32(renderer.width), np.int32(renderer.height)]
    args += [np.uint32(spp), np.uint32(seed), np.int32(sampler), np.uint32(spp), albedo, normal, depth]
    kernel.set_args(*ds.args, *args)
    global_size = (-(-n // LOCAL_SIZE) * LOCAL_SIZE,)
    cl.enqueue_nd_range_kernel(dev.queue, kernel, global_size, (LOCAL_SIZE,))
    out = {"albedo": np.empty((n, 4), np.float32), "normal": np.empty((n, 4), np.float32)}
    out["depth"] = np.empty(n, np.float32)
    for name, buf in (("albedo", albedo), ("normal", normal), ("depth", depth)):
        cl.enqueue_copy(dev.queue, out[name], buf)
    dev.queue.finish()
    h, w = renderer.height, renderer.width
    return {
        "albedo": out["albedo"][:, :3].reshape(h, w, 3),
        "normal": out["normal"][:, :3].reshape(h, w, 3),
        "depth": out["depth"].reshape(h, w),
    }


def variance_image(renderer: Renderer, spp: int) -> np.ndarray:
    """Per-pixel, per-channel variance of the rendered mean (H x W x 3), from the film's two
    half-buffers as the render left them."""
    halves = renderer.film_state(spp).halves()
    n_a, n_b = (spp + 1) // 2, spp // 2  # sample 0 goes to the even half
    if n_b == 0:
        return np.zeros((renderer.height, renderer.width, 3), np.float32)
    var = metrics.half_buffer_variance(halves[0] / n_a, halves[1] / n_b, n_a, n_b)
    return var.astype(np.float32).reshape(renderer.height, renderer.width, 3)


def render_aovs(renderer: Renderer, names: list[str], seed: int, spp: int) -> dict[str, np.ndarray]:
    """The AOVs ``names`` of the render ``renderer`` just finished with ``spp`` samples."""
    out: dict[str, np.ndarray] = {}
    if {"albedo", "normal", "depth"} & set(names):
        out.update({k: v for k, v in first_hit_aovs(renderer, seed).items() if k in names})
    if "variance" in names:
        out["variance"] = variance_image(renderer, spp)
    return out


def check_denoiser() -> None:
    """One-line error, before a render, when OIDN is not installed."""
    try:
        import pyoidn  # noqa: F401
    except ImportError:
        raise ClrenderError("--denoise needs Intel Open Image Denoise: pip install 'clrender[denoise]'") from None


def denoise(image: np.ndarray, albedo: np.ndarray | None = None, normal: np.ndarray | None = None) -> np.ndarray:
    """``image`` denoised by OIDN's RT filter (HDR), guided by albedo and normal when given."""
    check_denoiser()
    import pyoidn

    color = np.ascontiguousarray(image, np.float32)
    aux = {}
    if albedo is not None and normal is not None:
        aux = {"albedo": np.ascontiguousarray(albedo, np.float32), "normal": np.ascontiguousarray(normal, np.float32)}
    out = pyoidn.denoise(color, hdr=True, **aux)
    return np.maximum(np.nan_to_num(np.asarray(out, np.float32), nan=0.0, posinf=0.0), 0.0)
