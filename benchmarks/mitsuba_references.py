"""Reference images of the XML test scenes (tests/data/mitsuba/*.xml), rendered by Mitsuba 3 itself,
for tests/test_mitsuba.py's per-pixel Z-tests (which never need Mitsuba). Needs the bench extra.

    python benchmarks/mitsuba_references.py [--batches 16] [--spp 256] [--variant scalar_rgb]
    python benchmarks/mitsuba_references.py --table    # BENCHMARKS.md's table: clrender vs these

Each scene is rendered at its own default resolution in ``--batches`` independent renders of
``--spp`` samples (seeds 0..) at ``--res`` pixels square; NAME.ref.exr is their mean and NAME.ref.var.exr the variance of
that mean (sample variance over the batches / batches), per RGB channel, with NAME.ref.json
saying how. ``--table`` renders each scene with clrender the same way, against the committed references,
and prints mean radiance, the Z-test's pass fraction and both renderers' samples/s (Mitsuba's
as recorded with its references: the variant named there).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import clrender
from clrender import metrics

DATA = Path(__file__).resolve().parent.parent / "tests" / "data" / "mitsuba"


def mitsuba_batches(path: Path, batches: int, spp: int, variant: str, res: int) -> tuple[np.ndarray, np.ndarray, float]:
    import mitsuba as mi

    mi.set_variant(variant)
    return mitsuba_scene_batches(mi.load_file(str(path), spp=str(spp), res=str(res)), batches, spp)


def mitsuba_scene_batches(scene, batches: int, spp: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``batches`` Mitsuba renders of a loaded scene (seeds 0..): mean, variance of it, samples/s."""
    import mitsuba as mi

    images, seconds = [], []
    for seed in range(batches):
        start = time.perf_counter()
        images.append(np.array(mi.render(scene, seed=seed, spp=spp), np.float64)[..., :3])
        seconds.append(time.perf_counter() - start)
    stack = np.stack(images)
    h, w = stack.shape[1:3]
    return stack.mean(0), metrics.sample_variance(stack) / batches, spp * w * h / statistics.median(seconds)


def clrender_batches(path: Path, batches: int, spp: int, res: int) -> tuple[np.ndarray, np.ndarray, float]:
    return scene_batches(clrender.load(path, defines={"res": str(res)}), batches, spp)


def scene_batches(scene: clrender.Scene, batches: int, spp: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``batches`` path-traced renders of ``spp`` (seeds 1000..): their mean, the variance of that
    mean, and the median samples/s."""
    renderer = clrender.make_renderer(scene, "path")
    renderer.render(spp=1)
    images, seconds = [], []
    for seed in range(batches):
        start = time.perf_counter()
        images.append(renderer.render(spp=spp, seed=1000 + seed).astype(np.float64))
        seconds.append(time.perf_counter() - start)
    stack = np.stack(images)
    return (
        stack.mean(0),
        metrics.sample_variance(stack) / batches,
        spp * scene.camera.width * scene.camera.height / statistics.median(seconds),
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, default=16)
    p.add_argument("--spp", type=int, default=256)
    p.add_argument("--variant", default="scalar_rgb")
    p.add_argument("--res", type=int, default=32, help="the scenes' $res (width and height)")
    p.add_argument("--only", help="comma-separated scene names (default: every XML scene)")
    p.add_argument("--table", action="store_true")
    args = p.parse_args()
    if args.table:
        print(
            f"{'scene':14s} {'pass':>7s} {'mean clrender':>14s} {'mean Mitsuba':>13s} {'ratio':>7s} {'Ms/s clrender':>14s} {'Ms/s Mitsuba':>13s}"
        )
    for path in sorted(DATA.glob("*.xml")):
        if args.only and path.stem not in args.only.split(","):
            continue
        if args.table:
            ref = clrender.load_image(path.with_suffix(".ref.exr"))
            ref_var = clrender.load_image(path.with_suffix(".ref.var.exr"))
            rate = json.loads(path.with_suffix(".ref.json").read_text())["samples_per_second"]
        else:
            ref, ref_var, rate = mitsuba_batches(path, args.batches, args.spp, args.variant, args.res)
        if not args.table:
            clrender.save(ref.astype(np.float32), path.with_suffix(".ref.exr"))
            clrender.save(ref_var.astype(np.float32), path.with_suffix(".ref.var.exr"))
            meta = {"renderer": "mitsuba " + __import__("mitsuba").__version__, "variant": args.variant,
                    "batches": args.batches, "spp_per_batch": args.spp, "res": args.res,
                    "samples_per_second": rate}  # fmt: skip
            path.with_suffix(".ref.json").write_text(json.dumps(meta, indent=1) + "\n")
            print(f"{path.name}: {ref.shape[1]}x{ref.shape[0]}, mean {ref.mean():.5f}, {rate / 1e6:.3f} Msamples/s")
            continue
        img, img_var, ours = clrender_batches(path, args.batches, args.spp, args.res)
        ok, frac, _ = metrics.z_test(img, img_var, ref, ref_var, dof=args.batches - 1)
        print(
            f"{path.stem:14s} {frac:7.4f} {img.mean():14.5f} {ref.mean():13.5f} {img.mean() / ref.mean():7.4f} {ours / 1e6:14.3f} {rate / 1e6:13.3f}"
        )


if __name__ == "__main__":
    main()
