"""Illumination maps (slide 29, "geometry approach"): step 1 fires photons from the lights and
caches their energy into texels of each surface, over a subdivision of its parameterisation fine
enough for "subtle changes in colour without blurring or graininess" (``illum_res`` texels per
unit length); step 2 is a ray-traced pass with Whitted's structure (shadow rays for direct light,
specular bounces) that reads the indirect light of the first non-specular surface from its texel.

Texels: triangle i is an n x n grid over its barycentrics (n = ceil(illum_res * sqrt(2 A_i))),
the cells on its diagonal are half cells; sphere i a longitude x colatitude grid; each surface has
a front and a back set. Photons after the first bounce (direct light is the shadow rays') are
binned by sorting their texel keys (the photon grid's radix sort) and summed per texel in record
order, so the map is deterministic; a texel's irradiance is its flux over its area. Planes have no
finite parameterisation and get no indirect light.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pyopencl as cl

from ..device_scene import launch_items
from ..errors import SceneError
from ..photon_map import MASK_CAUSTIC, MASK_INDIRECT, PhotonPassRenderer, photon_buffer
from ..scene import Settings

MAX_TEXELS = 1 << 25  # per side


def texel_layout(arrays, res: int, source: str = "<scene>"):
    """Per-primitive texel grids and the area of every texel (one side): tri_first, tri_n,
    sph_first, sph_res (S, 2), areas (float64, one per texel). The texel count is checked
    before anything is allocated (smallpt's radius-1e5 walls at illum_res 16 would need 1e13)."""
    p = arrays.tri_pos.astype(np.float64)
    tri_area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1) if len(p) else np.zeros(0)
    spheres = arrays.spheres.astype(np.float64)
    radii = spheres[:, 3] if len(spheres) else np.zeros(0)
    # Grid sizes in float64 first: for huge surfaces they do not fit an int32 (nor memory).
    tri_nf = np.maximum(1.0, np.ceil(res * np.sqrt(2 * tri_area)))
    nuf = np.maximum(4.0, np.ceil(res * 2 * math.pi * radii))
    nvf = np.maximum(2.0, np.ceil(res * math.pi * radii))
    total = float(np.sum(tri_nf**2) + np.sum(nuf * nvf))
    if total > MAX_TEXELS:
        raise SceneError(
            source,
            "render.illum_res",
            f"an illumination map at {res} texels per unit length needs {total:.3g} texels, more than "
            f"{MAX_TEXELS}: lower illum_res (the scene's largest surface has area {_largest_area(tri_area, radii):.3g})",
        )
    areas = []
    at = 0
    tri_n = tri_nf.astype(np.int32)
    tri_first = np.zeros(len(p), np.int32)
    for i, (a, n) in enumerate(zip(tri_area, tri_n, strict=True)):
        tri_first[i] = at
        ij = np.add.outer(np.arange(n), np.arange(n))
        cell = np.where(ij <= n - 2, 2 * a / n**2, np.where(ij == n - 1, a / n**2, 0.0))
        areas.append(cell.ravel())
        at += int(n) * int(n)
    sph_first = np.zeros(len(spheres), np.int32)
    sph_res = np.zeros((len(spheres), 2), np.int32)
    for i, (r, nu, nv) in enumerate(zip(radii, nuf.astype(np.int64), nvf.astype(np.int64), strict=True)):
        sph_first[i], sph_res[i] = at, (nu, nv)
        cos_v = np.cos(np.pi * np.arange(nv + 1) / nv)
        band = r * r * (2 * np.pi / nu) * (cos_v[:-1] - cos_v[1:])
        areas.append(np.repeat(band, nu))
        at += int(nu * nv)
    area = np.concatenate(areas) if areas else np.zeros(0)
    return tri_first, tri_n, sph_first, sph_res, area


def _largest_area(tri_area: np.ndarray, radii: np.ndarray) -> float:
    return float(max(tri_area.max(initial=0.0), (4 * math.pi * radii**2).max(initial=0.0)))


class IlluminationMapRenderer(PhotonPassRenderer):
    """The photon pass (prepare) fills per-surface texel maps, then camera passes read them."""

    name = "illumination-map"
    entry = "illumination_map.cl"
    kernel_name = "render_illum"
    converges_in_one_render = False  # the map is one photon pass's

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        return {**super().defines(settings), "ILLUM_MAP": True}

    def __init__(self, scene, **options) -> None:
        super().__init__(scene, **options)
        ctx = self.device.context
        tri_first, tri_n, sph_first, sph_res, area = texel_layout(
            self.dscene.arrays, self.settings.illum_res, scene.source
        )
        self.texel_area = area
        self.texels = len(area)

        def mk(a: np.ndarray) -> cl.Buffer:
            if not a.nbytes:
                return photon_buffer(ctx, 16)
            flags = cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR
            return cl.Buffer(ctx, flags, hostbuf=np.ascontiguousarray(a))

        self.layout = [mk(tri_first), mk(tri_n), mk(sph_first), mk(sph_res)]
        self.tracer.extra_args = self.layout
        self.texel_flux = photon_buffer(ctx, 2 * self.texels * 16)
        self.texel_E = photon_buffer(ctx, 2 * self.texels * 16)
        self.k_acc = self.program.kernel("illum_accumulate")

    def build_map(self, seed: int) -> np.ndarray:
        """Step 1: photons into texels; returns the texel irradiance (2 x texels x 3, W/m^2)."""
        t0 = time.perf_counter()
        q, ctx = self.device.queue, self.device.context
        recs, st = self.photon_pass(seed, {"map": MASK_CAUSTIC | MASK_INDIRECT})
        rec = recs["map"]
        n = rec.count
        cl.enqueue_fill_buffer(q, self.texel_flux, np.zeros(1, np.float32), 0, 2 * self.texels * 16)
        if n:
            vals = cl.Buffer(
                ctx, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=np.arange(n, dtype=np.uint32)
            )
            bits = max(1, math.ceil(math.log2(2 * self.texels)))
            keys, vals = self.grid.sort_pairs(rec.nrm, vals, n, bits)  # rec.nrm holds texel keys
            launch_items(q, self.k_acc, n, keys, vals, np.uint32(n), rec.flux, self.texel_flux)
        flux = np.empty((2 * self.texels, 4), np.float32)
        cl.enqueue_copy(q, flux, self.texel_flux)
        q.finish()
        area = np.repeat(self.texel_area, 2)  # key = 2 * texel + side
        unit = self.tracer.scale / max(st.emitted, 1)
        E = np.zeros((2 * self.texels, 4), np.float32)
        ok = area > 0
        E[ok, :3] = flux[ok, :3] * unit / area[ok, None]
        cl.enqueue_copy(q, self.texel_E, E)
        self.stats.photon_seconds = time.perf_counter() - t0
        self.stats.map_bytes = 2 * self.texels * 16
        self.stats.map_photons = n
        return E[:, :3].reshape(2, self.texels, 3)

    def launch(self, start: int, count: int, seed: int, jitter: bool, spp_total: int) -> None:
        launch_items(
            self.device.queue,
            self.kernel,
            self.n_pixels,
            *self.dscene.args,
            *self.film_args(start, count, seed, jitter, spp_total),
            *self.layout,
            self.texel_E,
        )

    def prepare(self, seed: int) -> None:
        self.build_map(seed)
