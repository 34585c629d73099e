"""Default device choice (clrender/device.py): discrete GPUs, then integrated, then CPUs;
simulators and untrusted runtimes only when named."""

from __future__ import annotations

from clrender.device import DeviceInfo, _simulated, default_rank, why_default


def info(spec, kind, name, platform, cus=8, unified=False):
    return DeviceInfo(
        spec=spec,
        platform=platform,
        name=name,
        kind=kind,
        compute_units=cus,
        global_mem_mb=1024,
        max_alloc_mb=256,
        unified_memory=unified,
        simulated=_simulated(platform, name, kind),
    )


def best(devices):
    ranked = [d for d in devices if default_rank(d) is not None]
    return min(ranked, key=default_rank) if ranked else None


OCLGRIND = info("0:0", "gpu", "Oclgrind Simulator", "Oclgrind", cus=1)
POCL = info("1:0", "cpu", "pthread-AMD EPYC", "Portable Computing Language", cus=2)
INTEL_CPU = info("2:0", "cpu", "Intel(R) Xeon(R)", "Intel(R) OpenCL", cus=16)
IGPU = info("3:0", "gpu", "Intel(R) UHD Graphics", "Intel(R) OpenCL Graphics", cus=24, unified=True)
DGPU = info("4:0", "gpu", "NVIDIA GeForce RTX 3060", "NVIDIA CUDA", cus=28)
BIG_DGPU = info("4:1", "gpu", "NVIDIA H100", "NVIDIA CUDA", cus=132)
LLVMPIPE = info("5:0", "gpu", "llvmpipe (LLVM 15.0.6, 256 bits)", "rusticl", cus=2)


def test_the_simulator_is_never_the_default():
    assert best([OCLGRIND, POCL]) is POCL
    assert best([OCLGRIND, LLVMPIPE, POCL]) is POCL
    assert best([OCLGRIND]) is None


def test_discrete_gpus_before_integrated_then_by_compute_units():
    assert best([POCL, IGPU, DGPU]) is DGPU
    assert best([IGPU, POCL]) is IGPU
    assert best([DGPU, BIG_DGPU, IGPU]) is BIG_DGPU
    assert "discrete" in why_default(DGPU) and "integrated" in why_default(IGPU)


def test_pocl_before_other_cpu_runtimes():
    assert INTEL_CPU.simulated  # Intel's CPU runtime miscompiles the path kernel: only when named
    assert best([INTEL_CPU, POCL]) is POCL
    assert not POCL.simulated and not DGPU.simulated and not IGPU.simulated
