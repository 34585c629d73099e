"""The path tracer at each lane width on this CPU: samples/s of 1, 8 and 16 lanes per work-item on
bench_path.py's scenes, interleaved in one process, so the width clrender picks
(clrender/device.py cpu_lanes, Device.lanes) can be checked on each kind of CPU.

    python benchmarks/bench_lanes.py [--res 256] [--spp 32] [--repeats 3] [--widths 1,8,16] [--scenes a,b,...]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_path import DATA, DOCS, SCENES, scene_file  # noqa: E402
from bench_scenes import cpu  # noqa: E402

import clrender  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--res", type=int, default=256)
    p.add_argument("--spp", type=int, default=32)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--widths", default="1,8,16")
    p.add_argument("--scenes", default=",".join(SCENES))
    args = p.parse_args()
    widths = [int(w) for w in args.widths.split(",")]
    device = clrender.get_device()
    print(f"{cpu()}; {device.describe()}; clrender picks {device.lanes} lanes here")
    print(f"{args.res}x{args.res}, {args.spp} spp, median of {args.repeats} interleaved renders\n")
    head = " | ".join(f"{w} lanes Ms/s" for w in widths)
    ratios = "".join(f" {w}/{widths[0]} |" for w in widths[1:])
    print(f"| scene | {head} |{ratios}\n|{'---|' * (2 * len(widths))}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes.split(","):
            path = scene_file(name, Path(tmp), args.res)
            defines = {"res": str(args.res), "spp": str(args.spp)}
            allow = [Path(tmp) / "d" / "common", DOCS / "common", path.parent, DATA]
            scene = clrender.load(path, defines=defines, allow_paths=allow)
            renderers = [clrender.make_renderer(scene, "path", lanes=w) for w in widths]
            for r in renderers:
                r.render(spp=1)
            times: list[list[float]] = [[] for _ in widths]
            for seed in range(args.repeats):
                for r, t in zip(renderers, times, strict=True):
                    start = time.perf_counter()
                    r.render(spp=args.spp, seed=seed)
                    t.append(time.perf_counter() - start)
            pixels = renderers[0].width * renderers[0].height
            rates = [args.spp * pixels / statistics.median(t) / 1e6 for t in times]
            cells = " | ".join(f"{r:.3f}" for r in rates)
            rel = "".join(f" {r / rates[0]:.2f} |" for r in rates[1:])
            print(f"| {name} | {cells} |{rel}", flush=True)


if __name__ == "__main__":
    main()
