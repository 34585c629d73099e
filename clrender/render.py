"""Orchestrates image methods: uploads the scene, builds the specialised kernel and runs
sample passes into compensated accumulation buffers on the device."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyopencl as cl

from . import methods
from .camera import camera_defines, camera_record
from .device import Device, check_memory, checked_buffer, get_device
from .device_scene import DeviceScene, upload
from .errors import ClrenderError
from .notebook import as_image
from .program import Program, build, build_notice
from .progressive import (
    HALT_INTERRUPTED,
    HALT_NOISE,
    HALT_SPP,
    HALT_TIME,
    MAX_SPP,
    MIN_NOISE_SPP,
    FilmState,
    Progress,
    noise_estimate,
)
from .scene import SAMPLERS, Scene
from .validate import check_request

LOCAL_SIZE = 64  # pinned: PoCL recompiles a kernel for every new local size
PASS_SECONDS = 0.2  # target duration of one launch: no GPU watchdog, smooth progress


@dataclass
class RenderStats:
    method: str
    device: str
    spp: int = 0
    compile_seconds: float = 0.0
    bvh_seconds: float = 0.0
    render_seconds: float = 0.0
    rays: int = 0
    nonfinite: int = 0
    stack_overflows: int = 0
    medium_overflows: int = 0  # whitted/distributed: nested media beyond kernels/media.cl's MEDIA_DEPTH
    passes: int = 0
    halt: str = ""  # what stopped the last render: "spp", "time", "noise" or "interrupted"
    noise: float | None = None  # relative noise estimate of the last render (two halves)
    resumed_spp: int = 0  # samples the last render started from (a resumed checkpoint)
    kernel: str = ""  # the image kernel run (a method's variant may replace its general one)

    @property
    def rays_per_second(self) -> float:
        return self.rays / self.render_seconds if self.render_seconds > 0 else 0.0


def film_buffers(ctx: cl.Context, cam, settings) -> tuple[cl.Buffer, ...]:
    """The FILM_PARAMS buffers of kernels/film.cl: camera, world (background, ambient, the media
    around the camera: none until a method's EYE_MEDIA kernel finds them), the two half-buffer
    accumulators (sums and Kahan compensations) and the counters."""
    flags = cl.mem_flags
    n_pixels = cam.width * cam.height
    world = np.zeros((3, 4), np.float32)
    world[0, :3] = settings.background
    world[1, :3] = settings.ambient
    world[2] = np.full(4, -1, np.int32).view(np.float32)  # material indices as int bits, -1 unused
    film = f"the {cam.width}x{cam.height} film"
    check_memory(ctx.devices[0], 2 * (2 * n_pixels * 16), film)  # sums and compensations
    return (
        cl.Buffer(ctx, flags.READ_ONLY | flags.COPY_HOST_PTR, hostbuf=camera_record(cam)),
        cl.Buffer(ctx, flags.READ_WRITE | flags.COPY_HOST_PTR, hostbuf=world),
        checked_buffer(ctx, flags.READ_WRITE, 2 * n_pixels * 16, what=film),  # even and odd sample indices
        checked_buffer(ctx, flags.READ_WRITE, 2 * n_pixels * 16, what=film),
        cl.Buffer(ctx, flags.READ_WRITE, 16),
    )


def film_args(owner, start: int, count: int, seed: int, sampler: int, spp_total: int) -> list:
    """The FILM_PARAMS arguments (kernels/film.cl) of a renderer holding film_buffers' buffers as
    camera_buf, world_buf, accum, accum_comp, counters, and its width and height."""
    return [
        owner.camera_buf,
        owner.world_buf,
        np.int32(owner.width),
        np.int32(owner.height),
        np.uint32(start),
        np.uint32(count),
        np.uint32(seed),
        np.int32(sampler),
        np.uint32(max(spp_total, 1)),
        owner.accum,
        owner.accum_comp,
        owner.counters,
    ]


# Samples per launch of render_range: launches short enough that 32-bit device counters never
# overflow and a killed worker loses little.
RANGE_PASS_SPP = 16


class Renderer:
    """One scene on one device with one method; render() may be called repeatedly."""

    CHECKPOINTS = True  # render_progressive can checkpoint and resume (clrender/progressive.py)

    def __init__(
        self,
        scene: Scene,
        method: str | None = None,
        *,
        max_depth: int | None = None,
        device: Device | str | None = None,
        device_scene: DeviceScene | None = None,
        variants: bool = True,
    ) -> None:
        self.device = device if isinstance(device, Device) else get_device(device)
        check_request(max_depth=max_depth)
        settings = scene.settings
        if max_depth is not None:
            settings = dataclasses.replace(settings, max_depth=max_depth)
        self.method_name = method or settings.method
        self.method = methods.get(self.method_name)
        self.scene = scene
        self.settings = settings
        self.dscene = device_scene or upload(self.device, scene)
        defines = {**self.dscene.defines, **camera_defines(scene.camera), **self.method.defines(settings)}
        # A method may have a faster kernel for some scenes and devices (path: eight lanes on
        # CPUs); variants=False keeps the general one, for comparisons.
        choose = getattr(self.method, "variant", None) if variants else None
        self.variant = choose(self.device, self.dscene, settings) if choose else None
        self.entry = self.variant.entry if self.variant else self.method.ENTRY
        kernel_name = self.variant.kernel if self.variant else self.method.KERNEL
        if self.variant:
            defines.update(self.variant.defines)
        self.program: Program = build(self.device, [self.entry], defines)
        self.kernel = self.program.kernel(kernel_name)
        ctx = self.device.context
        cam = scene.camera
        self.width, self.height = cam.width, cam.height
        self.n_pixels = cam.width * cam.height
        self.camera_buf, self.world_buf, self.accum, self.accum_comp, self.counters = film_buffers(ctx, cam, settings)
        items = -(-self.n_pixels // (self.variant.pixels_per_item if self.variant else 1))
        self.global_size = (-(-items // LOCAL_SIZE) * LOCAL_SIZE,)
        self._warm = False
        self.stats = RenderStats(self.method_name, self.device.describe(), kernel=kernel_name)
        self.stats.compile_seconds = self.program.build_seconds
        self.stats.bvh_seconds = self.dscene.arrays.build_seconds
        self._find_eye_media()

    def _find_eye_media(self) -> None:
        """Methods that track nested media (whitted, distributed, hybrid) start camera rays in
        the media around the eye: found once here by one work-item (kernels/media.cl) rather
        than by every pixel. Only scenes with transmitting materials have media."""
        name = getattr(self.method, "EYE_MEDIA_KERNEL", None)
        if name is None or not self.dscene.defines.get("HAS_REFRACTION"):
            return
        start = time.perf_counter()
        kernel = self.program.kernel(name)
        kernel.set_args(*self.dscene.args, self.camera_buf, self.world_buf)
        cl.enqueue_nd_range_kernel(self.device.queue, kernel, (1,), (1,))
        self.device.queue.finish()
        self.stats.compile_seconds += time.perf_counter() - start  # mostly its first-launch build

    def _launch(self, start: int, count: int, seed: int, jitter: bool, spp_total: int = 1) -> None:
        # The film's sampler: -1 puts every sample at the pixel centre (kernels/film.cl).
        sampler = SAMPLERS.index(self.settings.sampler) if jitter else -1
        self.kernel.set_args(*self.dscene.args, *film_args(self, start, count, seed, sampler, spp_total))
        cl.enqueue_nd_range_kernel(self.device.queue, self.kernel, self.global_size, (LOCAL_SIZE,))

    def _counted_pass(self, start: int, count: int, seed: int, jitter: bool, spp_total: int) -> np.ndarray:
        """One launch, waited for; returns its counters (rays, non-finite, overflows), which
        are reset each pass so 32-bit device counts never overflow."""
        q = self.device.queue
        counters = np.zeros(4, np.int32)
        self._launch(start, count, seed, jitter, spp_total)
        cl.enqueue_copy(q, counters, self.counters)
        cl.enqueue_fill_buffer(q, self.counters, np.zeros(1, np.int32), 0, 16)
        q.finish()
        return counters

    def warm_up(self) -> float:
        """First launch compiles for the pinned local size on PoCL; keep it out of timings.
        Returns the seconds it took (0 once warm)."""
        if self._warm:
            return 0.0
        start = time.perf_counter()
        self._reset()
        with build_notice(f"compiling {self.stats.kernel} for its work-group size (first launch)"):
            self._launch(0, 1, 0, False)
            self.device.queue.finish()
        self._warm = True
        return time.perf_counter() - start

    def _reset(self) -> None:
        q = self.device.queue
        zero = np.zeros(1, np.float32)
        cl.enqueue_fill_buffer(q, self.accum, zero, 0, 2 * self.n_pixels * 16)
        cl.enqueue_fill_buffer(q, self.accum_comp, zero, 0, 2 * self.n_pixels * 16)
        cl.enqueue_fill_buffer(q, self.counters, np.zeros(1, np.int32), 0, 16)

    def render(
        self,
        spp: int | None = None,
        seed: int | None = None,
        progress: Callable[[int, int], None] | None = None,
        *,
        time_limit: float | None = None,
        noise: float | None = None,
    ) -> np.ndarray:
        """Render spp samples per pixel; returns H x W x 3 float32 linear radiance.

        ``progress(done, target)`` is called after each pass. ``time_limit`` / ``noise`` add
        the halt conditions of :meth:`render_progressive` (which also reports more)."""
        callback = None
        if progress is not None:
            callback = lambda p: progress(p.spp, p.target)  # noqa: E731
        return self.render_progressive(spp, seed, time_limit=time_limit, noise=noise, callback=callback)

    def render_progressive(
        self,
        spp: int | None = None,
        seed: int | None = None,
        *,
        time_limit: float | None = None,
        noise: float | None = None,
        callback: Callable[[Progress], None] | None = None,
        resume: FilmState | None = None,
        checkpoint: Callable[[FilmState], None] | None = None,
        checkpoint_every: float = 10.0,
        stop: Callable[[], bool] | None = None,
    ) -> np.ndarray:
        """Sample passes of k spp each, k adapted so a launch takes about PASS_SECONDS, until
        the first halt condition holds: ``spp`` samples per pixel in all, ``time_limit``
        seconds of sampling (over all sessions of a resumed render), relative noise estimate
        (see :mod:`clrender.progressive`) at most ``noise`` (checked from MIN_NOISE_SPP on), or
        ``stop()`` true (checked between passes). With none of spp, time_limit and noise given
        the scene's spp is the target; with only time_limit or noise there is no spp limit.

        ``callback(Progress)`` after each pass; ``resume`` continues from a film state (its seed
        must match; its samples count towards ``spp``); ``checkpoint(FilmState)`` every
        ``checkpoint_every`` seconds and once at the end. Returns H x W x 3 float32 linear
        radiance of the samples done; ``stats.halt`` says which condition stopped it."""
        check_request(spp=spp, seed=seed, time_limit=time_limit, noise=noise)
        if not spp:  # None (or 0, as before): the scene's spp unless another halt is given
            spp = MAX_SPP if (time_limit is not None or noise is not None) else self.settings.spp
        if spp < 1:
            raise ClrenderError(f"spp must be positive, got {spp}")
        target = min(spp, MAX_SPP)
        seed = self.settings.seed if seed is None else seed
        jitter = target > 1 or getattr(self.method, "ALWAYS_JITTER", False)
        # What stratified samplers spread their strata over: fixed for the whole render, so a
        # resumed render keeps its checkpoint's (later samples fall back to independent ones).
        spp_total = target
        done = 0
        prior_seconds = 0.0
        totals = np.zeros(4, np.int64)
        if resume is not None:
            if resume.sums.shape != (2, self.n_pixels, 4) or resume.comps.shape != resume.sums.shape:
                raise ClrenderError(f"film state is for {resume.sums.shape[1]} pixels, not {self.n_pixels}")
            if resume.seed != seed:
                raise ClrenderError(f"film state was rendered with seed {resume.seed}, not {seed}")
            if resume.spp > 0 and resume.spp < target and resume.jitter != jitter:
                raise ClrenderError(
                    f"film state holds {resume.spp} sample(s) without jitter; it cannot be extended to {target} spp"
                )
            jitter = resume.jitter if resume.spp > 0 else jitter
            if resume.spp > 0 and resume.spp_total > 0:
                spp_total = resume.spp_total
            done, prior_seconds = resume.spp, resume.render_seconds
            totals += resume.counters
        q = self.device.queue
        st = self.stats
        st.spp, st.passes, st.halt, st.noise, st.resumed_spp = done, 0, "", None, done
        st.rays = 0
        if done < target:
            st.compile_seconds += self.warm_up()
        self._reset()
        if resume is not None and done > 0:
            cl.enqueue_copy(q, self.accum, np.ascontiguousarray(resume.sums, np.float32))
            cl.enqueue_copy(q, self.accum_comp, np.ascontiguousarray(resume.comps, np.float32))
        session_rays = 0
        per_pass, passes = 1, 0
        sec_per_spp: float | None = None
        noise_value: float | None = None
        noise_cost, noise_at = 0.0, -math.inf
        if noise is not None and done >= 2:  # a resumed film may already be quiet enough
            noise_value = noise_estimate(*self._read_film(), done)
        start = last_checkpoint = time.perf_counter()

        def state() -> FilmState:
            sums, comps = self._read_film()
            seconds = prior_seconds + time.perf_counter() - start
            return FilmState(sums, comps, done, seed, jitter, totals.copy(), seconds, spp_total)

        halt = ""
        while True:
            now = time.perf_counter()
            elapsed = prior_seconds + now - start
            if done >= target:
                halt = HALT_SPP
                break
            if noise is not None and noise_value is not None and done >= MIN_NOISE_SPP and noise_value <= noise:
                halt = HALT_NOISE
                break
            if time_limit is not None and elapsed >= time_limit:
                halt = HALT_TIME
                break
            if stop is not None and stop():
                halt = HALT_INTERRUPTED
                break
            count = min(per_pass, target - done)
            if time_limit is not None and sec_per_spp is not None:
                fit = int((time_limit - elapsed) / sec_per_spp + 0.5)  # end near the limit, not past it
                if fit < 1:
                    halt = HALT_TIME
                    break
                count = min(count, fit)
            if noise is not None and noise_value is not None and noise_value > noise:
                # Error ~ 1/sqrt(spp): aim at the spp that should reach the target, growing at
                # least 1/8 per pass so the estimate's own noise cannot make passes tiny.
                needed = math.ceil(done * (noise_value / noise) ** 2)
                count = min(count, max(needed - done, done // 8, 1))
            t0 = time.perf_counter()
            counters = self._counted_pass(done, count, seed, jitter, spp_total)
            dt = time.perf_counter() - t0
            totals += counters
            session_rays += int(counters[0])
            done += count
            passes += 1
            # Size the next launch from this one's time per spp: about PASS_SECONDS, at most 4x.
            sec_per_spp = max(dt, 1e-6) / count
            per_pass = max(1, min(4 * count, int(PASS_SECONDS / sec_per_spp)))
            now = time.perf_counter()
            if noise is not None and done >= 2 and now - noise_at >= 10 * noise_cost:
                # Reading the film back costs time: at most ~10 % of the sampling time.
                sums, comps = self._read_film()
                noise_value = noise_estimate(sums, comps, done)
                noise_at = time.perf_counter()
                noise_cost = noise_at - now
            if checkpoint is not None and time.perf_counter() - last_checkpoint >= checkpoint_every:
                checkpoint(state())
                last_checkpoint = time.perf_counter()
            if callback is not None:
                session = time.perf_counter() - start
                rate = (done - st.resumed_spp) * self.n_pixels / session if session > 0 else 0.0
                callback(
                    Progress(
                        spp=done,
                        target=None if target == MAX_SPP else target,
                        elapsed=prior_seconds + session,
                        samples_per_second=rate,
                        noise=noise_value,
                        passes=passes,
                        pixels=self.n_pixels,
                        time_limit=time_limit,
                        noise_target=noise,
                    )
                )
        final = state()
        if checkpoint is not None and (passes > 0 or resume is None):
            checkpoint(final)
        elapsed = time.perf_counter() - start
        st.spp, st.render_seconds, st.passes, st.halt = done, elapsed, passes, halt
        st.noise = final.noise()
        st.rays = session_rays
        st.nonfinite, st.stack_overflows, st.medium_overflows = int(totals[1]), int(totals[2]), int(totals[3])
        return final.image(self.width, self.height)

    def render_range(self, start: int, count: int, seed: int, spp_total: int) -> tuple[np.ndarray, np.ndarray]:
        """Samples ``start .. start + count - 1`` of every pixel into a fresh film: their exact
        half-buffer sums ((2, n_pixels, 3) float64, even and odd sample indices) and the
        counters. Random numbers depend on (pixel, sample index, seed) only, so ranges rendered
        anywhere add up to the render of all of them (clrender/distributed.py). ``spp_total``
        is the whole render's spp (what stratified samplers spread their strata over)."""
        check_request(spp=spp_total, seed=seed)
        if not (start >= 0 and count >= 1 and start + count <= spp_total):
            raise ClrenderError(f"sample range {start}+{count} lies outside 0..{spp_total}")
        jitter = spp_total > 1 or getattr(self.method, "ALWAYS_JITTER", False)
        self.warm_up()
        self._reset()
        totals = np.zeros(4, np.int64)
        done = 0
        while done < count:
            step = min(count - done, RANGE_PASS_SPP)
            totals += self._counted_pass(start + done, step, seed, jitter, spp_total)
            done += step
        sums, comps = self._read_film()
        return sums[..., :3].astype(np.float64) - comps[..., :3], totals

    def film_state(self, spp: int) -> FilmState:
        """The film as it is now, holding ``spp`` samples per pixel (a progress callback passes
        its Progress.spp)."""
        sums, comps = self._read_film()
        return FilmState(sums, comps, spp, 0, True, np.zeros(4, np.int64))

    def snapshot(self, spp: int) -> np.ndarray:
        """The film as an image of ``spp`` samples per pixel: previews while render_progressive runs."""
        return self.film_state(spp).image(self.width, self.height)

    def _read_film(self) -> tuple[np.ndarray, np.ndarray]:
        """Both half-buffers' Kahan sums and compensations, each (2, n_pixels, 4) float32."""
        q = self.device.queue
        sums = np.empty((2, self.n_pixels, 4), np.float32)
        comps = np.empty_like(sums)
        cl.enqueue_copy(q, sums, self.accum)
        cl.enqueue_copy(q, comps, self.accum_comp)
        q.finish()
        return sums, comps

    def noise_estimate(self) -> float | None:
        """Relative noise of the film as it is now (see :mod:`clrender.progressive`)."""
        sums, comps = self._read_film()
        return noise_estimate(sums, comps, self.stats.spp)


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
        from .distributed import render as render_on_cluster

        spec = device.info.spec if isinstance(device, Device) else device
        return as_image(render_on_cluster(scene, client, method, spp, seed, max_depth=max_depth, device=spec)[0])
    return as_image(make_renderer(scene, method, max_depth=max_depth, device=device).render(spp, seed))


def make_renderer(scene: Scene, method: str | None = None, **options):
    """The renderer of any method: ``Renderer`` for the one-kernel image methods, the method
    module's own (``make_renderer``) where it orchestrates passes of its own (scanline, photon)."""
    module = methods.get(method or scene.settings.method)
    if hasattr(module, "make_renderer"):
        return module.make_renderer(scene, method, **options)
    return Renderer(scene, method, **options)
