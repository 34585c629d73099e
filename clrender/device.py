"""OpenCL device selection.

By default: a discrete GPU, else an integrated one (more compute units first), else a CPU
device (PoCL first). Simulators and software rasterisers (Oclgrind, llvmpipe) and CPU runtimes
known to miscompile our kernels (Intel's, see BENCHMARKS.md) are used only when asked for by
name or index.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import cache

import pyopencl as cl

from .errors import DeviceError
from .pocl_target import cpu_flags, name_known_cpu, stored_cpu


@dataclass(frozen=True)
class DeviceInfo:
    """One OpenCL device as the user sees it in ``clrender devices``."""

    spec: str  # "platform:device" indices, as PYOPENCL_CTX spells them
    platform: str
    name: str
    kind: str  # "gpu", "cpu" or "other"
    compute_units: int
    global_mem_mb: int
    max_alloc_mb: int = 0  # CL_DEVICE_MAX_MEM_ALLOC_SIZE: the largest single buffer
    unified_memory: bool = False  # CL_DEVICE_HOST_UNIFIED_MEMORY: an integrated GPU shares the host's
    simulated: bool = False  # a simulator or software rasteriser: never picked by default


# Platforms and devices that only run when named: Oclgrind simulates a device (and reports a
# GPU), llvmpipe is Mesa's software rasteriser, and Intel's CPU runtime miscompiled the path
# kernel (pixel values shifted by their index) where PoCL was right.
_ONLY_WHEN_ASKED = ("oclgrind", "llvmpipe", "softpipe")


def _simulated(platform: str, name: str, kind: str) -> bool:
    text = f"{platform} {name}".lower()
    intel_cpu = kind == "cpu" and "intel" in platform.lower()
    return intel_cpu or any(word in text for word in _ONLY_WHEN_ASKED)


def _unified(device: cl.Device) -> bool:
    try:
        return bool(device.host_unified_memory)
    except (cl.Error, AttributeError):  # removed in OpenCL 2.0+ headers on some drivers
        return False


def _kind(device: cl.Device) -> str:
    if device.type & cl.device_type.GPU:
        return "gpu"
    if device.type & cl.device_type.CPU:
        return "cpu"
    return "other"


def _all_devices() -> list[tuple[DeviceInfo, cl.Device]]:
    try:
        platforms = cl.get_platforms()
    except cl.Error as err:  # no ICD loader entry at all
        raise DeviceError(f"no OpenCL platform found ({err})") from None
    found = []
    for pi, platform in enumerate(platforms):
        try:
            devices = platform.get_devices()
        except cl.Error:
            continue
        for di, dev in enumerate(devices):
            info = DeviceInfo(
                spec=f"{pi}:{di}",
                platform=platform.name.strip(),
                name=dev.name.strip(),
                kind=_kind(dev),
                compute_units=dev.max_compute_units,
                global_mem_mb=dev.global_mem_size // (1 << 20),
                max_alloc_mb=dev.max_mem_alloc_size // (1 << 20),
                unified_memory=_unified(dev),
                simulated=_simulated(platform.name, dev.name, _kind(dev)),
            )
            found.append((info, dev))
    return found


def list_devices() -> list[DeviceInfo]:
    """Every OpenCL device on this machine."""
    return [info for info, _ in _all_devices()]


def default_rank(info: DeviceInfo) -> tuple | None:
    """Sort key of a device for the default choice (smaller is better), None if never default."""
    if info.simulated or info.kind == "other":
        return None
    if info.kind == "gpu":
        return (0, info.unified_memory, -info.compute_units, info.spec)
    return (1, "portable computing language" not in info.platform.lower(), -info.compute_units, info.spec)


def why_default(info: DeviceInfo) -> str:
    """One phrase saying why the default choice fell on ``info``."""
    if info.kind == "gpu":
        kind = "integrated GPU" if info.unified_memory else "discrete GPU"
        return f"{kind} with the most compute units ({info.compute_units})"
    return f"no GPU device; CPU device with the most compute units ({info.compute_units})"


def _default(devices: list[tuple[DeviceInfo, cl.Device]]) -> tuple[DeviceInfo, cl.Device]:
    ranked = sorted((r, i) for i, (info, _) in enumerate(devices) if (r := default_rank(info)) is not None)
    if not ranked:
        names = ", ".join(f"{d[0].spec} ({d[0].name})" for d in devices)
        raise DeviceError(
            f"no OpenCL device to use by default (only {names}, used when named with --device); "
            "install pyopencl[pocl] for PoCL's CPU device"
        )
    return devices[ranked[0][1]]


def _pick(spec: str | None) -> tuple[DeviceInfo, cl.Device]:
    devices = _all_devices()
    if not devices:
        raise DeviceError(
            "no OpenCL device found: install your GPU vendor's OpenCL driver, or pip install pocl-binary-distribution for the CPU device"
        )
    if spec is None:
        return _default(devices)
    wanted = spec.strip()
    by_kind = [d for d in devices if d[0].kind == wanted.lower()]
    if by_kind:
        usable = [d for d in by_kind if default_rank(d[0]) is not None]
        return _default(usable) if usable else by_kind[0]
    for d in devices:
        if d[0].spec == wanted or (wanted.isdigit() and d[0].spec.split(":")[0] == wanted):
            return d
    for d in devices:
        if wanted.lower() in d[0].name.lower() or wanted.lower() in d[0].platform.lower():
            return d
    choices = ", ".join(f"{d[0].spec} ({d[0].name})" for d in devices)
    raise DeviceError(f"unknown device {spec!r}: choose gpu, cpu, or one of {choices}")


# LLVM 14's CPUs with AVX-512 (what PoCL 3.0 may be compiling for: pocl_target.stored_cpu).
AVX512_TARGETS = ("skylake-avx512", "cascadelake", "cooperlake", "cannonlake", "icelake-client",
                  "icelake-server", "tigerlake", "sapphirerapids", "knl", "knm", "x86-64-v4")  # fmt: skip


def _cpu_has_avx512() -> bool:
    return "avx512f" in cpu_flags()


def cpu_lanes(compiled_for: str | None = None) -> int:
    """Lanes per work-item of the lane-core kernels (kernels/lanes.cl) on this machine's CPU: 16
    with AVX-512 (PoCL then compiles float16 to one zmm register), else 8 (a ymm register on
    AVX2; float16 there splits in two). `compiled_for`, the CPU PoCL 3.0 compiles for where
    known: an AVX-512 host whose compiler targets a CPU without it (LLVM 14 calls AMD's Zen 4
    znver3) gets 8. Measured with benchmarks/bench_lanes.py: 16 lanes 1.02-1.26x the speed of 8
    on an AVX-512 AMD EPYC (Zen 5, compiled for skylake-avx512), two runs."""
    if not _cpu_has_avx512():
        return 8
    return 16 if compiled_for is None or compiled_for in AVX512_TARGETS else 8


@dataclass
class Device:
    """A chosen device with its context and in-order queue, shared by every render."""

    info: DeviceInfo
    device: cl.Device
    context: cl.Context
    queue: cl.CommandQueue
    programs: dict = field(default_factory=dict)  # in-process program cache
    # The CPU PoCL 3.0 was told to compile for where its LLVM 14 did not know the host's
    # (pocl_target.name_known_cpu), else None.
    target_cpu: str | None = None
    # Compiler options added to every build (clrender.testing.unoptimised_device: -cl-opt-disable
    # on a copy of the device that shares its context).
    extra_build_options: tuple[str, ...] = ()

    @property
    def lanes(self) -> int:
        """Lanes per work-item of the lane-core kernels: the CPU's vector width (cpu_lanes) on
        CPU devices, 1 on GPUs."""
        return cpu_lanes(stored_cpu(self.device)) if self.is_cpu else 1

    @property
    def is_cpu(self) -> bool:
        return self.info.kind == "cpu"

    @property
    def defines(self) -> dict[str, object]:
        """What every program built for this device is compiled with."""
        out: dict[str, object] = {}
        if self.is_cpu:  # kernels/builtins.cl: inline forms of the builtins PoCL calls out of line
            out["INLINE_BUILTINS"] = True
            out["FILM_STRIPES"] = 16  # kernels/film.cl film_order: every work-group samples the whole film
        if "oclgrind" in self.info.platform.lower():
            # Oclgrind's interpreter has no llvm.bitreverse.i32: kernels/sampling.cl shifts instead.
            out["NO_BITREVERSE_INTRINSIC"] = True
        if self.target_cpu:  # part of PoCL's cache key, which hashes the stored name "generic"
            out["POCL_TARGET_CPU_" + self.target_cpu.replace("-", "_").upper()] = True
        return out

    @property
    def build_options(self) -> list[str]:
        """Compiler options every program for this device gets besides the defines."""
        if "oclgrind" in self.info.platform.lower():
            # Oclgrind's optimiser leaves llvm.experimental.noalias.scope.decl calls behind when it
            # inlines some of kernels/bsdf.cl's helpers (seen: mf_reflect_pdf inside surface_eval), and
            # its interpreter then rejects the kernel. Measured: tests/test_oclgrind.py 47 -> 80 s.
            return ["-cl-opt-disable", *self.extra_build_options]
        return list(self.extra_build_options)

    @property
    def has_fp64(self) -> bool:
        return "cl_khr_fp64" in self.device.extensions

    def describe(self) -> str:
        cpu = f", compiled for {self.target_cpu}" if self.target_cpu else ""
        return f"{self.info.name} [{self.info.platform}, {self.info.kind}, {self.info.spec}{cpu}]"


def _resolve_spec(spec: str | None) -> str | None:
    if spec:
        return spec
    for var in ("CLRENDER_DEVICE", "PYOPENCL_CTX"):
        value = os.environ.get(var)
        if value:
            return value
    return None


@cache
def _open(spec: str | None) -> Device:
    info, dev = _pick(spec)
    target_cpu = name_known_cpu(dev)
    context = cl.Context([dev])
    queue = cl.CommandQueue(context)
    return Device(info, dev, context, queue, target_cpu=target_cpu)


def get_device(spec: str | None = None) -> Device:
    """The device named by ``spec``, else ``CLRENDER_DEVICE``, else ``PYOPENCL_CTX``, else auto.

    ``spec`` is ``gpu``, ``cpu``, ``P:D`` indices, or part of a device or platform name.
    """
    return _open(_resolve_spec(spec))


def _size_text(nbytes: int) -> str:
    for unit, shift in (("GiB", 30), ("MiB", 20), ("KiB", 10)):
        if nbytes >= 1 << shift:
            return f"{nbytes / (1 << shift):.1f} {unit}"
    return f"{nbytes} bytes"


def check_allocation(device: cl.Device, nbytes: int, what: str, hint: str = "lower the resolution") -> None:
    """Refuses, in one line, a buffer larger than the device allows for one allocation
    (CL_DEVICE_MAX_MEM_ALLOC_SIZE) or than its global memory: drivers answer such a request
    with an error at best, PoCL with a crash inside the kernel launch."""
    limit = min(device.max_mem_alloc_size, device.global_mem_size)
    if nbytes > limit:
        raise DeviceError(
            f"{what} needs {_size_text(nbytes)}; device '{device.name.strip()}' allows {_size_text(limit)} "
            f"per buffer: {hint}"
        )


HOST_COPIES = 3.5


def check_memory(device: cl.Device, nbytes: int, what: str, hint: str = "lower the resolution") -> None:
    """Refuses, in one line, buffers that together exceed the device's global memory. On a
    CPU device that memory is the host's, which also holds what is read back from them and
    the image computed from it: a 4096x4096 path-traced render with 1.07 GB of film peaked at
    3.39 GB resident, so shared memory must hold HOST_COPIES times the buffers."""
    shared = bool(device.type & cl.device_type.CPU)
    need = int(HOST_COPIES * nbytes) if shared else nbytes
    limit = device.global_mem_size
    if need > limit:
        also = " with its copies on the host" if shared else ""
        raise DeviceError(
            f"{what} needs {_size_text(need)}{also}; device '{device.name.strip()}' has {_size_text(limit)}: {hint}"
        )


def checked_buffer(
    ctx: cl.Context,
    flags,
    size: int = 0,
    hostbuf=None,
    *,
    what: str = "a device buffer",
    hint: str = "lower the resolution",
) -> cl.Buffer:
    """``cl.Buffer`` after :func:`check_allocation` on the context's device."""
    nbytes = int(hostbuf.nbytes) if hostbuf is not None else int(size)
    check_allocation(ctx.devices[0], nbytes, what, hint)
    if hostbuf is not None:
        return cl.Buffer(ctx, flags, hostbuf=hostbuf)
    return cl.Buffer(ctx, flags, nbytes)
