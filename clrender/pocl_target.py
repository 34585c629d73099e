"""PoCL 3.0 on CPUs newer than its LLVM 14: name a CPU it knows.

PoCL compiles every kernel for ``-target-cpu <host>``, the name LLVM's getHostCPUName gives the
host. LLVM 14 (the one inside the only PoCL wheel, pocl-binary-distribution 3.0) does not know
CPUs released after it, AMD's Zen 5 (CPU family 26) among them: it answers "generic", which its
own front end then refuses, so every build fails with "unknown target CPU 'generic'" (seen on a
2-core AMD EPYC, family 26, AVX-512, 2026-12-24: 539 of 1257 tests failed). PoCL 3.0 reads no
setting for the CPU name, and it calls its name function directly (no PLT to interpose), so the
one place left is the name it stored in its device record: this module points that at the
newest CPU of PoCL's own kernel-library variants whose instruction sets the host has (its avx512
variant is built for skylake-avx512, avx2 for haswell, and so on), then checks that a program
builds. It acts only on that wheel's CPU device (its exact version string) whose stored name
reads "generic", and only there reads the record, at the offset of that build (0x280).
"""

from __future__ import annotations

import ctypes
from functools import cache
from pathlib import Path

import pyopencl as cl

# PoCL 3.0's _cl_device_id keeps `char *llvm_cpu` here (pocl_init_default_device_infos stores
# pocl_get_llvm_cpu_name()'s answer at +0x280 in the x86-64 wheel's build).
_LLVM_CPU_OFFSET = 0x280

# PoCL's distro kernel-library variants, newest first, with the LLVM CPU each is built for and
# the /proc/cpuinfo flags it needs.
_VARIANTS = (
    ("skylake-avx512", {"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl", "avx2", "fma", "bmi2"}),
    ("haswell", {"avx2", "fma", "bmi2", "f16c", "movbe"}),
    ("ivybridge", {"avx", "f16c"}),
    ("sandybridge", {"avx"}),
    ("penryn", {"sse4_1"}),
    ("core2", {"ssse3"}),
    ("x86-64", set()),
)

_kept: list[ctypes.Array] = []  # the names PoCL's records point at live as long as the process


@cache
def cpu_flags() -> frozenset[str]:
    """The host CPU's flags, as /proc/cpuinfo lists them (empty where it cannot be read)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return frozenset()
    for line in text.splitlines():
        if line.startswith("flags"):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


def candidate_cpus(flags: frozenset[str] | set[str]) -> list[str]:
    """The LLVM CPU names of PoCL's kernel-library variants that ``flags`` allow, newest first."""
    return [name for name, needs in _VARIANTS if needs <= flags]


# The platform version of the pocl-binary-distribution 3.0 wheel, whose device record this
# module reads: other builds (other options, another LLVM) may lay the record out otherwise.
_WHEEL_VERSION = ("PoCL 3.0-rc2", "RELOC", "LLVM 14.0.6", "DISTRO")


def _is_affected(device: cl.Device) -> bool:
    version = device.platform.version
    return all(part in version for part in _WHEEL_VERSION) and bool(device.type & cl.device_type.CPU)


def _slot(device: cl.Device) -> ctypes.c_void_p:
    return ctypes.c_void_p.from_address(device.int_ptr + _LLVM_CPU_OFFSET)


def stored_cpu(device: cl.Device) -> str | None:
    """The CPU name PoCL 3.0 compiles ``device``'s programs for, None on other implementations."""
    if not _is_affected(device):
        return None
    address = _slot(device).value
    return ctypes.string_at(address).decode() if address else None


def _builds(device: cl.Device) -> bool:
    context = cl.Context([device])
    try:
        program = cl.Program(context, "__kernel void probe(__global float16* a) { a[0] = sqrt(a[1]); }").build()
        program.probe  # noqa: B018  (a variant PoCL cannot link leaves the program without its kernel)
    except (cl.Error, AttributeError):
        return False
    return True


def name_known_cpu(device: cl.Device) -> str | None:
    """Where PoCL 3.0 would compile for "generic", makes it compile for the newest CPU of its
    variants the host allows (the first that builds); returns that name, else None (nothing to
    do, or nothing built: the build error then reaches the user as before)."""
    if stored_cpu(device) != "generic":
        return None
    slot = _slot(device)
    original = slot.value
    for name in candidate_cpus(cpu_flags()):
        text = ctypes.create_string_buffer(name.encode())
        _kept.append(text)
        slot.value = ctypes.addressof(text)
        if _builds(device):
            return name
    slot.value = original
    return None
