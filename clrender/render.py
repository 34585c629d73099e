"""The Renderer every method is: one scene on one device, the method's program, the film buffers
and the one progressive sample loop (spp, time, noise and stop halts, progress, checkpoints and
resume). A method (``clrender/methods/<m>.py``) is a subclass that names its kernel and
overrides the hooks it needs; this module knows no method by name and never imports
``clrender.methods``.

Hooks, in the order the loop calls them: ``prepare(seed)`` once per render (photon maps, shadow
maps, SPPM's state), ``launch(start, count, seed, jitter, spp_total)`` per pass (samples
``start .. start + count - 1`` of every pixel into the film), ``film_image(state)`` for the
image. ``unsupported`` maps a halt or feature ("noise", "checkpoint", "range") to why the method
cannot offer it; ``require`` refuses it in one line."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import pyopencl as cl

from .camera import camera_defines, camera_record
from .device import Device, check_memory, checked_buffer, get_device
from .device_scene import LOCAL_SIZE, DeviceScene, upload
from .errors import ClrenderError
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
from .scene import SAMPLERS, Scene, Settings
from .validate import check_request

PASS_SECONDS = 0.2  # target duration of one launch on a GPU: no watchdog trips, smooth progress
# On CPU devices (no watchdog) about a second: a launch ends with a core idle while the other
# finishes its last work-group, and with its lanes draining. 64 spp at 256 x 256, 0.2 against
# 1.0 s (AMD EPYC Zen 5, 16 lanes): matpreview 22 passes against 6, 0.96 of the time, mesh_diffuse
# 0.93, mesh_glass 0.90; the Cornell box, shapes and cornell_caustic even (4-7 passes either way).
CPU_PASS_SECONDS = 1.0
# Samples per launch of render_range: launches short enough that 32-bit device counters never
# overflow and a killed worker loses little.
RANGE_PASS_SPP = 16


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

    @property
    def photons(self) -> int | None:
        """Photons emitted by the last render (None: the method traces none)."""
        return None


@dataclass(frozen=True)
class ImageKernel:
    """The kernel a renderer runs per pass: its entry file, name, extra defines, how many
    pixels one work-item renders at once (its lanes), and the most such tiles, in a row, it
    works through (kernels/lanes.cl's pixel queue: Renderer.queue_tiles picks how many)."""

    entry: str
    name: str
    defines: Mapping[str, object] = field(default_factory=dict)
    pixels_per_item: int = 1
    pixel_tiles: int = 1

    @property
    def label(self) -> str:
        """The kernel's name, with its lanes where one work-item renders several pixels."""
        return self.name if self.pixels_per_item == 1 else f"{self.name}, {self.pixels_per_item} lanes"


# Work-items a work-group of a lane kernel holds (kernels of one pixel a work-item: LOCAL_SIZE).
LANE_GROUP = 4


def lane_items(width: int, height: int, lanes: int, tiles: int = 1) -> int:
    """Work-items of a film for kernels of `lanes` pixels each: one a pixel, else one a tile
    of kernels/lanes.cl's lane_tile_pixels (4 x 4 at 16 lanes, 4 x 2 at 8), or a run of
    `tiles` of them in the tiles' order (the pixel queue)."""
    if lanes == 1:
        return width * height
    tile_h = lanes // 4
    return -(-(-(-width // 4) * -(-height // tile_h)) // tiles)


def film_buffers(ctx: cl.Context, cam, settings) -> tuple[cl.Buffer, ...]:
    """The FILM_PARAMS buffers of kernels/film.cl: camera, world (background, ambient, the media
    around the camera: none until a method's eye-media kernel finds them), the two half-buffer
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


class Renderer:
    """One scene on one device with one method; render() may be called repeatedly. Subclasses
    (clrender/methods/) set the class attributes and override the hooks."""

    name: ClassVar[str] = ""  # the method's name (clrender.methods registers it)
    entry: ClassVar[str] = ""  # kernels/<file>.cl holding the image kernel
    kernel_name: ClassVar[str] = ""
    always_jitter: ClassVar[bool] = False  # every sample draws its own pixel position (and lens, time)
    eye_media_kernel: ClassVar[str | None] = None  # finds the media around the camera, once (kernels/media.cl)
    unsupported: ClassVar[Mapping[str, str]] = {}  # "noise" / "checkpoint" / "range" -> why not
    # More samples of one render converge to the method's limit (False: the photon maps of a
    # render are fixed, so clrender.compare averages renders with fresh photon passes instead).
    converges_in_one_render: ClassVar[bool] = True
    max_pass_samples: ClassVar[int | None] = None  # at most this many samples a pass (SPPM: 1 iteration)

    def __new__(cls, *args: object, **kwargs: object) -> Renderer:
        if not cls.name:
            raise ClrenderError(
                f"{cls.__name__} is the base of the methods' renderers: make one with "
                "clrender.make_renderer(scene, method)"
            )
        return super().__new__(cls)

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        """The method's -D defines for the scene's settings."""
        return {}

    def __init__(
        self,
        scene: Scene,
        *,
        max_depth: int | None = None,
        device: Device | str | None = None,
        device_scene: DeviceScene | None = None,
    ) -> None:
        self.device = device if isinstance(device, Device) else get_device(device)
        check_request(max_depth=max_depth)
        settings = scene.settings
        if max_depth is not None:
            settings = dataclasses.replace(settings, max_depth=max_depth)
        self.method_name = self.name
        self.scene = scene
        self.settings = settings
        self.dscene = device_scene or upload(self.device, scene)
        self.image_kernel = self.choose_kernel()
        self.entry = self.image_kernel.entry
        defines = {
            **self.dscene.defines,
            **camera_defines(scene.camera),
            **self.defines(settings),
            **self.image_kernel.defines,
        }
        self.program: Program = build(self.device, [self.entry], defines)
        self.kernel = self.program.kernel(self.image_kernel.name)
        ctx = self.device.context
        cam = scene.camera
        self.width, self.height = cam.width, cam.height
        self.n_pixels = cam.width * cam.height
        self.camera_buf, self.world_buf, self.accum, self.accum_comp, self.counters = film_buffers(ctx, cam, settings)
        kernel = self.image_kernel
        self.pixel_tiles = self.queue_tiles()
        self.work_items = lane_items(cam.width, cam.height, kernel.pixels_per_item, self.pixel_tiles)
        # Work-groups of LOCAL_SIZE pixels, or of LANE_GROUP work-items where a work-item renders
        # lanes, whatever the film or queue length: PoCL compiles a kernel again for every new
        # local size. (Lane kernels at 64 items a group left small films to one core: a 32 x 32
        # Whitted film at 16 lanes was one work-group; at 4 items, 0.58 of the time.)
        self.local_size = (LOCAL_SIZE if kernel.pixels_per_item == 1 else LANE_GROUP,)
        self.global_size = (-(-self.work_items // self.local_size[0]) * self.local_size[0],)
        self._warm = False
        self.stats = self.new_stats()
        self.stats.compile_seconds = self.program.build_seconds
        self.stats.bvh_seconds = self.dscene.arrays.build_seconds
        self._find_eye_media()

    # ------------------------------------------------------------------ what a method overrides

    def choose_kernel(self) -> ImageKernel:
        """The image kernel for this scene and device: the method's general one (a method may
        have a faster one for some scenes)."""
        return ImageKernel(self.entry, self.kernel_name)

    def new_stats(self) -> RenderStats:
        return RenderStats(self.method_name, self.device.describe(), kernel=self.image_kernel.label)

    def queue_tiles(self) -> int:
        """Tiles of lanes a work-item works through on this film (the image kernel's most)."""
        return self.image_kernel.pixel_tiles

    def image_args(self) -> list:
        """The image kernel's arguments after FILM_PARAMS."""
        return []

    def prepare(self, seed: int) -> None:
        """Work each render needs before its first pass (a photon pass, shadow maps)."""

    def launch(self, start: int, count: int, seed: int, jitter: bool, spp_total: int) -> None:
        """Enqueue samples start .. start + count - 1 of every pixel into the film."""
        self.enqueue_image(start, count, seed, jitter, spp_total)

    def enqueue_image(self, start: int, count: int, seed: int, jitter: bool, spp_total: int) -> None:
        """One launch of the image kernel over the film, on the renderer's work-groups."""
        args = self.film_args(start, count, seed, jitter, spp_total)
        self.kernel.set_args(*self.dscene.args, *args, *self.image_args())
        cl.enqueue_nd_range_kernel(self.device.queue, self.kernel, self.global_size, self.local_size)

    def film_image(self, state: FilmState) -> np.ndarray:
        """H x W x 3 float32 radiance of a film state."""
        return state.image(self.width, self.height)

    def summary(self) -> str:
        """One line for the CLI on the method's own passes ("" if none)."""
        return ""

    def extra_rays(self) -> int:
        """Rays of the last render traced outside the film's counters (photon passes)."""
        return 0

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Per-pixel state beyond the film that a checkpoint must hold (SPPM's)."""
        return {}

    def restore_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Loads state_arrays() of a checkpoint back onto the device."""

    # ------------------------------------------------------------------ shared machinery

    @classmethod
    def require(cls, feature: str) -> None:
        """One-line ClrenderError if the method cannot offer ``feature``."""
        if feature in cls.unsupported:
            raise ClrenderError(f"{cls.name}: {cls.unsupported[feature]}")

    def film_args(self, start: int, count: int, seed: int, jitter: bool, spp_total: int) -> list:
        """The FILM_PARAMS arguments (kernels/film.cl). The film's sampler -1 puts every sample
        at the pixel centre."""
        sampler = SAMPLERS.index(self.settings.sampler) if jitter else -1
        return [
            self.camera_buf,
            self.world_buf,
            np.int32(self.width),
            np.int32(self.height),
            np.uint32(start),
            np.uint32(count),
            np.uint32(seed),
            np.int32(sampler),
            np.uint32(max(spp_total, 1)),
            self.accum,
            self.accum_comp,
            self.counters,
        ]

    def _find_eye_media(self) -> None:
        """Methods that track nested media (whitted, distributed, hybrid) start camera rays in
        the media around the eye: found once here by one work-item (kernels/media.cl) rather
        than by every pixel. Only scenes with transmitting materials have media."""
        if self.eye_media_kernel is None or not self.dscene.defines.get("HAS_REFRACTION"):
            return
        start = time.perf_counter()
        kernel = self.program.kernel(self.eye_media_kernel)
        kernel.set_args(*self.dscene.args, self.camera_buf, self.world_buf)
        cl.enqueue_nd_range_kernel(self.device.queue, kernel, (1,), (1,))
        self.device.queue.finish()
        self.stats.compile_seconds += time.perf_counter() - start  # mostly its first-launch build

    def _counted_pass(self, start: int, count: int, seed: int, jitter: bool, spp_total: int) -> np.ndarray:
        """One launch, waited for; returns its counters (rays, non-finite, overflows), which
        are reset each pass so 32-bit device counts never overflow."""
        q = self.device.queue
        counters = np.zeros(4, np.int32)
        self.launch(start, count, seed, jitter, spp_total)
        cl.enqueue_copy(q, counters, self.counters)
        cl.enqueue_fill_buffer(q, self.counters, np.zeros(1, np.int32), 0, 16)
        q.finish()
        return counters

    def pass_seconds(self) -> float:
        """About how long one launch of render_progressive takes: PASS_SECONDS on GPUs,
        CPU_PASS_SECONDS on CPU devices."""
        return CPU_PASS_SECONDS if self.device.is_cpu else PASS_SECONDS

    def warm_up(self) -> float:
        """First launches compile for the pinned local size on PoCL; keep them out of timings.
        Returns the seconds it took (0 once warm)."""
        if self._warm:
            return 0.0
        start = time.perf_counter()
        with build_notice(f"compiling {self.stats.kernel} for its work-group size (first launch)"):
            self.warm_launches()
            self.device.queue.finish()
        self._warm = True
        return time.perf_counter() - start

    def warm_launches(self) -> None:
        """What warm_up runs: one pass of one centre sample."""
        self._reset()
        self.launch(0, 1, 0, False, 1)

    def _reset(self) -> None:
        q = self.device.queue
        zero = np.zeros(1, np.float32)
        cl.enqueue_fill_buffer(q, self.accum, zero, 0, 2 * self.n_pixels * 16)
        cl.enqueue_fill_buffer(q, self.accum_comp, zero, 0, 2 * self.n_pixels * 16)
        cl.enqueue_fill_buffer(q, self.counters, np.zeros(1, np.int32), 0, 16)

    def reset_stats(self) -> None:
        """Per-render counts back to zero at the start of a render."""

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
        """Sample passes of k spp each, k adapted so a launch takes about pass_seconds() (with
        checkpoints, at most ``checkpoint_every``, never under PASS_SECONDS), until
        the first halt condition holds: ``spp`` samples per pixel in all, ``time_limit``
        seconds (over all sessions of a resumed render, each render's prepare() included),
        relative noise estimate (see :mod:`clrender.progressive`) at most ``noise`` (checked
        from MIN_NOISE_SPP on), or ``stop()`` true (checked between passes). With none of spp,
        time_limit and noise given the scene's spp is the target; with only time_limit or
        noise there is no spp limit.

        ``callback(Progress)`` after each pass; ``resume`` continues from a film state (its seed
        must match; its samples count towards ``spp``); ``checkpoint(FilmState)`` every
        ``checkpoint_every`` seconds and once at the end. Returns H x W x 3 float32 linear
        radiance of the samples done; ``stats.halt`` says which condition stopped it."""
        check_request(spp=spp, seed=seed, time_limit=time_limit, noise=noise)
        if noise is not None:
            self.require("noise")
        if resume is not None or checkpoint is not None:
            self.require("checkpoint")
        if not spp:  # None (or 0, as before): the scene's spp unless another halt is given
            spp = MAX_SPP if (time_limit is not None or noise is not None) else self.settings.spp
        if spp < 1:
            raise ClrenderError(f"spp must be positive, got {spp}")
        target = min(spp, MAX_SPP)
        seed = self.settings.seed if seed is None else seed
        jitter = target > 1 or self.always_jitter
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
        warm_seconds = self.warm_up() if done < target else 0.0
        st = self.stats  # (a photon method's warm-up starts its stats afresh)
        st.compile_seconds += warm_seconds
        st.spp, st.passes, st.halt, st.noise, st.resumed_spp = done, 0, "", None, done
        st.rays = 0
        self.reset_stats()
        start = last_checkpoint = time.perf_counter()
        self._reset()
        self.prepare(seed)
        if resume is not None and done > 0:
            cl.enqueue_copy(q, self.accum, np.ascontiguousarray(resume.sums, np.float32))
            cl.enqueue_copy(q, self.accum_comp, np.ascontiguousarray(resume.comps, np.float32))
            self.restore_arrays(resume.arrays)
        session_rays = 0
        per_pass, passes = 1, 0
        pass_seconds = self.pass_seconds()
        if checkpoint is not None:  # checkpoints come between passes: keep to their interval
            pass_seconds = min(pass_seconds, max(checkpoint_every, PASS_SECONDS))
        sec_per_spp: float | None = None
        noise_value: float | None = None
        noise_cost, noise_at = 0.0, -math.inf
        if noise is not None and done >= 2:  # a resumed film may already be quiet enough
            noise_value = noise_estimate(*self._read_film(), done)

        def state() -> FilmState:
            sums, comps = self._read_film()
            seconds = prior_seconds + time.perf_counter() - start
            return FilmState(
                sums, comps, done, seed, jitter, totals.copy(), seconds, spp_total, arrays=self.state_arrays()
            )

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
            if time_limit is not None and elapsed >= time_limit and done > 0:
                halt = HALT_TIME
                break
            if stop is not None and stop():
                halt = HALT_INTERRUPTED
                break
            count = min(per_pass, target - done, self.max_pass_samples or per_pass)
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
            # Size the next launch from this one's time per spp: about pass_seconds, at most 4x.
            sec_per_spp = max(dt, 1e-6) / count
            per_pass = max(1, min(4 * count, int(pass_seconds / sec_per_spp)))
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
        st.noise = None if "noise" in self.unsupported else final.noise()
        st.rays = session_rays + self.extra_rays()
        st.nonfinite, st.stack_overflows, st.medium_overflows = int(totals[1]), int(totals[2]), int(totals[3])
        return self.film_image(final)

    def render_range(self, start: int, count: int, seed: int, spp_total: int) -> tuple[np.ndarray, np.ndarray]:
        """Samples ``start .. start + count - 1`` of every pixel into a fresh film: their exact
        half-buffer sums ((2, n_pixels, 3) float64, even and odd sample indices) and the
        counters. Random numbers depend on (pixel, sample index, seed) only, so ranges rendered
        anywhere add up to the render of all of them (clrender/distributed.py). ``spp_total``
        is the whole render's spp (what stratified samplers spread their strata over)."""
        self.require("range")
        check_request(spp=spp_total, seed=seed)
        if not (start >= 0 and count >= 1 and start + count <= spp_total):
            raise ClrenderError(f"sample range {start}+{count} lies outside 0..{spp_total}")
        jitter = spp_total > 1 or self.always_jitter
        self.warm_up()
        self.reset_stats()
        self._reset()
        self.prepare(seed)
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
        return self.film_image(self.film_state(spp))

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


LANE_WIDTHS = (1, 8, 16)  # kernels/lanes.cl


class LaneRenderer(Renderer):
    """A method whose image kernel runs on the lane core (kernels/lanes.cl, packet.cl): ``lanes``
    pixels per work-item, 1, 8 or 16; by default 1 on GPUs and the CPU's vector width
    (Device.lanes) on CPU devices. Every width renders the same image."""

    def __init__(self, scene, *, lanes: int | None = None, **options) -> None:
        if lanes is not None and lanes not in LANE_WIDTHS:
            raise ValueError(f"{self.name}: lanes must be one of {', '.join(map(str, LANE_WIDTHS))}, not {lanes}")
        self.requested_lanes = lanes
        super().__init__(scene, **options)

    def lane_width(self, *, one_if_moving: bool = False) -> int:
        """The lanes asked for, else the device's width; with `one_if_moving`, one where shapes
        move (packets trace such scenes ray by ray: kernels/packet.cl), unless asked."""
        if self.requested_lanes is not None:
            return self.requested_lanes
        if one_if_moving and self.dscene.defines.get("HAS_MOTION"):
            return 1
        return self.device.lanes

    def choose_kernel(self) -> ImageKernel:
        """The method's image kernel at the lane width, one lane where shapes move (16 lanes
        were 1.05x the time on scenes/distributed.toml, whose sphere moves, for Whitted)."""
        lanes = self.lane_width(one_if_moving=True)
        return ImageKernel(self.entry, self.kernel_name, self.lane_defines(lanes), lanes)

    @staticmethod
    def lane_defines(lanes: int) -> dict[str, object]:
        """What a kernel of `lanes` lanes is compiled with: LANES, and the packets' width."""
        return {"LANES": lanes, "RAY_PACKET": lanes} if lanes > 1 else {"LANES": 1}
