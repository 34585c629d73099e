"""Interleaved A/B of kernel files: today's kernels against the same tree with some files taken
from another git revision, in one process, same scenes and seeds.

    python benchmarks/ab_kernel.py --rev f7dd5a2 --files bvh.cl \
        --case cornell_whitted:path:16 --case spheres:whitted:64 [--repeats 21] [--width 256]
    AB_ALLOW=/tmp/mp/d python benchmarks/ab_kernel.py --rev cb53d39 --files packet.cl \
        --case /tmp/mp/d/docs/scenes/bsdf_roughplastic_beckmann.xml:path:16 --width 192

A case's scene is a name under scenes/ or a scene file's path (AB_ALLOW: the folders,
colon-separated, its files may come from, as for ab_commits.py). Only the kernels differ: the
two sides share the Python code, so the files taken from --rev must read today's buffers.

Prints, per case, the median seconds of each side, the speed ratio (new/old > 1: today's is
faster) and how many pixels differ by more than 1e-6.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import clrender
import clrender.program as program
from clrender.methods import make_renderer

REPO = Path(__file__).resolve().parent.parent


def kernels_with(rev: str, files: list[str]) -> Path:
    folder = Path(tempfile.mkdtemp(prefix="clrender-ab-"))
    for cl in (REPO / "kernels").glob("*.cl"):
        shutil.copy(cl, folder / cl.name)
    for name in files:
        text = subprocess.run(
            ["git", "show", f"{rev}:kernels/{name}"], cwd=REPO, capture_output=True, text=True, check=True
        )
        (folder / name).write_text(text.stdout)
    return folder


def use(folder: Path | None, original=program.kernel_dir) -> None:
    program.kernel_dir = (lambda: folder) if folder else original
    program._read.cache_clear()


def load_scene(name: str) -> clrender.Scene:
    """A bundled scene by name, or a scene file (its folders allowed by AB_ALLOW)."""
    path = Path(name)
    if path.suffix not in (".toml", ".xml"):
        return clrender.load(REPO / "scenes" / f"{name}.toml")
    allow = [Path(p) for p in os.environ.get("AB_ALLOW", "").split(":") if p]
    return clrender.load(path, **({"allow_paths": allow} if allow else {}))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rev", required=True)
    p.add_argument("--files", required=True, help="comma-separated kernel files to take from --rev")
    p.add_argument(
        "--case", action="append", required=True, help="scene:method:spp (a name under scenes/ or a scene file)"
    )
    p.add_argument("--repeats", type=int, default=21)
    p.add_argument("--width", type=int, default=256)
    args = p.parse_args()
    old = kernels_with(args.rev, args.files.split(","))
    print(f"{'case':34s} {'old s':>7s} {'new s':>7s} {'new/old speed':>13s} {'pixels differ':>13s}")
    for case in args.case:
        name, method, spp = case.rsplit(":", 2)
        scene = load_scene(name)
        height = round(args.width * scene.camera.height / scene.camera.width)
        scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=args.width, height=height))
        renderers = {}
        for side, folder in (("new", None), ("old", old)):
            use(folder)
            renderers[side] = make_renderer(scene, method)
            renderers[side].render(spp=1)
        use(None)
        times: dict[str, list[float]] = {"new": [], "old": []}
        images = {}
        for rep in range(args.repeats):
            for side in ("new", "old") if rep % 2 == 0 else ("old", "new"):
                start = time.perf_counter()
                images[side] = renderers[side].render(spp=int(spp), seed=rep)
                times[side].append(time.perf_counter() - start)
        mo, mn = statistics.median(times["old"]), statistics.median(times["new"])
        differ = int((np.abs(images["new"] - images["old"]) > 1e-6).any(-1).sum())
        print(f"{case:34s} {mo:7.3f} {mn:7.3f} {mo / mn:13.3f} {differ:13d}")
    shutil.rmtree(old)


if __name__ == "__main__":
    main()
