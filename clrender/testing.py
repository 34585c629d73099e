"""A small harness for kernel-level tests: compile a test kernel that calls device functions
from ``kernels/*.cl`` and run it over numpy arrays."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pyopencl as cl

from .device import Device, get_device
from .program import build


@functools.cache
def unoptimised_device() -> Device:
    """The default device compiling without optimisation (-cl-opt-disable), in its context:
    for tests that only build, or whose scalar references need not be fast. The optimiser
    changes no bit (FP_CONTRACT off, no fast-math: tests/test_lanes.py checks it on rendered
    images), and a cold build takes about 1.5 s less (cornell_caustic's scalar path.cl: 2.6 ->
    1.6 s to build, 1.4 -> 0.9 s to its first image)."""
    return dataclasses.replace(get_device(), programs={}, extra_build_options=("-cl-opt-disable",))


def launch(
    device: Device, kernel: cl.Kernel, arrays: list[np.ndarray], n: int, *, leading: tuple = (), scalars: tuple = ()
) -> list[np.ndarray]:
    """Run ``kernel`` over ``n`` work-items with arguments ``leading`` (e.g. a device scene's
    buffers), one buffer per array (copied in, and back out afterwards), then ``scalars``."""
    ctx, q = device.context, device.queue
    host = [np.ascontiguousarray(a) for a in arrays]
    bufs = [cl.Buffer(ctx, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=a) for a in host]
    kernel.set_args(*leading, *bufs, *scalars)
    cl.enqueue_nd_range_kernel(q, kernel, (n,), None)
    for a, b in zip(host, bufs, strict=True):
        cl.enqueue_copy(q, a, b)
    q.finish()
    return host


def run_kernel(
    source: str,
    requires: list[str],
    kernel: str,
    arrays: list[np.ndarray],
    n: int,
    *,
    defines: dict[str, object] | None = None,
    device: Device | None = None,
    scalars: list | None = None,
) -> list[np.ndarray]:
    """Build ``requires`` + ``source``, launch ``kernel`` over ``n`` work-items with one buffer
    per array (arrays are copied in, and copied back out afterwards), return the arrays."""
    device = device or get_device()
    program = build(device, requires, defines or {}, extra_source=source)
    return launch(device, program.kernel(kernel), arrays, n, scalars=tuple(scalars or ()))


def float4(a: np.ndarray) -> np.ndarray:
    """(N,3) -> (N,4) float32 with w = 0, the layout of float3/float4 buffers."""
    out = np.zeros((len(a), 4), np.float32)
    out[:, :3] = a
    return out
