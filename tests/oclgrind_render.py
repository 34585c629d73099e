"""One tiny render of one method on a named device, for tests/test_oclgrind.py.

Run as ``python tests/oclgrind_render.py METHOD DEVICE OUT.npy``: a separate process, because
Oclgrind reports memory errors on the process's stderr and may abort it. The scenes are the
bundled ones at 8x8 with small photon counts and shadow maps, so a simulated device renders
each in seconds.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

import clrender

SCENES = Path(__file__).resolve().parents[1] / "scenes"
SCENE_OF = {"path": "cornell.toml", "photon": "cornell_caustic.toml", "sppm": "cornell_caustic.toml"}
SCENE_OF["illumination-map"] = "cornell_caustic.toml"
SIZE = 8


def tiny_scene(method: str) -> clrender.Scene:
    scene = clrender.load(SCENES / SCENE_OF.get(method, "cornell_whitted.toml"))
    camera = dataclasses.replace(scene.camera, width=SIZE, height=SIZE)
    settings = dataclasses.replace(scene.settings, photons=1000, illum_res=2)  # (3000: 2x the simulated time)
    scanline = dataclasses.replace(scene.scanline, shadow_map_size=16)
    return dataclasses.replace(scene, camera=camera, settings=settings, scanline=scanline)


def queued_render(device: str) -> np.ndarray:
    """The path tracer at 16 lanes with kernels/lanes.cl's pixel queue (three tiles a work-item)
    on 13 x 9 pixels: tiles past the right and bottom edges, the last work-item short; the scene
    tests/data/mitsuba/conductors.xml, whose rough conductors and plastics (GGX and Beckmann)
    shade in the vector vertex (LANE_GLOSSY: the plastics' table reads among them)."""
    from clrender.methods import make_renderer
    from clrender.methods import path as path_method

    scene = clrender.load(SCENES.parent / "tests" / "data" / "mitsuba" / "conductors.xml")
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=13, height=9))
    tiles, path_method.film_queue_tiles = path_method.film_queue_tiles, lambda film_tiles, units: 3
    try:
        return make_renderer(scene, "path", lanes=16, device=device).render(spp=2, seed=5)
    finally:
        path_method.film_queue_tiles = tiles  # (the tests call this in their own process too)


def main(method: str, device: str, out: str) -> None:
    if method == "path-queue":
        image = queued_render(device)
    else:
        image = clrender.render(tiny_scene(method), method=method, spp=2, seed=5, device=device)
    np.save(out, image)


if __name__ == "__main__":
    main(*sys.argv[1:4])
