"""Images that display themselves in Jupyter (clrender/notebook.py) and film snapshots."""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np
from PIL import Image

import clrender

REPO = Path(__file__).resolve().parents[1]


def small_scene():
    scene = clrender.load(REPO / "scenes/cornell_whitted.toml")
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=16, height=12))


def test_render_returns_an_array_that_shows_itself_as_png():
    img = clrender.render(small_scene(), method="raycast", spp=1)
    assert isinstance(img, np.ndarray) and isinstance(img, clrender.RenderedImage)
    png = Image.open(io.BytesIO(img._repr_png_()))
    assert png.size == (16, 12) and png.mode == "RGB"
    assert isinstance(img.mean(), np.floating)  # reductions are plain numbers
    assert img[0]._repr_png_() is None  # a row is not a picture
    np.testing.assert_array_equal(np.asarray(png), np.asarray(Image.open(io.BytesIO(clrender.notebook.png_bytes(img)))))


def test_snapshots_during_a_progressive_render_converge_to_the_result():
    renderer = clrender.make_renderer(small_scene(), "whitted")
    shots = []
    final = renderer.render_progressive(
        spp=16, seed=2, callback=lambda p: shots.append((p.spp, renderer.snapshot(p.spp)))
    )
    assert shots and shots[-1][0] == 16
    np.testing.assert_array_equal(shots[-1][1], final)
