"""Stochastic progressive photon mapping (Hachisuka & Jensen 2009; pbrt-v4's update rules with
alpha = 2/3): per iteration one visible point per pixel, one photon pass, and the per-pixel
update of N, R and tau; consistent, so it converges to the path-traced image. Each iteration
also takes several camera samples per pixel for the direct part (emission and shadow rays: about
one per 0.2 photons a pixel, at most 32), so antialiasing and soft shadows keep pace with the
photons. An iteration is one sample of Renderer's loop (``render(spp)`` runs spp iterations);
checkpoints hold the per-pixel N, R and tau besides the film."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pyopencl as cl

from ..device_scene import launch_items
from ..errors import ClrenderError
from ..photon_map import (
    CAMERA_SAMPLE_PHOTONS,
    MASK_CAUSTIC,
    MASK_INDIRECT,
    SPPM_AUTO_NEIGHBOURS,
    PhotonPassRenderer,
    photon_buffer,
)
from ..progressive import FilmState
from ..render import LaneRenderer


class SPPMRenderer(LaneRenderer, PhotonPassRenderer):
    """``camera_samples`` overrides the camera samples per pixel and iteration. The camera pass
    runs on the lane core on CPU devices (``lanes``: LaneRenderer)."""

    name = "sppm"
    entry = "sppm.cl"
    kernel_name = "sppm_camera"
    max_pass_samples = 1  # one iteration a pass: progress and halts after each
    unsupported = {
        "noise": "the noise halt is not supported: the two-half estimate sees only the direct part of an SPPM "
        "image, not its progressive photon estimate",
        "range": "sample ranges are not supported: SPPM iterations refine shared per-pixel radii, so ranges "
        "rendered apart do not add up",
    }

    def __init__(self, scene, *, camera_samples: int | None = None, **options) -> None:
        super().__init__(scene, **options)
        # Camera samples per pixel and iteration (all add direct light, the first leaves the
        # visible point): by default about as many camera rays as photon rays per iteration.
        auto = round(self.settings.photons / (CAMERA_SAMPLE_PHOTONS * self.n_pixels))
        self.camera_samples = int(camera_samples or min(max(1, auto), 32))
        self.k_update = self.program.kernel("sppm_update")
        ctx = self.device.context
        n = self.n_pixels
        self.vp = [photon_buffer(ctx, 16 * n) for _ in range(5)]  # p, ns, ng, wo, beta
        self.vp_mat = photon_buffer(ctx, 4 * n)
        self.vp_tex = photon_buffer(ctx, 48 * n)  # textured kd, ks, kr (HAS_TEXTURES only)
        self.tau = photon_buffer(ctx, 16 * n)  # tau rgb (W of path flux), N
        self.rad = photon_buffer(ctx, 4 * n)  # R
        self.found = photon_buffer(ctx, 4)
        self.iterations = 0
        self.emitted = 0
        self.radius0 = 0.0

    def prepare(self, seed: int) -> None:
        """A fresh estimate: no iterations, N = tau = 0 (the film is reset by the loop)."""
        cl.enqueue_fill_buffer(self.device.queue, self.tau, np.zeros(1, np.float32), 0, 16 * self.n_pixels)
        self.iterations = 0
        self.emitted = 0
        self.radius0 = 0.0

    def warm_launches(self) -> None:
        self._reset()
        self.prepare(0)
        self.iterate(0)

    def image_args(self) -> list:
        """The camera pass writes each pixel's visible point."""
        return [*self.vp, self.vp_mat, self.vp_tex]

    def launch(self, start: int, count: int, seed: int, jitter: bool, spp_total: int) -> None:
        """Iterations start .. start + count - 1 (they follow the ones done)."""
        if start != self.iterations:
            raise ClrenderError(f"sppm: iteration {start} requested after {self.iterations}")
        for _ in range(count):
            self.iterate(seed)

    def iterate(self, seed: int) -> None:
        """One SPPM iteration: visible points, a photon pass, the per-pixel update."""
        q, s = self.device.queue, self.settings
        it = self.iterations
        self.enqueue_image(it * self.camera_samples, self.camera_samples, seed, True, 1 << 20)  # visible points
        recs, st = self.photon_pass(seed, {"global": MASK_CAUSTIC | MASK_INDIRECT}, first_path=self.emitted)
        rec = recs["global"]
        if it == 0:
            self.radius0 = s.radius or self.auto_radius(rec, SPPM_AUTO_NEIGHBOURS)
            cl.enqueue_fill_buffer(q, self.rad, np.float32(self.radius0), 0, 4 * self.n_pixels)
            self.stats.radius = self.radius0
            cell = 2 * self.radius0
        else:
            # Cells of twice the typical radius, never under the largest (lookups need r <= cell).
            radii = np.empty(self.n_pixels, np.float32)
            cl.enqueue_copy(q, radii, self.rad)
            cell = max(float(radii.max()) * 1.001, 2 * float(np.median(radii)))
        pmap = self.tracer.build_map(rec, cell, emitted=1)  # flux in W of path power: scale
        self.emitted += st.emitted
        cl.enqueue_fill_buffer(q, self.found, np.zeros(1, np.int32), 0, 4)
        launch_items(
            q,
            self.k_update,
            self.n_pixels,
            self.dscene.args[2],
            *pmap.args(),
            np.int32(self.n_pixels),
            np.float32(s.alpha),
            *self.vp,
            self.vp_mat,
            self.vp_tex,
            self.tau,
            self.rad,
            self.found,
        )
        self.iterations += 1
        st_all = self.stats
        st_all.iterations = self.iterations
        st_all.photon_seconds = st_all.trace_seconds
        st_all.map_bytes = max(st_all.map_bytes, pmap.nbytes)
        st_all.map_photons = max(st_all.map_photons, pmap.count)

    def film_image(self, state: FilmState) -> np.ndarray:
        """The estimate: Ld / camera samples (the film) + tau / (pi R^2 N_emitted) (the device's
        per-pixel state, which the film state was taken with)."""
        tau, rad = self._read_pixel_state()
        direct = (state.halves().sum(axis=0) / max(self.iterations * self.camera_samples, 1)).reshape(-1, 3)
        denom = np.pi * rad.astype(np.float64) ** 2 * max(self.emitted, 1)
        indirect = tau[:, :3].astype(np.float64) / denom[:, None]
        return (direct + indirect).reshape(self.height, self.width, 3).astype(np.float32)

    def image(self) -> np.ndarray:
        """The current estimate (after any iteration)."""
        return self.film_image(self.film_state(self.iterations))

    def _read_pixel_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel: (tau rgb, N) and R, from the device."""
        q = self.device.queue
        tau = np.empty((self.n_pixels, 4), np.float32)
        rad = np.empty(self.n_pixels, np.float32)
        cl.enqueue_copy(q, tau, self.tau)
        cl.enqueue_copy(q, rad, self.rad)
        q.finish()
        return tau, rad

    def state_arrays(self) -> dict[str, np.ndarray]:
        tau, rad = self._read_pixel_state()
        counts = np.array([self.iterations, self.emitted], np.int64)
        return {"tau": tau, "radius": rad, "counts": counts, "radius0": np.array([self.radius0], np.float64)}

    def restore_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        n = self.n_pixels
        shapes = {"tau": ((n, 4), np.float32), "radius": ((n,), np.float32), "counts": ((2,), np.int64)}
        shapes["radius0"] = ((1,), np.float64)
        for key, (shape, dtype) in shapes.items():
            a = arrays.get(key)
            if a is None or a.shape != shape or a.dtype != dtype or not np.isfinite(a).all():
                raise ClrenderError(f"sppm: the checkpoint holds no valid per-pixel state {key!r} for {n} pixels")
        iterations, emitted = (int(v) for v in arrays["counts"])
        q = self.device.queue
        cl.enqueue_copy(q, self.tau, np.ascontiguousarray(arrays["tau"]))
        cl.enqueue_copy(q, self.rad, np.ascontiguousarray(arrays["radius"]))
        self.iterations, self.emitted, self.radius0 = iterations, emitted, float(arrays["radius0"][0])
        self.stats.iterations = iterations
