"""Two checkouts of clrender against each other: render times interleaved, and images compared.

    git worktree add /tmp/old REV
    python benchmarks/ab_commits.py --old /tmp/old [--rounds 3]     # the timing table
    python benchmarks/ab_commits.py --old /tmp/old --pairs 15       # renders alternating, warm
    python benchmarks/ab_commits.py --old /tmp/old --images         # every bundled scene x method
    python benchmarks/ab_commits.py --old /tmp/old --images --methods path
    python benchmarks/ab_commits.py --old /tmp/old --pairs 9 --case /tmp/mesh_glass.xml,path,16,128
    AB_ALLOW=/tmp/mp/d python benchmarks/ab_commits.py --old /tmp/old --pairs 7 --case SCENE.xml,path,16,192

Each render runs in its own process with that checkout's Python code and kernels (its own PoCL
cache folder), old and new alternating, so a slow moment of the machine hits both. A case's time
is the median over rounds of the median of 5 renders after a warm-up; with --pairs, both sides
stay warm in their processes and render in turn, and new/old is the median of the pairs'
ratios (the steadier figure when the machine's speed drifts). Images are compared by a
hash of their float32 bytes (``--images``: 24x24 or ``--image-size``, 2 spp, seed 3).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import subprocess
import sys
from pathlib import Path

NEW = Path(__file__).resolve().parent.parent
CASES = [  # scene (relative to a checkout), method, spp, size
    ("scenes/cornell_caustic.toml", "path", 128, 128),
    ("scenes/cornell.toml", "path", 128, 128),
    ("tests/data/mitsuba/materials.xml", "path", 1024, 64),
    ("tests/data/mitsuba/shapes.xml", "path", 256, 64),
    ("scenes/spheres.toml", "path", 64, 128),
    ("scenes/textured_box.toml", "path", 64, 128),
    ("scenes/cornell_whitted.toml", "whitted", 32, 128),
    ("scenes/distributed.toml", "distributed", 16, 128),
    ("scenes/cornell_caustic.toml", "photon", 8, 64),
    ("scenes/cornell_caustic.toml", "sppm", 8, 64),
]

# Runs inside a checkout: ROOT's kernels, ROOT's package (PYTHONPATH).
CHILD = r"""
import dataclasses, hashlib, os, statistics, sys, time
from pathlib import Path
import numpy as np
root = Path(os.environ["AB_ROOT"])
if not (root / "clrender" / "pocl_target.py").exists():
    # A checkout from before pocl_target.py builds nothing on CPUs newer than PoCL 3.0's LLVM
    # (Zen 5): name a CPU it knows with this checkout's module first (the record it sets is
    # the process's).
    import importlib.util
    import pyopencl as cl
    spec = importlib.util.spec_from_file_location("ab_pocl_target", os.environ["AB_NEW"] + "/clrender/pocl_target.py")
    pocl_target = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pocl_target)
    for platform in cl.get_platforms():
        for device in platform.get_devices():
            pocl_target.name_known_cpu(device)
import clrender, clrender.program as program
program.kernel_dir = lambda: root / "kernels"
try:
    from clrender.methods import make_renderer
except ImportError:  # a checkout from before the method registry
    from clrender.render import make_renderer

def resized(scene, size):
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=size, height=size))

def load(path, size):
    # An XML scene at res = size (AB_ALLOW: the folders, colon-separated, its files may come from), else resized.
    if path.suffix != ".xml":
        return resized(clrender.load(path), size)
    allow = [Path(p) for p in os.environ.get("AB_ALLOW", "").split(":") if p]
    return clrender.load(path, defines={"res": str(size)}, **({"allow_paths": allow} if allow else {}))

def digest(img):
    return hashlib.sha1(np.ascontiguousarray(img, np.float32).tobytes()).hexdigest()[:12]

if sys.argv[1] == "time":
    name, method, spp, size = sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
    path = root / name
    scene = load(path, size)
    r = make_renderer(scene, method)
    r.render(spp=2)
    times = []
    for i in range(5):
        t = time.perf_counter(); img = r.render(spp=spp, seed=i); times.append(time.perf_counter() - t)
    print(statistics.median(times), digest(img))
elif sys.argv[1] == "serve":  # one render per line read, its seconds and digest printed
    name, method, spp, size = sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
    path = root / name
    scene = load(path, size)
    r = make_renderer(scene, method)
    r.render(spp=2)
    print("ready", flush=True)
    for line in sys.stdin:
        t = time.perf_counter(); img = r.render(spp=spp, seed=0); print(time.perf_counter() - t, digest(img), flush=True)
else:
    from clrender.scene import METHODS
    METHODS = sys.argv[2].split(",") if len(sys.argv) > 2 and sys.argv[2] else METHODS
    for path in sorted((root / "scenes").glob("*.toml")) + sorted((root / "scenes" / "hard").glob("*.toml")):
        scene = resized(clrender.load(path), int(os.environ.get("AB_IMAGE_SIZE", "24")))
        for method in METHODS:
            try:
                print(path.name, method, digest(make_renderer(scene, method).render(spp=2, seed=3)), flush=True)
            except Exception as err:
                print(path.name, method, "error", type(err).__name__, flush=True)
"""


def run(root: Path, *args: str) -> str:
    env = {**os.environ, "AB_ROOT": str(root), "AB_NEW": str(NEW), "PYTHONPATH": str(root),
           "POCL_CACHE_DIR": f"/tmp/ab_commits_pocl_{hashlib.sha1(str(root).encode()).hexdigest()[:8]}"}  # fmt: skip
    out = subprocess.run([sys.executable, "-c", CHILD, *args], cwd=root, env=env, capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"{root}: {out.stderr.strip().splitlines()[-1]}")
    return out.stdout


def paired(old_root: Path, name: str, method: str, spp: int, size: int, pairs: int) -> tuple[float, float, float, bool]:
    """Both checkouts' renderers warm in their own processes, one render each in turn: the
    median seconds of each side, the median of the pairs' new/old ratios, and whether the images
    agree. Adjacent renders share the machine's moment, so drift cancels in the ratios."""
    procs = {}
    for side, root in (("old", old_root), ("new", NEW)):
        env = {**os.environ, "AB_ROOT": str(root), "AB_NEW": str(NEW), "PYTHONPATH": str(root),
               "POCL_CACHE_DIR": f"/tmp/ab_commits_pocl_{hashlib.sha1(str(root).encode()).hexdigest()[:8]}"}  # fmt: skip
        args = [sys.executable, "-c", CHILD, "serve", name, method, str(spp), str(size)]
        procs[side] = subprocess.Popen(
            args, cwd=root, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
    for proc in procs.values():
        if proc.stdout.readline().strip() != "ready":
            raise SystemExit(f"{name} {method}: a renderer did not start")
    times: dict[str, list[float]] = {"old": [], "new": []}
    digests: dict[str, str] = {}
    for i in range(pairs):
        for side in ("old", "new") if i % 2 == 0 else ("new", "old"):
            procs[side].stdin.write("render\n")
            procs[side].stdin.flush()
            seconds, digests[side] = procs[side].stdout.readline().split()
            times[side].append(float(seconds))
    for proc in procs.values():
        proc.stdin.close()
        proc.wait()
    ratio = statistics.median(b / a for a, b in zip(times["old"], times["new"], strict=True))
    same = digests["old"] == digests["new"]
    return statistics.median(times["old"]), statistics.median(times["new"]), ratio, same


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--old", type=Path, required=True, help="the other checkout (git worktree add ...)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--images", action="store_true")
    p.add_argument("--methods", default="", help="--images: only these methods (comma-separated)")
    p.add_argument("--image-size", type=int, default=24, help="--images: square size of the renders")
    p.add_argument("--only", default="", help="timing: only the cases whose scene or method contains this")
    p.add_argument("--pairs", type=int, default=0, help="timing: N renders per side, alternating in warm processes")
    p.add_argument(
        "--case", help="timing: this case instead of the list, SCENE,METHOD,SPP,SIZE (a path: any scene file)"
    )
    args = p.parse_args()
    if args.images:
        os.environ["AB_IMAGE_SIZE"] = str(args.image_size)
        old, new = run(args.old, "images", args.methods).splitlines(), run(NEW, "images", args.methods).splitlines()
        differ = [f"{a} -> {b.split()[-1]}" for a, b in zip(old, new, strict=True) if a != b]
        print(f"{len(old) - len(differ)} of {len(old)} images identical")
        print("\n".join(differ))
        return
    print(f"{'case':58s} {'old s':>8s} {'new s':>8s} {'new/old':>8s} image")
    cases = CASES
    if args.case:
        name, method, spp, size = args.case.split(",")
        cases = [(name, method, int(spp), int(size))]
    for name, method, spp, size in cases:
        if args.only not in f"{name} {method}":
            continue
        if args.pairs:
            a, b, ratio, same = paired(args.old, name, method, spp, size, args.pairs)
            label = "identical" if same else "differs"
            print(f"{f'{name} {method} {size}x{size} {spp} spp':58s} {a:8.4f} {b:8.4f} {ratio:8.2f} {label}")
            continue
        times: dict[str, list[float]] = {"old": [], "new": []}
        digests: dict[str, str] = {}
        for _ in range(args.rounds):
            for side, root in (("old", args.old), ("new", NEW)):
                seconds, digest = run(root, "time", name, method, str(spp), str(size)).split()
                times[side].append(float(seconds))
                digests[side] = digest
        a, b = statistics.median(times["old"]), statistics.median(times["new"])
        same = "identical" if digests["old"] == digests["new"] else "differs"
        print(f"{f'{name} {method} {size}x{size} {spp} spp':58s} {a:8.4f} {b:8.4f} {b / a:8.2f} {same}")


if __name__ == "__main__":
    main()
