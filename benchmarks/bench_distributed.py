"""Dask scaling on this machine: one process against local clusters of 1 and 2 workers.

    python benchmarks/bench_distributed.py [--spp 256] [--size 256] [--repeats 3]

Path tracing scenes/cornell.toml. Each row is the median wall time of ``--repeats`` renders,
interleaved; cluster rows include shipping the scene and merging the ranges, not starting the
cluster or the workers' first kernel build (one warm-up render each). On a 2-core machine two
workers share the cores PoCL already spreads one render over, so the row says what the
machinery costs rather than what a cluster of machines gains.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import time
from pathlib import Path

import clrender
from clrender import distributed as dist

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spp", type=int, default=256)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    from distributed import Client, LocalCluster

    scene = clrender.load(REPO / "scenes/cornell.toml")
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=args.size, height=args.size))
    renderer = clrender.make_renderer(scene, "path")
    renderer.render(spp=1)
    clusters = {
        n: LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None) for n in (1, 2)
    }
    clients = {n: Client(c) for n, c in clusters.items()}
    for c in clients.values():
        dist.render(scene, c, "path", 4, 0)  # each worker builds its kernels once
    times: dict[str, list[float]] = {"one process": [], "1 worker": [], "2 workers": []}
    for seed in range(args.repeats):
        t = time.perf_counter()
        renderer.render(spp=args.spp, seed=seed)
        times["one process"].append(time.perf_counter() - t)
        for n, c in clients.items():
            t = time.perf_counter()
            dist.render(scene, c, "path", args.spp, seed)
            times[f"{n} worker{'s' if n > 1 else ''}"].append(time.perf_counter() - t)
    for c in clients.values():
        c.close()
    for c in clusters.values():
        c.close()
    info = Path("/proc/cpuinfo").read_text()
    cpu = next((ln.split(":", 1)[1].strip() for ln in info.splitlines() if ln.startswith("model name")), "?")
    isa = "avx512f" if " avx512f" in info else ("avx2" if " avx2" in info else "no avx2")
    print(f"{cpu} ({platform.machine()}, {isa}), {args.size}x{args.size} Cornell box, path, {args.spp} spp")
    base = statistics.median(times["one process"])
    samples = args.spp * args.size * args.size
    print(f"{'how':14s} {'seconds':>8s} {'Msamples/s':>11s} {'vs one process':>15s}")
    for name, ts in times.items():
        m = statistics.median(ts)
        print(f"{name:14s} {m:8.3f} {samples / m / 1e6:11.3f} {base / m:15.2f}")


if __name__ == "__main__":
    main()
