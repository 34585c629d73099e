"""Every method on one device against PoCL's CPU device, then path-tracing samples/s on the
speed suite's scenes: the Python half of benchmarks/gpu_check.sh.

    python benchmarks/gpu_check.py --device gpu [--size 64] [--out DIR]

Per method: the same scene, seed and spp on both devices (PoCL's images rendered here by
``--save-refs`` when the GPU machine has no PoCL); the table gives the mean of each, the
largest per-value difference and how many pixels differ by more than 1e-3 (a visibility decision
that went the other way moves a pixel by ~0.1). Images go to DIR as .pfm for a look. Speed:
median of three 1-spp-per-pass timed renders after a warm-up, at 256x256, on the device alone.
Exit status 1 if a method fails or differs by more than the Oclgrind lane's tolerance.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import clrender
from clrender.device import get_device
from clrender.methods import make_renderer
from clrender.scene import METHODS

REPO = Path(__file__).resolve().parent.parent
SCENE_OF = {"path": "cornell.toml", "photon": "cornell_caustic.toml", "sppm": "cornell_caustic.toml"}
SCENE_OF["illumination-map"] = "cornell_caustic.toml"
SPEED_SCENES = ["cornell.toml", "cornell_caustic.toml", "spheres.toml", "env_sphere.toml", "textured_box.toml"]


def sized(path: Path, size: int, **settings) -> clrender.Scene:
    scene = clrender.load(path)
    camera = dataclasses.replace(scene.camera, width=size, height=size)
    return dataclasses.replace(scene, camera=camera, settings=dataclasses.replace(scene.settings, **settings))


def method_scene(method: str, size: int) -> clrender.Scene:
    return sized(REPO / "scenes" / SCENE_OF.get(method, "cornell_whitted.toml"), size, photons=20000)


def render(method: str, size: int, device: str) -> np.ndarray:
    return make_renderer(method_scene(method, size), method, device=device).render(spp=4, seed=3)


def save_refs(size: int, folder: Path) -> None:
    """PoCL's images of every method, for a machine that has no PoCL."""
    folder.mkdir(parents=True, exist_ok=True)
    for method in METHODS:
        np.save(folder / f"{method}_{size}.npy", render(method, size, "cpu"))
    print(f"PoCL references of {len(METHODS)} methods at {size}x{size} in {folder}")


def compare(device: str, size: int, out: Path, refs: Path | None) -> bool:
    ok = True
    print(f"{'method':18s} {'mean ' + device:>12s} {'mean pocl':>12s} {'max |diff|':>11s} {'px > 1e-3':>9s}  result")
    for method in METHODS:
        try:
            a = render(method, size, device)
            b = np.load(refs / f"{method}_{size}.npy") if refs else render(method, size, "cpu")
            clrender.save(a, out / f"{method}_{device}.pfm")
        except Exception as err:  # report every method, whatever one of them raises
            print(f"{method:18s} failed: {type(err).__name__}: {str(err).splitlines()[0][:100]}")
            ok = False
            continue
        diff = np.abs(a - b)
        flips = int((diff.max(axis=-1) > 1e-3).sum())
        good = bool(np.isfinite(a).all() and np.all(diff <= 1e-5 + 1e-4 * np.abs(b)))
        ok &= good
        print(
            f"{method:18s} {a.mean():12.6f} {b.mean():12.6f} {diff.max():11.3g} {flips:9d}  {'ok' if good else 'DIFFERS'}"
        )
    return ok


def speed(device: str) -> None:
    print(f"\npath tracing, 256x256, max_depth 8, on {get_device(device).describe()}")
    print(f"{'scene':22s} {'kernel':22s} {'Msamples/s':>10s}")
    for name in SPEED_SCENES:
        scene = sized(REPO / "scenes" / name, 256)
        renderer = make_renderer(scene, "path", device=device)
        renderer.render(spp=1, seed=0)  # compile and warm up
        rates = []
        for seed in range(3):
            start = time.perf_counter()
            renderer.render(spp=16, seed=seed)
            rates.append(16 * 256 * 256 / (time.perf_counter() - start) / 1e6)
        print(f"{name:22s} {renderer.stats.kernel:22s} {statistics.median(rates):10.3f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="gpu")
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--out", type=Path, default=Path("gpu_check_out"))
    parser.add_argument("--refs", type=Path, help="compare against PoCL images saved by --save-refs")
    parser.add_argument("--save-refs", type=Path, metavar="DIR", help="render PoCL's images into DIR and stop")
    args = parser.parse_args()
    if args.save_refs:
        save_refs(args.size, args.save_refs)
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"host: {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    reference = f"PoCL images in {args.refs}" if args.refs else get_device("cpu").describe()
    print(f"device: {get_device(args.device).describe()}   reference: {reference}\n")
    ok = compare(args.device, args.size, args.out, args.refs)
    speed(args.device)
    return 0 if ok else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except clrender.ClrenderError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
