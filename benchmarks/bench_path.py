"""Path tracing on Mitsuba's Cornell box: samples/s and equal-time RMSE, with Mitsuba 3 in the
same run when it is installed (the `bench` extra).

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 python benchmarks/bench_path.py

The reference is a high-spp Mitsuba render of ../shared/peers/mitsuba_cornell.json (or, without
Mitsuba, a high-spp clrender render). Each renderer's equal-time image uses the spp it reaches in
`--budget` seconds.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import clrender
from clrender.render import Renderer

REPO = Path(__file__).resolve().parent.parent
PEER = REPO.parent / "shared" / "peers" / "mitsuba_cornell.json"


def mitsuba_scene(mi):
    """The peer JSON as a Mitsuba dict: drop '_' notes, build matrix transforms."""

    def convert(v):
        if isinstance(v, dict):
            if "matrix4x4" in v:
                return mi.ScalarTransform4f(v["matrix4x4"])
            return {k: convert(x) for k, x in v.items() if not k.startswith("_")}
        return v

    return mi.load_dict(convert(json.loads(PEER.read_text())))


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=4.0, help="seconds for the equal-time comparison")
    ap.add_argument("--reference-spp", type=int, default=8192)
    ap.add_argument("--device")
    args = ap.parse_args()
    scene = clrender.load(REPO / "scenes/cornell.toml")
    w, h = scene.camera.width, scene.camera.height
    r = Renderer(scene, "path", device=args.device)
    print(f"device: {r.device.describe()}  compile {r.stats.compile_seconds:.2f} s")
    r.render(spp=4)  # warm-up
    times = []
    for seed in range(3):
        t0 = time.perf_counter()
        r.render(spp=32, seed=seed)
        times.append(time.perf_counter() - t0)
    ours_rate = w * h * 32 / statistics.median(times)

    rows = []
    try:
        import mitsuba as mi

        mi.set_variant("llvm_ad_rgb")
    except (ImportError, AttributeError, ValueError) as err:
        mi = None
        print(f"Mitsuba not available ({err}); reference from clrender itself")
    if mi is not None:
        ms = mitsuba_scene(mi)
        mi.render(ms, spp=4)  # JIT warm-up
        mtimes = []
        for seed in range(3):
            t0 = time.perf_counter()
            np.array(mi.render(ms, spp=32, seed=seed))
            mtimes.append(time.perf_counter() - t0)
        mi_rate = w * h * 32 / statistics.median(mtimes)
        ref = np.array(mi.render(ms, spp=args.reference_spp, seed=12345))
        m_spp = max(1, int(mi_rate * args.budget / (w * h)))
        t0 = time.perf_counter()
        m_img = np.array(mi.render(ms, spp=m_spp, seed=7))
        m_time = time.perf_counter() - t0
        rows.append(("Mitsuba 3 llvm_ad_rgb", mi_rate, m_spp, m_time, rmse(m_img, ref)))
    else:
        ref = r.render(spp=args.reference_spp, seed=12345)
    o_spp = max(1, int(ours_rate * args.budget / (w * h)))
    t0 = time.perf_counter()
    o_img = r.render(spp=o_spp, seed=7)
    o_time = time.perf_counter() - t0
    rows.insert(0, ("clrender path", ours_rate, o_spp, o_time, rmse(o_img, ref)))
    converged = r.render(spp=1024, seed=99)
    print(f"\n256x256 Cornell box (scenes/cornell.toml), max_depth 8, reference {args.reference_spp} spp")
    print("| renderer | Msamples/s | spp in budget | seconds | RMSE vs reference |\n|---|---|---|---|---|")
    for name, rate, spp, secs, err in rows:
        print(f"| {name} | {rate / 1e6:.3f} | {spp} | {secs:.2f} | {err:.4f} |")
    if len(rows) == 2:
        print(
            f"\nspeed ratio clrender/Mitsuba: {rows[0][1] / rows[1][1]:.2f}; equal-time RMSE ratio: {rows[0][4] / rows[1][4]:.2f}"
        )
    print(
        f"mean radiance: clrender 1024 spp {converged.mean():.5f}, reference {ref.mean():.5f} "
        f"(RMSE of clrender 1024 spp vs reference {rmse(converged, ref):.4f})"
    )


if __name__ == "__main__":
    main()
