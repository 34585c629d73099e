"""OpenCL device selection: a GPU when there is one, else PoCL's CPU device."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import cache

import pyopencl as cl

from .errors import DeviceError


@dataclass(frozen=True)
class DeviceInfo:
    """One OpenCL device as the user sees it in ``clrender devices``."""

    spec: str  # "platform:device" indices, as PYOPENCL_CTX spells them
    platform: str
    name: str
    kind: str  # "gpu", "cpu" or "other"
    compute_units: int
    global_mem_mb: int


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
            )
            found.append((info, dev))
    return found


def list_devices() -> list[DeviceInfo]:
    """Every OpenCL device on this machine."""
    return [info for info, _ in _all_devices()]


def _pick(spec: str | None) -> tuple[DeviceInfo, cl.Device]:
    devices = _all_devices()
    if not devices:
        raise DeviceError("no OpenCL device found (install pyopencl[pocl] for the CPU device)")
    if spec is None:
        gpus = [d for d in devices if d[0].kind == "gpu"]
        return (gpus or devices)[0]
    wanted = spec.strip()
    by_kind = [d for d in devices if d[0].kind == wanted.lower()]
    if by_kind:
        return by_kind[0]
    for d in devices:
        if d[0].spec == wanted or (wanted.isdigit() and d[0].spec.split(":")[0] == wanted):
            return d
    for d in devices:
        if wanted.lower() in d[0].name.lower() or wanted.lower() in d[0].platform.lower():
            return d
    choices = ", ".join(f"{d[0].spec} ({d[0].name})" for d in devices)
    raise DeviceError(f"unknown device {spec!r}: choose gpu, cpu, or one of {choices}")


@dataclass
class Device:
    """A chosen device with its context and in-order queue, shared by every render."""

    info: DeviceInfo
    device: cl.Device
    context: cl.Context
    queue: cl.CommandQueue
    programs: dict = field(default_factory=dict)  # in-process program cache

    @property
    def is_cpu(self) -> bool:
        return self.info.kind == "cpu"

    @property
    def has_fp64(self) -> bool:
        return "cl_khr_fp64" in self.device.extensions

    def describe(self) -> str:
        return f"{self.info.name} [{self.info.platform}, {self.info.kind}, {self.info.spec}]"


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
    context = cl.Context([dev])
    queue = cl.CommandQueue(context)
    return Device(info, dev, context, queue)


def get_device(spec: str | None = None) -> Device:
    """The device named by ``spec``, else ``CLRENDER_DEVICE``, else ``PYOPENCL_CTX``, else auto.

    ``spec`` is ``gpu``, ``cpu``, ``P:D`` indices, or part of a device or platform name.
    """
    return _open(_resolve_spec(spec))
