"""Makes the small images the example scenes and tests use (run from anywhere):

    python scenes/textures/make_textures.py

- checker8.png: 8 x 8 texels, two colours (nearest lookups show single texels)
- bricks.png: 64 x 64 texels, two courses of bricks with some grain (tiles seamlessly)
- uvgrid.png: 64 x 64: red grows with s, green with t, lines every 8 texels (shows distortion)
- sky_cube_{px,nx,py,ny,pz,nz}.png: 32 x 32 faces of a cube map of an analytic sky
- sky_latlong.png (128 x 64) and sky_ball.png (64 x 64): the same sky as sphere maps

Faces and sphere maps follow kernels/envmap.cl's conventions (clrender.textures has their numpy
mirrors), so all three sky maps show the same environment.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from clrender.imageio import linear_to_srgb  # noqa: E402
from clrender.textures import (  # noqa: E402
    cube_face_directions,
    latlong_directions,
    mirror_ball_directions,
)

FACE_NAMES = ("px", "nx", "py", "ny", "pz", "nz")


def sky(d: np.ndarray) -> np.ndarray:
    """Linear radiance of a simple sky towards unit directions d: blue above, a warm horizon,
    brown ground, a sun, and a coloured patch around each axis to show orientation."""
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    y = d[..., 1:2]
    above = np.array([0.25, 0.45, 0.9]) * (1 - y) + np.array([0.05, 0.15, 0.6]) * y
    below = np.array([0.35, 0.25, 0.15]) * (1 + y) + np.array([0.15, 0.1, 0.05]) * (-y)
    c = np.where(y >= 0, above, below)
    sun = np.array([0.48, 0.6, 0.64])
    c = c + np.array([4.0, 3.6, 3.0]) * (d @ (sun / np.linalg.norm(sun)) > 0.995)[..., None]
    marks = {0: [0.9, 0.1, 0.1], 1: [0.1, 0.8, 0.1], 2: [0.1, 0.3, 0.95]}  # +x red, +y green, +z blue
    for axis, colour in marks.items():
        near = d[..., axis] > 0.97
        c = np.where(near[..., None], np.array(colour), c)
    return c


def save_linear(rgb: np.ndarray, path: Path) -> None:
    codes = np.rint(linear_to_srgb(np.clip(rgb, 0, 1)) * 255).astype(np.uint8)
    Image.fromarray(codes, "RGB").save(path, optimize=True)


def checker8() -> np.ndarray:
    i, j = np.indices((8, 8))
    a, b = np.array([0.8, 0.75, 0.6]), np.array([0.1, 0.2, 0.5])
    return np.where(((i + j) % 2 == 0)[..., None], a, b)


def bricks() -> np.ndarray:
    n = 64
    y, x = np.indices((n, n))
    course = y // 16
    xs = (x + 16 * (course % 2)) % 32
    mortar = (y % 16 < 2) | (xs < 2)
    rng = np.random.default_rng(7)
    tint = rng.uniform(0.85, 1.15, size=(n // 16, 3))[course % (n // 16)]
    grain = rng.uniform(0.9, 1.1, size=(n, n, 1))
    brick = np.array([0.5, 0.18, 0.1]) * tint[..., :1] * grain
    return np.where(mortar[..., None], np.array([0.7, 0.68, 0.62]), brick)


def uvgrid() -> np.ndarray:
    n = 64
    y, x = np.indices((n, n))
    s, t = (x + 0.5) / n, 1 - (y + 0.5) / n
    img = np.stack([s, t, np.full_like(s, 0.25)], -1)
    lines = (x % 8 == 0) | (y % 8 == 0)
    return np.where(lines[..., None], 1.0, img)


def main() -> None:
    save_linear(checker8(), HERE / "checker8.png")
    save_linear(bricks(), HERE / "bricks.png")
    save_linear(uvgrid(), HERE / "uvgrid.png")
    for k, name in enumerate(FACE_NAMES):
        save_linear(sky(cube_face_directions(k, 32)), HERE / f"sky_cube_{name}.png")
    save_linear(sky(latlong_directions(128, 64)), HERE / "sky_latlong.png")
    # Texels outside the ball get the rim's direction (looking away from the viewer), so filtered
    # lookups near the ball's rim do not blend in black.
    d, _ = mirror_ball_directions(64)
    save_linear(sky(d), HERE / "sky_ball.png")


if __name__ == "__main__":
    main()
