"""The photon methods' automatic lookup radius: the even spread over the scene's area against
the photons' own spacing (clrender/photon_map.py neighbour_radius), and what each does to the mean.

    python benchmarks/bench_photon_radius.py [--scenes hard/smallpt_walls,cornell_caustic] [--size 64]

Rows "area" put the old estimate back (neighbour_radius disabled) for comparison; the path
tracer's mean at 1024 spp is the yardstick.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import clrender
import clrender.photon_map as photon
from clrender.methods import make_renderer

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", default="hard/smallpt_walls,cornell_caustic")
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--spp", type=int, default=16)
    args = p.parse_args()
    print(f"{'scene':22s} {'estimate':9s} {'method':7s} {'radius':>9s} {'mean':>9s} {'path mean':>9s} {'seconds':>8s}")
    spacing = photon.neighbour_radius
    for name in args.scenes.split(","):
        scene = clrender.load(REPO / "scenes" / f"{name}.toml")
        scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=args.size, height=args.size))
        path = float(clrender.render(scene, method="path", spp=1024, seed=1).mean())
        for estimate in ("area", "spacing"):
            photon.neighbour_radius = spacing if estimate == "spacing" else (lambda *a, **k: float("inf"))
            for method in ("photon", "sppm"):
                r = make_renderer(scene, method)
                start = time.perf_counter()
                mean = float(r.render(spp=args.spp, seed=1).mean())
                seconds = time.perf_counter() - start
                print(
                    f"{name:22s} {estimate:9s} {method:7s} {r.stats.radius:9.4g} {mean:9.5f} {path:9.5f} {seconds:8.2f}"
                )
        photon.neighbour_radius = spacing


if __name__ == "__main__":
    main()
