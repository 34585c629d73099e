"""Scanline rendering (slides 36-42): rasterised visibility (clrender/raster.py,
kernels/raster.cl), the ray tracers' shading, shadow maps for shadows and environment maps for
reflections and refractions (kernels/scanline.cl). RasterRenderer is also the hybrid method's
base: both rasterise the camera view once per sample index, then shade from the G-buffer."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pyopencl as cl

from ..device import Device, checked_buffer, get_device
from ..device_scene import LOCAL_SIZE, upload
from ..raster import Binned, RasterGeometry, ShadowMaps, camera_view
from ..render import Renderer
from ..scene import SAMPLERS, ScanlineSettings, Scene, Settings


def _has_shadow_lights(arrays) -> bool:
    return any(int(arrays.lights[i, 0, 3]) in (0, 1) for i in range(arrays.num_lights))


class RasterRenderer(Renderer):
    """Rasterised primary visibility, then a shading kernel per sample index over the G-buffer.
    ``affine`` overrides the scene's ``[scanline] affine``."""

    shadow_maps_used = True  # scanline: shadow maps; hybrid traces shadow rays instead
    exact_spheres = False  # hybrid: spheres as exact primitives (the ray tracer's)

    def __init__(
        self,
        scene: Scene,
        *,
        max_depth: int | None = None,
        device=None,
        device_scene=None,
        affine: bool | None = None,
    ) -> None:
        device = device if isinstance(device, Device) else get_device(device)
        self.options = dataclasses.replace(scene.scanline or ScanlineSettings())
        if affine is not None:
            self.options.affine = affine
        dscene = device_scene or upload(device, scene)
        shadows = self.shadow_maps_used and self.options.shadows and _has_shadow_lights(dscene.arrays)
        dscene = dataclasses.replace(dscene, defines={**dscene.defines, "HAS_SHADOW_MAPS": shadows})
        super().__init__(scene, max_depth=max_depth, device=device, device_scene=dscene)
        start = time.perf_counter()
        self.geometry = RasterGeometry(
            self.device,
            scene,
            self.dscene.arrays,
            segments=self.options.sphere_segments,
            exact_spheres=self.exact_spheres,
        )
        self.stats.compile_seconds += time.perf_counter() - start
        near = self.options.near or self.geometry.size * 1e-5
        self.view = camera_view(scene.camera, near)
        self.binned: Binned | None = None
        self.shadow_maps = ShadowMaps(self.geometry) if shadows else None
        ctx = self.device.context
        self.gbuf = checked_buffer(ctx, cl.mem_flags.READ_WRITE, self.n_pixels * 16, what="a raster buffer")
        self.gdepth = checked_buffer(ctx, cl.mem_flags.READ_WRITE, self.n_pixels * 4, what="a raster buffer")
        self.prepare_seconds = 0.0  # binning the camera view and rendering shadow maps, in all
        self.rasterised = 0  # primitives set up for the camera view (triangles after clipping)

    def prepare(self, seed: int) -> None:
        self.prepare_views()

    def prepare_views(self) -> None:
        """Bins the camera view and renders the shadow maps that are not current."""
        start = time.perf_counter()
        if self.binned is None:
            self.binned = self.geometry.bin(self.view)
            self.rasterised = self.binned.n_prims
        if self.shadow_maps is not None:
            a = self.dscene.arrays
            self.shadow_maps.update(a.lights, a.num_lights, self.options)
        self.prepare_seconds += time.perf_counter() - start

    def summary(self) -> str:
        """One line for the CLI: what was rasterised, and the shadow maps."""
        b = self.binned
        text = f"raster: {self.geometry.n_triangles} triangles, {self.rasterised} primitives after clipping"
        if b is not None:
            text += f", {b.n_refs} tile references"
        if self.shadow_maps is not None:
            size = self.options.shadow_map_size
            text += f"  shadow maps: {self.shadow_maps.rendered} of {size}^2 in {self.shadow_maps.seconds:.3f} s"
        return text

    def launch(self, start: int, count: int, seed: int, jitter: bool, spp_total: int) -> None:
        """Per sample index: rasterise the G-buffer, then shade it (one sample per pixel)."""
        self.prepare_views()
        sampler = SAMPLERS.index(self.settings.sampler) if jitter else -1
        q = self.device.queue
        extra = [self.binned.view_buf, self.gbuf, self.gdepth]
        if self.shadow_maps is not None:
            extra += self.shadow_maps.args()
        for index in range(start, start + count):
            self.geometry.raster(
                self.binned,
                index=index,
                seed=seed,
                sampler=sampler,
                spp_total=spp_total,
                affine=self.options.affine,
                gbuf=self.gbuf,
                depth=self.gdepth,
            )
            self.kernel.set_args(*self.dscene.args, *self.film_args(index, 1, seed, jitter, spp_total), *extra)
            cl.enqueue_nd_range_kernel(q, self.kernel, self.global_size, (LOCAL_SIZE,))

    def update_scene(self, scene: Scene) -> None:
        """Moves to a changed scene (a new frame): the geometry and lights are re-uploaded;
        shadow maps are re-rendered only for lights whose position or geometry changed."""
        old = self.shadow_maps
        self.__init__(scene, max_depth=self.settings.max_depth, device=self.device, affine=self.options.affine)
        if old is not None and self.shadow_maps is not None:
            old.geometry = self.geometry
            self.shadow_maps = old

    def gbuffer(self, index: int = 0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The camera G-buffer (kind, index, b1, b2 bits) and view depth, for tests."""
        self.prepare_views()
        return self.geometry.gbuffer(self.view, index=index, seed=seed, affine=self.options.affine)


class ScanlineRenderer(RasterRenderer):
    name = "scanline"
    entry = "scanline.cl"
    kernel_name = "render_scanline"

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        return {"MAX_DEPTH": 0}
