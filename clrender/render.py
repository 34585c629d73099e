"""Orchestrates image methods: uploads the scene, builds the specialised kernel and runs
sample passes into compensated accumulation buffers on the device."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from . import methods
from .camera import camera_record
from .device import Device, get_device
from .device_scene import DeviceScene, upload
from .program import Program, build
from .scene import Scene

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
    passes: int = 0

    @property
    def rays_per_second(self) -> float:
        return self.rays / self.render_seconds if self.render_seconds > 0 else 0.0


class Renderer:
    """One scene on one device with one method; render() may be called repeatedly."""

    def __init__(
        self,
        scene: Scene,
        method: str | None = None,
        *,
        max_depth: int | None = None,
        device: Device | str | None = None,
        device_scene: DeviceScene | None = None,
    ) -> None:
        self.device = device if isinstance(device, Device) else get_device(device)
        settings = scene.settings
        if max_depth is not None:
            settings = dataclasses.replace(settings, max_depth=max_depth)
        self.method_name = method or settings.method
        self.method = methods.get(self.method_name)
        self.scene = scene
        self.settings = settings
        self.dscene = device_scene or upload(self.device, scene)
        defines = {**self.dscene.defines, **self.method.defines(settings)}
        self.program: Program = build(self.device, [self.method.ENTRY], defines)
        self.kernel = self.program.kernel(self.method.KERNEL)
        ctx = self.device.context
        cam = scene.camera
        self.width, self.height = cam.width, cam.height
        self.n_pixels = cam.width * cam.height
        flags = cl.mem_flags
        self.camera_buf = cl.Buffer(ctx, flags.READ_ONLY | flags.COPY_HOST_PTR, hostbuf=camera_record(cam))
        world = np.zeros((2, 4), np.float32)
        world[0, :3] = settings.background
        world[1, :3] = settings.ambient
        self.world_buf = cl.Buffer(ctx, flags.READ_ONLY | flags.COPY_HOST_PTR, hostbuf=world)
        self.accum = cl.Buffer(ctx, flags.READ_WRITE, self.n_pixels * 16)
        self.accum_comp = cl.Buffer(ctx, flags.READ_WRITE, self.n_pixels * 16)
        self.counters = cl.Buffer(ctx, flags.READ_WRITE, 16)
        self.global_size = (-(-self.n_pixels // LOCAL_SIZE) * LOCAL_SIZE,)
        self.stats = RenderStats(self.method_name, self.device.describe())
        self.stats.compile_seconds = self.program.build_seconds
        self.stats.bvh_seconds = self.dscene.arrays.build_seconds

    def _launch(self, start: int, count: int, seed: int, jitter: bool) -> None:
        args = [
            *self.dscene.args,
            self.camera_buf,
            self.world_buf,
            np.int32(self.width),
            np.int32(self.height),
            np.uint32(start),
            np.uint32(count),
            np.uint32(seed),
            np.int32(jitter),
            self.accum,
            self.accum_comp,
            self.counters,
        ]
        self.kernel.set_args(*args)
        cl.enqueue_nd_range_kernel(self.device.queue, self.kernel, self.global_size, (LOCAL_SIZE,))

    def warm_up(self) -> float:
        """First launch compiles for the pinned local size on PoCL; keep it out of timings."""
        start = time.perf_counter()
        self._reset()
        self._launch(0, 1, 0, False)
        self.device.queue.finish()
        return time.perf_counter() - start

    def _reset(self) -> None:
        q = self.device.queue
        zero = np.zeros(1, np.float32)
        cl.enqueue_fill_buffer(q, self.accum, zero, 0, self.n_pixels * 16)
        cl.enqueue_fill_buffer(q, self.accum_comp, zero, 0, self.n_pixels * 16)
        cl.enqueue_fill_buffer(q, self.counters, np.zeros(1, np.int32), 0, 16)

    def render(
        self,
        spp: int | None = None,
        seed: int | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> np.ndarray:
        """Render spp samples per pixel; returns H x W x 3 float32 linear radiance."""
        spp = spp or self.settings.spp
        seed = self.settings.seed if seed is None else seed
        jitter = spp > 1
        self.stats.compile_seconds += self.warm_up()
        self._reset()
        q = self.device.queue
        counters = np.zeros(4, np.int32)
        totals = np.zeros(4, np.int64)
        done, per_pass, passes = 0, 1, 0
        start = time.perf_counter()
        while done < spp:
            count = min(per_pass, spp - done)
            t0 = time.perf_counter()
            self._launch(done, count, seed, jitter)
            # Counters are reset each pass so 32-bit device counts never overflow.
            cl.enqueue_copy(q, counters, self.counters)
            cl.enqueue_fill_buffer(q, self.counters, np.zeros(1, np.int32), 0, 16)
            q.finish()
            totals += counters
            dt = time.perf_counter() - t0
            done += count
            passes += 1
            per_pass = max(1, min(4 * per_pass, int(per_pass * PASS_SECONDS / max(dt, 1e-6))))
            if progress is not None:
                progress(done, spp)
        image = np.empty((self.n_pixels, 4), np.float32)
        cl.enqueue_copy(q, image, self.accum)
        q.finish()
        elapsed = time.perf_counter() - start
        st = self.stats
        st.spp, st.render_seconds, st.passes = spp, elapsed, passes
        st.rays, st.nonfinite, st.stack_overflows = int(totals[0]), int(totals[1]), int(totals[2])
        return (image[:, :3] / np.float32(spp)).reshape(self.height, self.width, 3)


def render(
    scene: Scene,
    method: str | None = None,
    spp: int | None = None,
    seed: int | None = None,
    *,
    max_depth: int | None = None,
    device: Device | str | None = None,
) -> np.ndarray:
    """Render a scene; returns an H x W x 3 float32 array of linear radiance."""
    return Renderer(scene, method, max_depth=max_depth, device=device).render(spp, seed)
