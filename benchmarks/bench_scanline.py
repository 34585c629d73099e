"""Scanline rendering against ray tracing: time and error per scene, rasteriser throughput, and
what shadow maps cost at each resolution. Prints markdown tables.

    python benchmarks/bench_scanline.py [--width 384] [--triangles 200000] [--device D]

Times are wall-clock medians of repeated renders after a warm-up (kernels compiled, the camera
view binned, shadow maps rendered), on whatever OpenCL device is picked. Error is against the
Whitted render of the same scene at the same spp: mean |difference| / mean radiance, and the
share of pixels within 1 % (or 1e-3 absolute). Scanline differs from Whitted by design where it
approximates (shadow maps, environment maps instead of traced reflections, tessellated spheres);
hybrid should not differ at all.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pyopencl as cl

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bvh_build import make_mesh  # noqa: E402

import clrender  # noqa: E402
from clrender.device import get_device  # noqa: E402
from clrender.device_scene import flatten  # noqa: E402
from clrender.methods import make_renderer  # noqa: E402
from clrender.raster import RasterGeometry, camera_view  # noqa: E402
from clrender.scene import Camera, Material, Mesh, Scene, Settings  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SCENES = ["cornell_whitted", "textured_box", "shadow_map", "env_sphere", "checker_floor"]


def sized(scene: Scene, width: int) -> Scene:
    cam = scene.camera
    height = max(1, round(width * cam.height / cam.width))
    return dataclasses.replace(scene, camera=dataclasses.replace(cam, width=width, height=height))


def timed_render(renderer, repeats: int) -> tuple[np.ndarray, float]:
    renderer.render(1)  # warm-up: compile, bin, shadow maps
    times, img = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        img = renderer.render(1)
        times.append(time.perf_counter() - start)
    return img, statistics.median(times)


def error(img: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    diff = np.abs(img - ref).max(-1)
    close = diff <= np.maximum(0.01 * ref.max(-1), 1e-3)
    return float(np.abs(img - ref).mean() / max(ref.mean(), 1e-12)), float(close.mean())


def scenes_table(width: int, device, repeats: int) -> None:
    print(f"\n### Scanline and hybrid against Whitted ({width} px wide, 1 spp)\n")
    print(
        "| scene | triangles | whitted s | scanline s | speed-up | scanline error | within 1 % | hybrid s | hybrid error |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in SCENES:
        scene = sized(clrender.load(REPO / "scenes" / f"{name}.toml"), width)
        ref, t_w = timed_render(clrender.make_renderer(scene, "whitted", device=device), repeats)
        scan = make_renderer(scene, "scanline", device=device)
        img, t_s = timed_render(scan, repeats)
        hyb = make_renderer(scene, "hybrid", device=device)
        himg, t_h = timed_render(hyb, repeats)
        e, close = error(img, ref)
        eh, _ = error(himg, ref)
        print(
            f"| {name} | {scan.geometry.n_triangles} | {t_w:.3f} | {t_s:.3f} | {t_w / t_s:.1f}x | {e:.3f} | "
            f"{100 * close:.1f} % | {t_h:.3f} | {eh:.1e} |"
        )


def throughput_table(n_triangles: int, device, repeats: int) -> None:
    verts, faces = make_mesh(n_triangles)
    grey = Material("grey", np.full(3, 0.5), np.zeros(3), 1.0, np.zeros(3), np.zeros(3), 1.5, np.zeros(3))
    print(f"\n### Rasteriser throughput ({len(faces)} triangles, bumpy sphere filling the view)\n")
    print("| image | setup + binning ms | raster ms | triangles set up | tile references | Mtriangles/s |")
    print("|---|---:|---:|---:|---:|---:|")
    for size in (256, 512, 1024):
        cam = Camera(np.array([0.0, 0.3, 3.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]), 45.0, size, size)
        mesh = Mesh(verts[faces].astype(np.float64), None, None, 0, "shapes[0]")
        scene = Scene("<bench>", cam, [grey], [], [], [mesh], [], Settings())
        geo = RasterGeometry(device, scene, flatten(scene), segments=32, exact_spheres=False)
        view = camera_view(cam, 1e-3)
        n = size * size
        gbuf = cl.Buffer(device.context, cl.mem_flags.READ_WRITE, n * 16)
        depth = cl.Buffer(device.context, cl.mem_flags.READ_WRITE, n * 4)
        binned = geo.bin(view)
        geo.raster(binned, gbuf=gbuf, depth=depth)
        device.queue.finish()
        t_bin, t_raster = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            binned = geo.bin(view)
            t_bin.append(time.perf_counter() - start)
            start = time.perf_counter()
            geo.raster(binned, gbuf=gbuf, depth=depth)
            device.queue.finish()
            t_raster.append(time.perf_counter() - start)
        tb, tr = statistics.median(t_bin), statistics.median(t_raster)
        rate = len(faces) / (tb + tr) / 1e6
        print(f"| {size}^2 | {1e3 * tb:.1f} | {1e3 * tr:.1f} | {binned.n_prims} | {binned.n_refs} | {rate:.2f} |")


def shadow_table(width: int, device) -> None:
    base = sized(clrender.load(REPO / "scenes" / "shadow_map.toml"), width)
    # The point light alone, no ambient light: shadowed pixels are black in both renders.
    scene = dataclasses.replace(
        base, lights=base.lights[:1], settings=dataclasses.replace(base.settings, ambient=np.zeros(3))
    )
    ref = clrender.render(scene, method="whitted", max_depth=0, device=device)
    ref_shadow = ref.max(-1) <= 1e-7
    lit = ref.max(-1) > 1e-6
    print(f"\n### Shadow maps: one point light (a cube of 6 maps), {width} px image\n")
    print(
        "| map size | texels | render maps ms | frame ms | shadow IoU vs rays | acne at 0 bias | acne at default bias |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for size in (64, 128, 256, 512, 1024, 2048):
        opts = dataclasses.replace(scene.scanline, shadow_map_size=size, shadow_pcf=0)
        s = dataclasses.replace(scene, scanline=opts)
        r = make_renderer(s, "scanline", device=device)
        r.prepare_views()  # bins the camera view and renders the maps
        maps_ms = 1e3 * r.shadow_maps.seconds
        img, t = timed_render(r, 3)
        mask = img.max(-1) <= 1e-7
        iou = (mask & ref_shadow).sum() / max((mask | ref_shadow).sum(), 1)
        acne = float((img.max(-1)[lit] < 0.5 * ref.max(-1)[lit]).mean())
        zero = dataclasses.replace(opts, shadow_bias=0.0, shadow_slope_bias=0.0)
        acne_img = make_renderer(dataclasses.replace(s, scanline=zero), "scanline", device=device).render(1)
        acne0 = float((acne_img.max(-1)[lit] < 0.5 * ref.max(-1)[lit]).mean())
        print(
            f"| {size} | {6 * size * size} | {maps_ms:.1f} | {1e3 * t:.1f} | {iou:.4f} | {100 * acne0:.1f} % | "
            f"{100 * acne:.2f} % |"
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--width", type=int, default=384)
    p.add_argument("--triangles", type=int, default=200_000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--device")
    args = p.parse_args()
    device = get_device(args.device)
    print(f"device: {device.describe()}")
    scenes_table(args.width, device, args.repeats)
    throughput_table(args.triangles, device, args.repeats)
    shadow_table(args.width, device)


if __name__ == "__main__":
    main()
