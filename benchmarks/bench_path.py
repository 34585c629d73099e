"""Path tracing against Mitsuba 3 on a list of scenes: samples/s, equal-time RMSE and mean
radiance, each scene read by both renderers from one Mitsuba XML file, interleaved in one process.

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 python benchmarks/bench_path.py \
        [--res 256] [--spp 64] [--repeats 3] [--budget 4] [--reference-spp 1024] [--scenes a,b,...]

Scenes:
- cornell_box: Mitsuba's cornell_box() (tests/data/mitsuba/cornell_box.xml), Lambertian triangles.
- cornell_caustic: scenes/cornell_caustic.toml's twin (benchmarks/scenes/cornell_caustic.xml):
  a glass and a mirror sphere in the box, max_depth 64.
- cornell_spheres: the box with two white diffuse spheres (benchmarks/scenes/cornell_spheres.xml).
- materials, shapes: tests/data/mitsuba/*.xml (spheres of glass, mirror and GGX metal under a
  point light and a constant sky; tessellated shapes under an area and a directional light).
- matpreview: Mitsuba's documentation scene (bsdf_roughplastic_beckmann.xml with its
  include): a 3D-scanned-style mesh with vertex normals, a checkerboard-textured plane and the
  museum environment map, at --res x 3/4 --res.
- mesh_diffuse, mesh_glass: a generated 100k-triangle irregular "scan" (bench_bvh_build.make_mesh,
  written as binary PLY) standing in the Cornell box, white diffuse, then smooth glass.

Per scene: the clrender kernel, both renderers' samples/s (median of --repeats renders of --spp
after a warm-up, interleaved) and their ratio; each renderer's RMSE against a Mitsuba reference
of --reference-spp when given --budget seconds (the spp its rate reaches, median of --repeats);
the ratio of clrender's mean radiance at --reference-spp to the reference's. The CPU and its
vector ISA head the table.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import clrender

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "tests" / "data" / "mitsuba"
DOCS = DATA / "mitsuba-data"
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bvh_build import make_mesh  # noqa: E402
from bench_scenes import cpu  # noqa: E402
from mitsuba_doc_scenes import resized_copy  # noqa: E402

SCENES = [
    "cornell_box",
    "cornell_caustic",
    "cornell_spheres",
    "materials",
    "shapes",
    "matpreview",
    "mesh_diffuse",
    "mesh_glass",
]


def write_ply(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    """A binary little-endian PLY of float vertices and int-indexed triangles."""
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(verts)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rows = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", 3)])
    rows["n"], rows["i"] = 3, faces
    path.write_bytes(head.encode() + verts.astype("<f4").tobytes() + rows.tobytes())


def mesh_box(folder: Path, bsdf: str) -> Path:
    """The Cornell box with its two boxes replaced by the generated mesh."""
    if not (folder / "scan.ply").exists():
        verts, faces = make_mesh(100_000)
        write_ply(folder / "scan.ply", verts, faces)
    text = (DATA / "cornell_box.xml").read_text()
    start, end = text.index('    <shape type="cube" id="large-box">'), text.index("</scene>")
    mesh = f"""    <shape type="ply">
        <string name="filename" value="scan.ply"/>
        <transform name="to_world"><scale value="0.45"/><translate x="0.05" y="-0.52" z="0.0"/></transform>
        {bsdf}
    </shape>
"""
    path = folder / f"mesh_{'glass' if 'dielectric' in bsdf else 'diffuse'}.xml"
    path.write_text(text[:start] + mesh + text[end:])
    return path


def matpreview(folder: Path, res: int) -> Path:
    """Mitsuba's documentation scene at res x 3/4 res with a box filter (as clrender filters)."""
    return resized_copy(folder, res, res * 3 // 4) / "bsdf_roughplastic_beckmann.xml"


def scene_file(name: str, folder: Path, res: int) -> Path:
    if name in ("cornell_caustic", "cornell_spheres"):
        return REPO / "benchmarks" / "scenes" / f"{name}.xml"
    if name == "matpreview":
        return matpreview(folder, res)
    if name == "mesh_diffuse":
        return mesh_box(folder, '<ref id="white"/>')
    if name == "mesh_glass":
        return mesh_box(folder, '<bsdf type="dielectric"><float name="int_ior" value="1.5"/></bsdf>')
    return DATA / f"{name}.xml"


def timed(fn: Callable[[], np.ndarray]) -> tuple[float, np.ndarray]:
    start = time.perf_counter()
    img = fn()
    return time.perf_counter() - start, img


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--res", type=int, default=256)
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--budget", type=float, default=4.0, help="seconds for the equal-time comparison")
    p.add_argument("--reference-spp", type=int, default=1024)
    p.add_argument("--scenes", default=",".join(SCENES))
    p.add_argument("--variant", default="llvm_ad_rgb")
    args = p.parse_args()
    import mitsuba as mi

    mi.set_variant(args.variant)
    print(f"{cpu()}; Mitsuba {mi.__version__} {args.variant}; clrender vs Mitsuba, {args.spp} spp for samples/s, ")
    print(f"median of {args.repeats}, equal time {args.budget:g} s, reference Mitsuba {args.reference_spp} spp\n")
    print(
        "| scene | clrender kernel | clrender Ms/s | Mitsuba Ms/s | ratio | clrender RMSE | Mitsuba RMSE "
        "| RMSE ratio | mean ratio |\n|---|---|---|---|---|---|---|---|---|"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes.split(","):
            path = scene_file(name, Path(tmp), args.res)
            defines = {"res": str(args.res), "spp": str(args.spp)}
            allow = [Path(tmp) / "d" / "common", DOCS / "common", path.parent]
            ours = clrender.make_renderer(clrender.load(path, defines=defines, allow_paths=allow), "path")
            theirs = mi.load_file(str(path), **({} if name == "matpreview" else defines))
            n_pixels = ours.width * ours.height
            ours.render(spp=1)
            mi.render(theirs, spp=1)

            def render_ours(spp: int, seed: int, ours=ours) -> np.ndarray:
                return ours.render(spp=spp, seed=seed)

            def render_theirs(spp: int, seed: int, theirs=theirs) -> np.ndarray:
                return np.array(mi.render(theirs, spp=spp, seed=seed))[..., :3]

            t_ours, t_theirs = [], []
            for seed in range(args.repeats):
                t_ours.append(timed(lambda seed=seed: render_ours(args.spp, seed))[0])
                t_theirs.append(timed(lambda seed=seed: render_theirs(args.spp, seed))[0])
            rates = [args.spp * n_pixels / statistics.median(t) for t in (t_ours, t_theirs)]
            ref = render_theirs(args.reference_spp, 12345)
            errors = []
            for render, rate in ((render_ours, rates[0]), (render_theirs, rates[1])):
                spp = max(1, int(rate * args.budget / n_pixels))
                errs = []
                for k in range(args.repeats):
                    seconds, img = timed(lambda render=render, spp=spp, k=k: render(spp, 100 + k))
                    errs.append(rmse(img, ref) * np.sqrt(seconds / args.budget))  # RMSE ~ 1/sqrt(time)
                errors.append(statistics.median(errs))
            converged = render_ours(args.reference_spp, 999)
            print(
                f"| {name} | {ours.stats.kernel} | {rates[0] / 1e6:.3f} | {rates[1] / 1e6:.3f} | {rates[0] / rates[1]:.2f} "
                f"| {errors[0]:.4f} | {errors[1]:.4f} | {errors[0] / errors[1]:.2f} | {converged.mean() / ref.mean():.4f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
