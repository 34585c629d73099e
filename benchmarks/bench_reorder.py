"""What reordering rays between bounces could give the path tracer (issue 12's "ray reordering
between bounces", the wavefront form of kernels/path.cl that no session built): the closest
hits of a real scene's secondary rays, traced in the order the path kernel holds them against
traced after a device radix sort by direction octant and origin Morton code.

    python benchmarks/bench_reorder.py [--scenes mesh_diffuse,matpreview] [--res 256,1024]

Per scene (bench_path.py's files) and film width: camera rays through pixel centres in 4x4
tiles (the path kernel's lanes: a work-item's 16 lanes are one tile), then three bounces of
cosine-distributed rays about each hit's geometric normal (numpy; every surface taken as
diffuse, which matpreview's rough plastic nearly is), dead rays dropped as the kernel's lanes
drop out. Each bounce is traced as the kernel holds it (its rays in the order of their pixels)
and sorted: keys of 3 octant bits over a 27-bit Morton code of the origin in the rays' bounds,
sorted on the device by the photon maps' radix sort (clrender.photon_map.GridBuilder). The
sort's time counts; computing the keys and gathering the rays into sorted order do not, nor
does the ray state a wavefront kernel would write and read between bounces: the gain printed
is an upper bound on what reordering could give these closest-hit queries. The four queries
of a bounce (two orders, two forms) are timed in interleaved rounds. Two totals per
film: every bounce sorted, and the first kept in path order (camera rays' hits are already
coherent there) with the later ones sorted. Medians of
--repeats launches; one ray per work-item ("single") and packets of the device's lanes.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyopencl as cl

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_path import scene_file  # noqa: E402
from bench_rays import bench_clrender, clrender_runs, interleaved_medians, primary_rays, tile_order  # noqa: E402
from bench_scenes import cpu  # noqa: E402

import clrender  # noqa: E402
from clrender.device_scene import flatten, upload  # noqa: E402
from clrender.photon_map import GridBuilder  # noqa: E402

BOUNCES = 3
MORTON_BITS = 9  # per axis, default: 27 bits of origin under 3 of octant, within the sort's 32


def morton3(q: np.ndarray, bits: int) -> np.ndarray:
    """Interleaved bits of three `bits`-bit unsigned columns."""
    out = np.zeros(len(q), np.uint32)
    for bit in range(bits):
        for axis in range(3):
            out |= ((q[:, axis] >> bit) & 1).astype(np.uint32) << np.uint32(3 * bit + axis)
    return out


def sort_keys(o: np.ndarray, d: np.ndarray, bits: int) -> np.ndarray:
    """Direction octant over the origin's Morton code of `bits` per axis in the rays' bounds."""
    lo, hi = o.min(0), o.max(0)
    cells = (1 << bits) - 1
    q = np.minimum((o - lo) / np.maximum(hi - lo, 1e-30) * (cells + 1), cells).astype(np.uint32)
    octant = (d[:, 0] < 0) * 1 + (d[:, 1] < 0) * 2 + (d[:, 2] < 0) * 4
    return (octant.astype(np.uint32) << np.uint32(3 * bits)) | morton3(q, bits)


def diffuse_bounce(tri_pos: np.ndarray, o: np.ndarray, d: np.ndarray, hits: np.ndarray, rng) -> tuple:
    """Cosine-distributed rays from the triangle hits of (o, d), on the side the ray came from."""
    prim = hits[:, 3].view(np.int32)
    keep = prim >= 0
    p = o[keep] + hits[keep, :1] * d[keep]
    tri = tri_pos[prim[keep]].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where((n * d[keep]).sum(1, keepdims=True) > 0, -n, n)
    u1, u2 = rng.random(len(n)), rng.random(len(n))
    axis = np.where(np.abs(n[:, :1]) > 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    s = np.cross(n, axis)
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    t = np.cross(n, s)
    r, phi = np.sqrt(u1)[:, None], 2 * np.pi * u2[:, None]
    nd = r * np.cos(phi) * s + r * np.sin(phi) * t + np.sqrt(1 - u1)[:, None] * n
    # Off the surface by a margin far above float32's error at these distances (a benchmark's
    # rays, not the renderer's: kernels/optics.cl offsets by error bounds).
    return (p + 1e-4 * n).astype(np.float32), nd.astype(np.float32)


def device_sort_seconds(builder: GridBuilder, keys: np.ndarray, bits: int, repeats: int) -> float:
    """Median time of the device radix sort of (key, index) pairs, uploads excluded."""
    ctx, q = builder.device.context, builder.queue
    mf = cl.mem_flags
    times = []
    for _ in range(repeats + 1):
        kb = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=keys)
        vb = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=np.arange(len(keys), dtype=np.uint32))
        q.finish()
        start = time.perf_counter()
        builder.sort_pairs(kb, vb, len(keys), bits)
        q.finish()
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:])  # the first launch specialises the kernels


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", default="mesh_diffuse,matpreview")
    ap.add_argument("--res", default="256,1024", help="film widths (rays in flight: width x height)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--morton-bits", type=int, default=MORTON_BITS, choices=range(1, 10), help="per axis")
    ap.add_argument("--device")
    args = ap.parse_args()
    device = clrender.get_device(args.device)
    builder = GridBuilder(device)
    print(f"CPU: {cpu()}\ndevice: {device.describe()}\nkeys: 3 octant bits over {3 * args.morton_bits} of origin")
    print(
        "\n| scene | rays in flight | bounce | rays | path order Mrays/s single / packets | sorted single / packets"
        " | sort ms | gain (best sorted + sort vs best path order) |\n|---|---|---|---|---|---|---|---|"
    )
    folder = Path(tempfile.mkdtemp(prefix="bench_reorder_"))
    for name in args.scenes.split(","):
        for width in (int(w) for w in args.res.split(",")):
            path = scene_file(name, folder, width)
            scene = clrender.load(path, allow_paths=[str(folder)])
            height = width * 3 // 4 if name == "matpreview" else width
            scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=width, height=height))
            arrays = flatten(scene)
            dscene = upload(device, scene, arrays)
            o, d = primary_rays(scene)
            tiles = tile_order(width, height)
            rays = (o[tiles], d[tiles])
            rng = np.random.default_rng(1)
            hits = bench_clrender(device, dscene, {"camera": rays}, 1, packet=device.lanes)["camera"][1]
            before = after = later = 0.0  # later: bounce 1 kept in path order, the others sorted
            for bounce in range(1, BOUNCES + 1):
                rays = diffuse_bounce(arrays.tri_pos, *rays, hits, rng)
                keys = sort_keys(*rays, args.morton_bits)
                order = np.argsort(keys, kind="stable")
                sets = {"path": rays, "sorted": (rays[0][order], rays[1][order])}
                single, packets = clrender_runs(device, dscene, sets), clrender_runs(device, dscene, sets, device.lanes)
                hits = packets["path"][1]  # the next bounce starts from these
                runs = {
                    (form, k): r
                    for form, got in (("single", single), ("packets", packets))
                    for k, (r, _) in got.items()
                }
                seconds = interleaved_medians(runs, args.repeats)
                n = len(rays[0])
                sort_s = device_sort_seconds(builder, keys, 3 + 3 * args.morton_bits, args.repeats)
                best_path = min(seconds["single", "path"], seconds["packets", "path"])
                best_sorted = min(seconds["single", "sorted"], seconds["packets", "sorted"]) + sort_s
                before, after = before + best_path, after + best_sorted
                later += best_path if bounce == 1 else best_sorted
                mrays = {key: n / 1e6 / t for key, t in seconds.items()}
                print(
                    f"| {name} | {width}x{height} | {bounce} | {n:,}"
                    f" | {mrays['single', 'path']:.2f} / {mrays['packets', 'path']:.2f}"
                    f" | {mrays['single', 'sorted']:.2f} / {mrays['packets', 'sorted']:.2f} | {sort_s * 1e3:.1f}"
                    f" | {best_path / best_sorted:.2f} |"
                )
            print(f"| {name} | {width}x{height} | all {BOUNCES} | | | | | {before / after:.2f} |")
            print(f"| {name} | {width}x{height} | all, 2-{BOUNCES} sorted | | | | | {before / later:.2f} |")


if __name__ == "__main__":
    main()
