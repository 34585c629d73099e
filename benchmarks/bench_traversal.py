"""A/B throughput of BVH traversal variants, interleaved in one process, next to Embree.

    python benchmarks/bench_traversal.py [--triangles 1000000] [--repeats 9]
        [--variants base,new,packet8,packet16] [--scenes cornell,mesh] [--no-embree]

Every variant is a complete program (kernel sources + BVH packing + defines):
``base`` the traversal before the 4-wide rewrite (``git show BASE_REF:`` of every kernel and
of ``pack_bvh``), ``new`` the working tree (one ray per work-item, ``trace_closest``),
``packetN`` the working tree's packet kernels (``-DRAY_PACKET=N``, N rays per work-item),
``file:PATH`` the working tree with an experimental bvh.cl. Suffixes: ``@-DNAME=1`` adds a
build option; ``~reorder`` stores the triangles in BVH leaf order (what flatten() could do);
``~huge`` puts the traversal's buffers in transparent huge pages used in place (what upload()
could do on CPU devices). Launches alternate between the variants (and Embree's single-ray
queries through embreex, closest hit or occlusion) so a busy, shared machine slows them
alike; the table shows medians. Scenes: the bumpy 1M-triangle sphere of bench_rays.py and
Mitsuba's Cornell box; rays: camera rays row by row and in 4x4 tiles (one 16-ray packet per
tile), incoherent random rays, and shadow segments (``transmittance``). The last column is
the fraction of rays whose t (or transmittance) equals the first variant's bit for bit.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyopencl as cl

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_rays import mesh_scene  # noqa: E402

import clrender  # noqa: E402
from clrender import device_scene  # noqa: E402
from clrender.camera import camera_record  # noqa: E402
from clrender.program import define_options  # noqa: E402

LOCAL = 64

# Shadow-segment kernel appended to every variant (the committed trace_rays.cl has none).
TRANSMIT_SRC = r"""
__kernel void bench_transmit(SCENE_PARAMS, __global const float4* origins, __global const float4* dirs,
                             int count, __global float4* out) {
    int i = get_global_id(0);
    if (i >= count) return;
    SCENE_INIT(s);
    Ray r;
    r.o = origins[i].xyz;
    r.d = dirs[i].xyz;
    r.tmax = dirs[i].w;
    out[i] = (float4)(transmittance(&s, r), 0.0f);
}
"""


# The traversal before the 4-wide rewrite (binary BVH records, one ray per work-item).
BASE_REF = "ab09b31"


def git_show(path: str, ref: str = BASE_REF) -> str:
    return subprocess.check_output(["git", "show", f"{ref}:{path}"], cwd=ROOT, text=True)


def base_pack_bvh():
    """pack_bvh of BASE_REF (only that function: it needs numpy alone)."""
    src = git_show("clrender/device_scene.py")
    fn = re.search(r"^def pack_bvh\(.*?(?=^def |^@|^class )", src, re.S | re.M).group(0)
    ns = {"np": np, "BVH": object}
    exec(compile(fn, "HEAD:device_scene.py", "exec"), ns)
    return ns["pack_bvh"]


def assemble(entries: list[str], overrides: dict[str, str]) -> str:
    """Like clrender.program.assemble, reading owned files from ``overrides`` when given."""
    read = lambda n: overrides[n] if n in overrides else (ROOT / "kernels" / n).read_text()  # noqa: E731
    order: list[str] = []

    def visit(name: str) -> None:
        if name in order:
            return
        for line in re.findall(r"^//\s*requires:(.*)$", read(name), re.MULTILINE):
            for dep in line.split():
                visit(dep)
        order.append(name)

    for e in entries:
        visit(e)
    return "\n".join(f'#line 1 "{n}"\n{read(n)}' for n in order)


class Variant:
    def __init__(self, name, overrides, pack, defines, packet=0):
        self.name, self.overrides, self.pack, self.defines, self.packet = name, overrides, pack, defines, packet
        self.options: list[str] = []
        self.reorder = False
        self.huge = False
        self.kernels = (
            ("trace_closest_packet", "trace_transmittance_packet") if packet else ("trace_closest", "bench_transmit")
        )


def make_variants(names: list[str]) -> list[Variant]:
    out = []
    for spec in names:
        name, *options = spec.split("@")  # name@-Dx=1@-cl-opt adds build options
        name, _, layout = name.partition("~")  # name~reorder: triangles in BVH leaf order; ~huge: huge pages
        if name == "base":
            # every kernel file as committed: the traversal depends on the shared types too
            files = subprocess.check_output(
                ["git", "ls-tree", "--name-only", BASE_REF, "kernels/"], cwd=ROOT, text=True
            )
            src = {Path(f).name: git_show(f) for f in files.split() if f.endswith(".cl")}
            out.append(Variant(name, src, base_pack_bvh(), {}))
        elif name == "new":
            out.append(Variant(name, {}, device_scene.pack_bvh, {}))
        elif name.startswith("packet"):
            p = int(name[6:])
            out.append(Variant(name, {}, device_scene.pack_bvh, {"RAY_PACKET": p}, packet=p))
        elif name.startswith("file:"):  # file:<path to an experimental bvh.cl>
            path = Path(name[5:])
            out.append(Variant(path.stem, {"bvh.cl": path.read_text()}, device_scene.pack_bvh, {}))
        else:
            raise SystemExit(f"unknown variant {name}")
        out[-1].options = options
        out[-1].reorder = "reorder" in layout
        out[-1].huge = "huge" in layout
        out[-1].name = spec
    return out


class Bench:
    """One scene on the device, with the kernels of every variant built for it."""

    def __init__(self, device, scene, variants: list[Variant]):
        self.device = device
        self.arrays = device_scene.flatten(scene)
        ctx = device.context
        base = device_scene.upload(device, scene, self.arrays)
        self.defines = base.defines
        self.kernels = {}
        for v in variants:
            # pack_bvh's buffer is the first scene argument; the rest is shared.
            nodes = device_scene._buffer(ctx, v.pack(self.arrays.bvh))
            args = [nodes, *base.args[1:]]
            if v.reorder and self.defines["HAS_TRIANGLES"] and not self.defines["HAS_SPHERES"]:
                # What flatten() could do: triangles in the order the leaves reference them,
                # so a leaf's triangles are adjacent (prim_refs becomes the identity).
                order = self.arrays.prim_refs
                args[1] = device_scene._buffer(ctx, np.arange(len(order), dtype=np.int32))
                args[6] = device_scene._buffer(ctx, device_scene._as_float4(self.arrays.tri_pos[order]))
                args[7] = device_scene._buffer(ctx, self.arrays.tri_mat[order])
            if v.huge:
                # What upload() could do on CPU devices: the traversal's buffers in memory the
                # kernel backs with 2 MiB pages (madvise), used in place (CL_MEM_USE_HOST_PTR).
                for j in (0, 1, 6):
                    host = np.empty(args[j].size // 4, np.float32)
                    cl.enqueue_copy(device.queue, host, args[j])
                    args[j] = huge_buffer(ctx, host)
            src = assemble(["trace_rays.cl"], v.overrides) + TRANSMIT_SRC
            opts = define_options({**self.defines, **v.defines}) + ["-cl-std=CL1.2", *v.options]
            t0 = time.perf_counter()
            prg = cl.Program(ctx, src).build(options=opts)
            closest, transmit = (cl.Kernel(prg, k) for k in v.kernels)
            self.kernels[v.name] = (v, args, closest, transmit, time.perf_counter() - t0)

    def launcher(self, vname: str, kind: str, o: np.ndarray, d: np.ndarray):
        v, args, closest, transmit, _ = self.kernels[vname]
        ctx, q = self.device.context, self.device.queue
        n = len(o)
        mf = cl.mem_flags
        ob = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=o)
        db = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=d)
        hb = cl.Buffer(ctx, mf.READ_WRITE, n * 16)
        k = (
            cl.Kernel(closest.program, closest.function_name)
            if kind == "closest"
            else cl.Kernel(transmit.program, transmit.function_name)
        )
        k.set_args(*args, ob, db, np.int32(n), hb)
        items = -(-n // v.packet) if v.packet else n
        gsize = (-(-items // LOCAL) * LOCAL,)

        def run(keep=(ob, db)):  # the kernel does not keep its buffers alive
            cl.enqueue_nd_range_kernel(q, k, gsize, (LOCAL,))
            q.finish()

        def result():
            h = np.empty((n, 4), np.float32)
            cl.enqueue_copy(q, h, hb)
            q.finish()
            return h

        return run, result


_KEEP = []


def huge_buffer(ctx, data: np.ndarray) -> cl.Buffer:
    """A read-only buffer over a 2 MiB-aligned copy of data, advised to use transparent huge pages."""
    import ctypes
    import mmap

    size = -(-data.nbytes // (2 << 20)) * (2 << 20)
    mem = mmap.mmap(-1, size + (2 << 20), flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    base = ctypes.addressof(ctypes.c_char.from_buffer(mem))
    offset = -base % (2 << 20)
    libc = ctypes.CDLL(None)
    libc.madvise(ctypes.c_void_p(base + offset), ctypes.c_size_t(size), 14)  # MADV_HUGEPAGE
    arr = np.frombuffer(mem, np.uint8, data.nbytes, offset)
    arr[:] = data.view(np.uint8).ravel()
    _KEEP.append(mem)
    return cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.USE_HOST_PTR, hostbuf=arr)


def pad4(a: np.ndarray, w: float | np.ndarray = 0.0) -> np.ndarray:
    out = np.zeros((len(a), 4), np.float32)
    out[:, :3] = a
    out[:, 3] = w
    return out


def camera_rays(scene, width: int, tile: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Primary rays through pixel centres, row by row, or tile by tile (tile = (w, h) pixels
    in row order inside each tile) so that consecutive rays, a packet, cover a small square."""
    cam = scene.camera
    scale = width / cam.width
    import dataclasses

    cam = dataclasses.replace(cam, width=width, height=int(round(cam.height * scale)))
    rec = camera_record(cam)
    xs, ys = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
    d = rec["corner"][0, :3] + xs[..., None] * rec["du"][0, :3] + ys[..., None] * rec["dv"][0, :3]
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    if tile:
        tw, th = tile
        h, w = d.shape[:2]
        d = d.reshape(h // th, th, w // tw, tw, 3).transpose(0, 2, 1, 3, 4)
    d = d.reshape(-1, 3)
    o = np.broadcast_to(rec["eye"][0, :3], d.shape)
    return pad4(o), pad4(d)


def random_rays(n: int, half: float, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    o = rng.uniform(-half, half, (n, 3))
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return pad4(o), pad4(d)


def shadow_rays(n: int, half: float, reach: float, seed: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Segments from points inside to points up to ``reach``: (o, target - o, tmax 1 - 1e-4)."""
    rng = np.random.default_rng(seed)
    o = rng.uniform(-half, half, (n, 3))
    t = rng.uniform(-reach, reach, (n, 3))
    return pad4(o), pad4(t - o, 1.0 - 1e-4)


def embree_scene(tri_pos: np.ndarray):
    try:
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh
    except ImportError:
        return None
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, tri_pos.astype(np.float32))
    scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))  # builds the BVH
    return scene


def embree_launcher(scene, kind: str, o: np.ndarray, d: np.ndarray):
    """Embree single-ray queries on the same rays: closest hit, or occlusion of the segment
    (run, and a stand-in for the agreement column: Embree's results are not compared)."""
    o3, d3 = np.ascontiguousarray(o[:, :3]), np.ascontiguousarray(d[:, :3])
    if kind == "closest":
        return (lambda: scene.run(o3, d3, output=1)), (lambda: "-")
    dists = np.ascontiguousarray(d[:, 3])
    return (lambda: scene.run(o3, d3, dists=dists, query="OCCLUDED")), (lambda: "-")


def agreement(ref: np.ndarray, got: np.ndarray, kind: str) -> str:
    if kind == "transmit":
        return f"{np.mean(np.all(ref[:, :3] == got[:, :3], axis=1)):.6f}"
    same_t = (ref[:, 0] == got[:, 0]) | (np.isinf(ref[:, 0]) & np.isinf(got[:, 0]))
    return f"{np.mean(same_t):.6f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--triangles", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--variants", default="base,new")
    ap.add_argument("--scenes", default="cornell,mesh")
    ap.add_argument("--rays", type=int, default=1 << 18, help="incoherent and shadow rays per launch")
    ap.add_argument("--device")
    ap.add_argument("--no-embree", dest="embree", action="store_false", help="skip Embree (embreex)")
    args = ap.parse_args()
    device = clrender.get_device(args.device)
    print(f"device: {device.describe()}")
    variants = make_variants(args.variants.split(","))
    rows = []
    for sname in args.scenes.split(","):
        if sname == "cornell":
            scene = clrender.load(ROOT / "scenes/cornell.toml")
            sets = {
                "coherent": ("closest", *camera_rays(scene, 512)),
                "coherent 4x4 tiles": ("closest", *camera_rays(scene, 512, (4, 4))),
                "incoherent": ("closest", *random_rays(args.rays, 0.99)),
                "shadow": ("transmit", *shadow_rays(args.rays, 0.99, 0.99)),
            }
        else:
            scene = mesh_scene(args.triangles)
            sets = {
                "coherent": ("closest", *camera_rays(scene, 1024)),
                "coherent 4x4 tiles": ("closest", *camera_rays(scene, 1024, (4, 4))),
                "incoherent": ("closest", *random_rays(args.rays, 0.6 / np.sqrt(3))),
                "shadow": ("transmit", *shadow_rays(args.rays, 0.3, 1.5)),
            }
        t0 = time.perf_counter()
        bench = Bench(device, scene, variants)
        print(
            f"{sname}: {len(bench.arrays.tri_pos)} triangles, setup {time.perf_counter() - t0:.1f} s, builds "
            + ", ".join(f"{k} {b[4]:.2f} s" for k, b in bench.kernels.items()),
            flush=True,
        )
        embree = embree_scene(bench.arrays.tri_pos) if args.embree else None
        for rname, (kind, o, d) in sets.items():
            runs = {v.name: bench.launcher(v.name, kind, o, d) for v in variants}
            if embree is not None:
                runs["embree"] = embree_launcher(embree, kind, o, d)
            for run, _ in runs.values():
                run()  # PoCL specialises at the first launch
            times = {name: [] for name in runs}
            for _ in range(args.repeats):
                for name, (run, _) in runs.items():
                    t = time.perf_counter()
                    run()
                    times[name].append(time.perf_counter() - t)
            ref = runs[variants[0].name][1]()
            mr0 = None
            for name, (_, result) in runs.items():
                mr = len(o) / statistics.median(times[name]) / 1e6
                mr0 = mr0 or mr
                agree = agreement(ref, result(), kind) if name != "embree" else result()
                rows.append((sname, rname, name, f"{mr:.2f}", f"{mr / mr0:.2f}", agree))
                print(f"  {rname:18s} {name:12s} {mr:7.2f} Mrays/s  x{mr / mr0:.2f}  agree {agree}", flush=True)
    print("\n| scene | rays | variant | Mrays/s | vs first | same result as first |\n|---|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")


if __name__ == "__main__":
    main()
