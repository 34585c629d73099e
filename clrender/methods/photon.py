"""Photon mapping (slides 30-36): a global and a caustic photon map traced from the lights, read
at the first non-specular surface the camera sees through specular bounces; direct light by
shadow rays; optional final gathering (``final_gather`` rays, ``fg_spacing`` for an FG map).
prepare() traces the photon pass and builds the maps (clrender/photon_map.py); the camera passes
run in Renderer's loop, so every halt applies (a resumed render rebuilds the same maps from its
seed)."""

from __future__ import annotations

import time

import numpy as np
import pyopencl as cl

from ..device_scene import launch_items
from ..photon_map import (
    AUTO_NEIGHBOURS,
    FG_MAP_RADIUS_PIXELS,
    MASK_CAUSTIC,
    MASK_INDIRECT,
    PhotonMap,
    PhotonPassRenderer,
    photon_buffer,
)


class PhotonRenderer(PhotonPassRenderer):
    """Global and caustic photon maps, camera rays through specular bounces to the first
    non-specular hit, direct light by shadow rays, caustics from the caustic map, indirect light
    from the global map or by final gathering (optionally through an FG map)."""

    name = "photon"
    entry = "photon.cl"
    kernel_name = "render_photon"
    converges_in_one_render = False  # the maps are one photon pass's

    def __init__(self, scene, **options) -> None:
        super().__init__(scene, **options)
        self.k_fg_points = self.program.kernel("fg_map_points")
        self.maps: dict[str, PhotonMap] = {}

    def prepare(self, seed: int) -> None:
        self.build_maps(seed)

    def build_maps(self, seed: int) -> dict[str, PhotonMap]:
        """The photon pass: global map (photons after the first bounce) and caustic map
        (light, specular+, non-specular), then the FG map if final gathering uses one."""
        t0 = time.perf_counter()
        s = self.settings
        gmask = MASK_CAUSTIC | MASK_INDIRECT if s.final_gather > 0 else MASK_INDIRECT
        recs, st = self.photon_pass(seed, {"global": gmask, "caustic": MASK_CAUSTIC})
        gr = s.radius or self.auto_radius(recs["global"], AUTO_NEIGHBOURS)
        cr = s.caustic_radius or 0.5 * gr
        self.radius, self.caustic_radius = gr, cr
        maps = {
            "global": self.tracer.build_map(recs["global"], 2 * gr, emitted=st.emitted),
            "caustic": self.tracer.build_map(recs["caustic"], 2 * cr, emitted=st.emitted),
        }
        maps["fg"] = self._empty
        self.fg_radius = 1.0
        if s.final_gather > 0 and s.fg_spacing > 0:
            maps["fg"] = self._build_fg_map(maps["global"], gr, seed)
        self.maps = maps
        self.stats.photon_seconds = time.perf_counter() - t0
        self.stats.map_bytes = maps["global"].nbytes + maps["caustic"].nbytes
        self.stats.map_photons = maps["global"].count + maps["caustic"].count
        self.stats.radius, self.stats.caustic_radius = gr, cr
        return maps

    def _build_fg_map(self, gmap: PhotonMap, gr: float, seed: int) -> PhotonMap:
        s = self.settings
        spacing = s.fg_spacing
        bw, bh = -(-self.width // spacing), -(-self.height // spacing)
        n = bw * bh
        ctx, q = self.device.context, self.device.queue
        pos, flux, dirs, nrms = (
            photon_buffer(ctx, 12 * n),
            photon_buffer(ctx, 8 * n),
            photon_buffer(ctx, 4 * n),
            photon_buffer(ctx, 4 * n),
        )
        counters = photon_buffer(ctx, 16)
        cl.enqueue_fill_buffer(q, counters, np.zeros(1, np.int32), 0, 16)
        launch_items(
            q,
            self.k_fg_points,
            n,
            *self.dscene.args,
            self.camera_buf,
            np.int32(self.width),
            np.int32(self.height),
            np.int32(spacing),
            *gmap.args(),
            np.float32(gr),
            np.int32(s.final_gather),
            np.uint32(seed),
            pos,
            flux,
            dirs,
            nrms,
            counters,
        )
        hp, hf, hd = np.empty((n, 3), np.float32), np.empty((n, 4), np.float16), np.empty(n, np.uint32)
        for host, dev in ((hp, pos), (hf, flux), (hd, dirs)):
            cl.enqueue_copy(q, host, dev)
        q.finish()
        keep = hf[:, 3] == 0
        self.fg_radius = FG_MAP_RADIUS_PIXELS * spacing * self.pixel_footprint()
        self.stats.fg_points = int(keep.sum())
        return self.grid.build_from_host(hp[keep], hf[keep], hd[keep], 2 * self.fg_radius)

    def launch(self, start: int, count: int, seed: int, jitter: bool, spp_total: int) -> None:
        m = self.maps
        launch_items(
            self.device.queue,
            self.kernel,
            self.n_pixels,
            *self.dscene.args,
            *self.film_args(start, count, seed, jitter, spp_total),
            *m["global"].args(),
            *m["caustic"].args(),
            *m["fg"].args(),
            np.float32(self.radius),
            np.float32(self.caustic_radius),
            np.float32(self.fg_radius),
            np.int32(self.settings.final_gather),
        )
