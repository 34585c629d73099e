"""Default device choice (clrender/device.py): discrete GPUs, then integrated, then CPUs;
simulators and untrusted runtimes only when named."""

from __future__ import annotations

import pytest

from clrender.device import DeviceInfo, _simulated, default_rank, get_device, why_default
from clrender.pocl_target import candidate_cpus, stored_cpu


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


# PoCL 3.0's LLVM 14 on CPUs it does not know (clrender/pocl_target.py).
AVX512_HOST = {"sse4_1", "ssse3", "avx", "avx2", "fma", "bmi2", "f16c", "movbe"} | {
    f"avx512{x}" for x in ("f", "bw", "cd", "dq", "vl")
}


def test_an_unknown_cpu_gets_the_newest_variant_its_flags_allow():
    assert candidate_cpus(AVX512_HOST)[:2] == ["skylake-avx512", "haswell"]
    assert candidate_cpus(AVX512_HOST - {"avx512bw"})[0] == "haswell"  # Xeon Phi style: no BW/VL
    assert candidate_cpus(AVX512_HOST - {f"avx512{x}" for x in ("f", "bw", "cd", "dq", "vl")})[0] == "haswell"
    assert candidate_cpus({"avx", "f16c", "sse4_1", "ssse3"})[0] == "ivybridge"
    assert candidate_cpus(set()) == ["x86-64"]


def test_the_device_in_use_compiles_for_a_cpu_llvm_knows():
    """On PoCL 3.0 the stored name is never "generic" once clrender opened the device (it is on
    AMD's Zen 5 before), and the kernels build."""
    dev = get_device()
    name = stored_cpu(dev.device)
    if name is None:
        pytest.skip(f"not PoCL 3.0 / LLVM 14: {dev.device.platform.version}")
    assert name != "generic"
    if dev.target_cpu:
        assert name == dev.target_cpu and f"POCL_TARGET_CPU_{name.replace('-', '_').upper()}" in dev.defines
