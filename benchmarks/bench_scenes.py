"""Path tracing speed against Mitsuba 3 on a list of scenes, each read by both renderers from the
same Mitsuba XML file (clrender through clrender/mitsuba.py), interleaved in one process.

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 python benchmarks/bench_scenes.py \
        [--res 256] [--spp 64] [--repeats 3] [--variant llvm_ad_rgb] [SCENE.xml ...]

Default scenes: tests/data/mitsuba/*.xml. Per scene: the clrender kernel that ran, both
renderers' samples/s (median of ``--repeats`` renders of ``--spp`` after a warm-up render each),
their ratio, and the ratio of mean radiances (the two images' means at that spp). Prints the CPU
and its vector ISA with the table.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import clrender

DATA = Path(__file__).resolve().parent.parent / "tests" / "data" / "mitsuba"


def cpu() -> str:
    info = Path("/proc/cpuinfo").read_text()
    name = next((ln.split(":", 1)[1].strip() for ln in info.splitlines() if ln.startswith("model name")), "?")
    isa = "AVX-512" if " avx512f" in info else ("AVX2" if " avx2" in info else "no AVX2")
    return f"{name}, {isa}, {len([ln for ln in info.splitlines() if ln.startswith('processor')])} cores"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenes", nargs="*", type=Path)
    p.add_argument("--res", type=int, default=256)
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--variant", default="llvm_ad_rgb")
    args = p.parse_args()
    import mitsuba as mi

    mi.set_variant(args.variant)
    scenes = args.scenes or sorted(DATA.glob("*.xml"))
    print(
        f"{cpu()}; Mitsuba {mi.__version__} {args.variant}; {args.res}x{args.res}, {args.spp} spp, median of {args.repeats}"
    )
    print(
        f"{'scene':16s} {'clrender kernel':18s} {'clrender Ms/s':>13s} {'Mitsuba Ms/s':>12s} {'ratio':>6s} {'mean ratio':>10s}"
    )
    samples = args.spp * args.res * args.res
    for path in scenes:
        defines = {"res": str(args.res), "spp": str(args.spp)}
        ours = clrender.make_renderer(clrender.load(path, defines=defines), "path")
        theirs = mi.load_file(str(path), **defines)
        ours.render(spp=1)
        mi.render(theirs, spp=1)
        t_ours, t_theirs = [], []
        for seed in range(args.repeats):
            start = time.perf_counter()
            a = ours.render(spp=args.spp, seed=seed)
            t_ours.append(time.perf_counter() - start)
            start = time.perf_counter()
            b = np.array(mi.render(theirs, spp=args.spp, seed=seed))[..., :3]
            t_theirs.append(time.perf_counter() - start)
        r_ours, r_theirs = samples / statistics.median(t_ours), samples / statistics.median(t_theirs)
        print(
            f"{path.stem:16s} {ours.stats.kernel:18s} {r_ours / 1e6:13.3f} {r_theirs / 1e6:12.3f} "
            f"{r_ours / r_theirs:6.2f} {a.mean() / b.mean():10.4f}"
        )


if __name__ == "__main__":
    main()
