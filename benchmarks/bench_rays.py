"""Ray throughput, BVH build, compile times and the default Whitted render, in one table.

    python benchmarks/bench_rays.py [--triangles 1000000] [--device D]

With the ``bench`` extra installed (embreex), the same rays also go through Embree (single
rays, rtcIntersect1, on as many threads as this process may use: embreex releases the GIL
but traces a batch on one thread), and with Mitsuba 3 (its LLVM variant: DRJIT_LIBLLVM_PATH)
through Embree as Mitsuba builds and calls it (RTC_BUILD_QUALITY_HIGH, 16-ray packets,
Mitsuba's thread pool); the ratios are printed. Numbers are medians over repeated launches,
timed in rounds that take every renderer's query once (the builds likewise), so that the host's
drift falls on all of them alike. Closest hits are measured one ray per work-item and, on CPU
devices, in packets of the device's lanes (trace_closest_packet), on camera rays in row order
and in 4x4 tiles (the order the lane kernels trace a film in; Embree gets the same order) and on
random rays.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pyopencl as cl

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bvh_build import make_mesh  # noqa: E402

import clrender  # noqa: E402
from clrender.device_scene import (
    LOCAL_SIZE,
    upload,  # noqa: E402
)
from clrender.methods import make_renderer  # noqa: E402
from clrender.program import build  # noqa: E402
from clrender.scene import Camera, Material, Mesh, Scene, Settings  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def mesh_scene(n_triangles: int) -> Scene:
    verts, faces = make_mesh(n_triangles)
    mat = Material("grey", np.full(3, 0.5), np.zeros(3), 1.0, np.zeros(3), np.zeros(3), 1.5, np.zeros(3))
    cam = Camera(np.array([0.0, 0.3, 3.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]), 45.0, 1024, 1024)
    mesh = Mesh(verts[faces].astype(np.float64), None, None, 0, "shapes[0]")
    return Scene("<bench>", cam, [mat], [], [], [mesh], [], Settings())


def primary_rays(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    from clrender.camera import camera_record

    rec = camera_record(scene.camera)
    w, h = scene.camera.width, scene.camera.height
    xs, ys = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d = rec["corner"][0, :3] + xs[..., None] * rec["du"][0, :3] + ys[..., None] * rec["dv"][0, :3]
    d = (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3).astype(np.float32)
    o = np.broadcast_to(rec["eye"][0, :3], d.shape).astype(np.float32)
    return o, d


def random_rays(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Origins scattered inside the mesh, directions uniform on the sphere: incoherent."""
    rng = np.random.default_rng(seed)
    o = (rng.uniform(-0.6, 0.6, (n, 3))).astype(np.float32)
    d = rng.standard_normal((n, 3))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    return o, d


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def interleaved_medians(runs: dict, repeats: int, settle: float = 0.0) -> dict:
    """Median seconds of each run, timed in rounds that take every run once, so that the host's
    drift (up to 1.6x within a session on these machines) falls on every renderer alike."""
    times = {key: [] for key in runs}
    for _ in range(repeats):
        for key, run in runs.items():
            time.sleep(settle)
            t0 = time.perf_counter()
            run()
            times[key].append(time.perf_counter() - t0)
    return {key: statistics.median(ts) for key, ts in times.items()}


def pad4(a: np.ndarray) -> np.ndarray:
    out = np.zeros((len(a), 4), np.float32)
    out[:, :3] = a
    return out


def tile_order(width: int, height: int, tile: int = 4) -> np.ndarray:
    """Row-major pixel indices in tile order: tile x tile blocks, blocks in rows (as the lane
    kernels walk a film: kernels/lanes.cl lane_tile_pixels)."""
    idx = np.arange(width * height).reshape(height // tile, tile, width // tile, tile)
    return idx.transpose(0, 2, 1, 3).ravel()


def clrender_runs(device, dscene, rays: dict, packet: int = 0) -> dict:
    """Per ray set, (run, hits): a launch of the closest-hit kernel, one ray per work-item or
    `packet` rays per work-item (trace_closest_packet: kernels/packet.cl), warmed up, and what it
    found (float32 (n, 4): kernels/trace_rays.cl)."""
    defines = {**dscene.defines, **({"RAY_PACKET": packet} if packet else {})}
    program = build(device, ["trace_rays.cl"], defines)
    ctx, q = device.context, device.queue
    out = {}
    for name, (o, d) in rays.items():
        # A kernel object of its own per ray set (Program.kernel caches one): the runs keep their
        # arguments while the rounds interleave them.
        kernel = cl.Kernel(program.program, "trace_closest_packet" if packet else "trace_closest")
        n = len(o)
        mf = cl.mem_flags
        ob = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pad4(o))
        db = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pad4(d))
        hb = cl.Buffer(ctx, mf.WRITE_ONLY, n * 16)
        kernel.set_args(*dscene.args, ob, db, np.int32(n), hb)
        items = -(-n // packet) if packet else n
        gsize = (-(-items // LOCAL_SIZE) * LOCAL_SIZE,)

        def run(kernel=kernel, gsize=gsize, buffers=(ob, db, hb)):  # (a released buffer would dangle)
            cl.enqueue_nd_range_kernel(q, kernel, gsize, (LOCAL_SIZE,))
            q.finish()

        run()  # warm-up: PoCL specialises on the first launch
        hits = np.empty((n, 4), np.float32)
        cl.enqueue_copy(q, hits, hb)
        q.finish()
        out[name] = (run, hits)
    return out


def bench_clrender(device, dscene, rays: dict, repeats: int, packet: int = 0) -> dict:
    """Per ray set, (Mrays/s, hits) of clrender_runs' launches, each timed on its own."""
    runs = clrender_runs(device, dscene, rays, packet)
    return {name: (len(rays[name][0]) / median_time(run, repeats) / 1e6, hits) for name, (run, hits) in runs.items()}


def embree_scene(verts: np.ndarray):
    """An embreex scene of the triangles and its build seconds (Embree builds on the first
    query), or (None, None) without embreex."""
    try:
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh
    except ImportError:
        return None, None
    t0 = time.perf_counter()
    escene = rtcs.EmbreeScene()
    TriangleMesh(escene, verts.astype(np.float32))
    escene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))
    return escene, time.perf_counter() - t0


def embree_runs(escene, rays: dict, pool, threads: int) -> dict:
    """Per ray set, (run, hit mask) of Embree's single rays through embreex, the batch cut into
    `threads` parts traced at once (one thread traces one call: measured on 2 cores, 2.2 Mrays/s
    on one thread, 4.3-4.7 on two; BENCHMARKS.md's ratios before 2026-12-24 were against one)."""
    out = {}
    for name, (o, d) in rays.items():
        parts = [slice(k * len(o) // threads, (k + 1) * len(o) // threads) for k in range(threads)]

        def run(o=o, d=d, parts=parts):
            return list(pool.map(lambda part: escene.run(o[part], d[part], output=1), parts))

        run()
        out[name] = (run, escene.run(o, d, output=1)["geomID"] >= 0)
    return out


def mitsuba_scene(verts: np.ndarray):
    """Mitsuba 3's scene (llvm_ad_rgb) of the triangles, whose Embree build is
    RTC_BUILD_QUALITY_HIGH, and its build seconds; (None, None) without Mitsuba's LLVM variant."""
    if not os.environ.get("DRJIT_LIBLLVM_PATH"):
        return None, None
    try:
        import mitsuba as mi

        mi.set_variant("llvm_ad_rgb")
    except (ImportError, AttributeError, ValueError):
        return None, None
    t0 = time.perf_counter()
    n = len(verts)
    mesh = mi.Mesh("bench", vertex_count=3 * n, face_count=n, has_vertex_normals=False, has_vertex_texcoords=False)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(verts.astype(np.float32).ravel())
    params["faces"] = mi.UInt32(np.arange(3 * n, dtype=np.uint32))
    params.update()
    scene = mi.load_dict({"type": "scene", "mesh": mesh})
    return scene, time.perf_counter() - t0


def mitsuba_runs(scene, rays: dict) -> dict:
    """Per ray set, (run, hit mask) of closest hits through Mitsuba's scene: Embree traced in
    16-ray packets (rtcIntersect16) on Mitsuba's threads. Each query ends in a sum of the hit
    distances, which forces it (a small cost on their side)."""
    import drjit as dr
    import mitsuba as mi

    out = {}
    for name, (o, d) in rays.items():
        ray = mi.Ray3f(
            mi.Point3f(*(mi.Float(o[:, k]) for k in range(3))), mi.Vector3f(*(mi.Float(d[:, k]) for k in range(3)))
        )
        dr.eval(ray)

        def run(ray=ray):
            # Only the sum is evaluated: asking for prim_index as well traced every ray twice
            # (2.3 Mrays/s instead of 4.5-4.7 on the incoherent rays, Zen 5).
            pi = scene.ray_intersect_preliminary(mi.Ray3f(ray.o + 0.0, ray.d), coherent=False)
            total = dr.sum(dr.select(pi.is_valid(), pi.t, 0.0))
            dr.eval(total)
            dr.sync_thread()

        run()
        run()  # the first runs compile Dr.Jit's kernels
        out[name] = (run, np.array(scene.ray_intersect_preliminary(ray, coherent=False).is_valid()))
    return out


def compile_times(device_spec: str | None) -> tuple[float, float]:
    """Whitted program for the default scene, in fresh processes with an empty PoCL cache, twice."""
    code = (
        "import clrender, time; from clrender.methods import make_renderer;"
        "s = clrender.load('scenes/cornell_whitted.toml');"
        f"r = make_renderer(s, 'whitted', device={device_spec!r}); print(r.program.build_seconds + r.warm_up())"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "POCL_CACHE_DIR": cache}
        runs = [
            float(subprocess.check_output([sys.executable, "-c", code], cwd=REPO, env=env, text=True).split()[-1])
            for _ in range(2)
        ]
        cached_files = sum(len(f) for _, _, f in os.walk(cache))
    return runs[0], runs[1], cached_files


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--triangles", type=int, default=1_000_000)
    ap.add_argument("--device")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--settle", type=float, default=0.0, help="seconds of sleep before each timed query")
    ap.add_argument("--node-width", type=int, choices=(4, 8), help="children per BVH node (default: upload's choice)")
    args = ap.parse_args()
    device = clrender.get_device(args.device)
    print(f"device: {device.describe()}")
    scene = mesh_scene(args.triangles)
    from clrender.device_scene import flatten

    builds = {"ours": [], "embree": [], "mitsuba": []}
    escene = mscene = None
    for _ in range(3):  # the three builds interleaved, as the queries below
        arrays = flatten(scene)
        builds["ours"].append(arrays.build_seconds)
        verts = arrays.tri_pos.reshape(-1, 3, 3)
        escene = None  # (one peer scene at a time in memory)
        escene, seconds = embree_scene(verts)
        builds["embree"].append(seconds)
        mscene = None
        mscene, seconds = mitsuba_scene(verts)
        builds["mitsuba"].append(seconds)
    dscene = upload(device, scene, arrays, bvh_node_width=args.node_width)
    print(f"BVH nodes of {dscene.defines['BVH_WIDTH']} children")
    n_tri = len(arrays.tri_pos)
    o, d = primary_rays(scene)
    tiles = tile_order(scene.camera.width, scene.camera.height)
    rays = {"coherent": (o, d), "coherent, 4x4 tiles": (o[tiles], d[tiles]), "incoherent": random_rays(1 << 20)}
    threads = len(os.sched_getaffinity(0))
    forms = {"": clrender_runs(device, dscene, rays)}
    if device.lanes > 1:
        forms[f", packets of {device.lanes}"] = clrender_runs(device, dscene, rays, packet=device.lanes)
    peers = {}
    with ThreadPoolExecutor(threads) as pool:
        if escene is not None:
            peers[f"Embree single rays, {threads} threads"] = embree_runs(escene, rays, pool, threads)
        if mscene is not None:
            peers["Mitsuba's Embree (HIGH, 16-ray packets)"] = mitsuba_runs(mscene, rays)
        runs = {(who, name): run for who, sets in {**forms, **peers}.items() for name, (run, _) in sets.items()}
        seconds = interleaved_medians(runs, args.repeats, args.settle)

    def mrays(who: str, name: str) -> float:
        return len(rays[name][0]) / seconds[who, name] / 1e6

    notes = [f"Embree build {statistics.median(builds['embree']):.3f} s"] if escene is not None else []
    notes += [f"Mitsuba scene (Embree HIGH) {statistics.median(builds['mitsuba']):.3f} s"] if mscene is not None else []
    rows = [("triangles", f"{n_tri:,}", ""), ("BVH build (median of 3)", f"{statistics.median(builds['ours']):.3f} s")]
    rows[-1] = (*rows[-1], "; ".join(notes))
    for name in rays:
        for form, results in forms.items():
            hits = results[name][1]
            cells = []
            for label, peer in peers.items():
                agree = np.mean((hits[:, 3].view(np.int32) >= 0) == peer[name][1])
                ratio = mrays(form, name) / mrays(label, name)
                cells.append(f"{label} {mrays(label, name):.2f} Mrays/s, ratio {ratio:.2f}, hit agreement {agree:.5f}")
            rows.append(
                (
                    f"closest hit, {name}{form} ({len(rays[name][0]):,} rays)",
                    f"{mrays(form, name):.2f} Mrays/s",
                    "; ".join(cells),
                )
            )
    cold, warm, files = compile_times(args.device)
    rows.append(("compile whitted (cold PoCL cache)", f"{cold:.3f} s", "build + first launch"))
    rows.append(("compile whitted (warm PoCL cache)", f"{warm:.3f} s", f"{files} files in the cache"))
    default = clrender.load(REPO / "scenes/cornell_whitted.toml")
    r = make_renderer(default, "whitted", device=device)
    r.render(spp=1)
    t = median_time(lambda: r.render(spp=1), 3)
    rows.append(
        ("whitted cornell_whitted 512x512, 1 spp", f"{t:.3f} s", f"{r.stats.rays_per_second / 1e6:.2f} Mrays/s")
    )
    t4 = median_time(lambda: r.render(spp=4), 3)
    rows.append(
        ("whitted cornell_whitted 512x512, 4 spp", f"{t4:.3f} s", f"{r.stats.rays_per_second / 1e6:.2f} Mrays/s")
    )
    print("\n| measurement | clrender | notes |\n|---|---|---|")
    for row in rows:
        print(f"| {' | '.join(row)} |")


if __name__ == "__main__":
    main()
