"""Texture mapping (kernels/texture.cl, clrender/textures.py) against numpy references: the
nearest lookup of slide 45 and bilinear filtering, every wrap mode with negative and > 1
coordinates, the procedural textures, uv projections, the scene schema's errors, and textured
renders with every ray-tracing method."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import clrender
from clrender.camera import camera_record
from clrender.errors import SceneError
from clrender.testing import float4, run_kernel
from clrender.textures import (
    TEXTURE_DTYPE,
    UVMAP_DTYPE,
    UVMAP_KIND,
    TextureRef,
    _Texels,
    parse_texture,
    texture_record,
    uv_mapping,
)
from clrender.transform import rotate, scale, translate
from clrender.validate import Fields

SRC = r"""
__kernel void tex_k(__global const Texture* tex, __global const float4* texels, __global const float2* uv,
                    __global float4* out, int which) {
    int i = get_global_id(0);
    out[i] = (float4)(texture_value(tex, texels, which, uv[i]), 0.0f);
}

__kernel void project_k(__global const UvMap* maps, __global const float4* p, __global const float4* n,
                        __global float2* out) {
    int i = get_global_id(0);
    out[i] = uv_project(&maps[0], p[i].xyz, n[i].xyz, (float2)(-7.0f, -7.0f));
}

__kernel void sphere_uv_k(__global const float4* n, __global float2* out) {
    int i = get_global_id(0);
    out[i] = sphere_uv(n[i].xyz);
}
"""

WRAPS = ("repeat", "clamp", "mirror")


def lookup(refs: list[TextureRef], uv: np.ndarray, which: int = 0) -> np.ndarray:
    """texture_value of refs[which] at float32 (s, t) pairs, on the device."""
    texels = _Texels()
    records = np.array([texture_record(r, texels) for r in refs], TEXTURE_DTYPE)
    uv32 = np.ascontiguousarray(uv, np.float32).reshape(-1, 2)
    out = np.zeros((len(uv32), 4), np.float32)
    res = run_kernel(
        SRC, ["texture.cl"], "tex_k", [records, texels.array(), uv32, out], len(uv32), scalars=[np.int32(which)]
    )
    return res[3][:, :3].astype(np.float64)


def image_ref(pixels: np.ndarray, wrap: str = "repeat", filt: str = "nearest", **kw) -> TextureRef:
    return TextureRef(kind="image", field="test", pixels=np.asarray(pixels, np.float32), wrap=wrap, filter=filt, **kw)


def random_image(rng, rows: int, cols: int) -> np.ndarray:
    return rng.uniform(0, 1, (rows, cols, 3)).astype(np.float32)  # top row first, as loaded


# --------------------------------------------------------------------------- numpy references


def wrap_coord(s: np.ndarray, wrap: str) -> np.ndarray:
    if wrap == "clamp":
        return np.clip(s, 0, 1)
    if wrap == "mirror":
        m = s - 2 * np.floor(s / 2)
        return np.where(m > 1, 2 - m, m)
    return s - np.floor(s)


def wrap_index(i: np.ndarray, n: int, wrap: str) -> np.ndarray:
    if wrap == "clamp":
        return np.clip(i, 0, n - 1)
    if wrap == "mirror":
        k = np.mod(i, 2 * n)
        return np.where(k < n, k, 2 * n - 1 - k)
    return np.mod(i, n)


def nearest_ref(img_top: np.ndarray, st: np.ndarray, wrap: str) -> np.ndarray:
    """Slide 45: texture[int(s C)][int(t R)], rows counted from the bottom of the image."""
    rows, cols = img_top.shape[:2]
    bottom_up = img_top[::-1]
    s, t = wrap_coord(st[:, 0], wrap), wrap_coord(st[:, 1], wrap)
    c = np.minimum((s * cols).astype(int), cols - 1)
    r = np.minimum((t * rows).astype(int), rows - 1)
    return bottom_up[r, c]


def bilinear_ref(img_top: np.ndarray, st: np.ndarray, wrap: str) -> np.ndarray:
    rows, cols = img_top.shape[:2]
    b = img_top[::-1].astype(np.float64)
    x, y = st[:, 0] * cols - 0.5, st[:, 1] * rows - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    ca, cb = wrap_index(x0.astype(int), cols, wrap), wrap_index(x0.astype(int) + 1, cols, wrap)
    ra, rb = wrap_index(y0.astype(int), rows, wrap), wrap_index(y0.astype(int) + 1, rows, wrap)
    bottom = b[ra, ca] * (1 - fx) + b[ra, cb] * fx
    top = b[rb, ca] * (1 - fx) + b[rb, cb] * fx
    return bottom * (1 - fy) + top * fy


def away_from_texel_edges(st: np.ndarray, rows: int, cols: int, wrap: str, margin: float = 1e-3) -> np.ndarray:
    """Coordinates whose wrapped texel position is not within `margin` texels of a texel edge
    (float32 on the device and float64 here may round those to different texels)."""
    s, t = wrap_coord(st[:, 0], wrap) * cols, wrap_coord(st[:, 1], wrap) * rows
    fs, ft = s - np.round(s), t - np.round(t)
    return (np.abs(fs) > margin) & (np.abs(ft) > margin)


def lowbias32(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    x, y = x.astype(np.uint64), y.astype(np.uint64)
    m = np.uint64(0xFFFFFFFF)
    h = (
        ((x * np.uint64(0x8DA6B343)) & m)
        ^ ((y * np.uint64(0xD8163841)) & m)
        ^ np.uint64((seed * 0xCB1AB31F) & 0xFFFFFFFF)
    )
    h ^= h >> np.uint64(16)
    h = (h * np.uint64(0x7FEB352D)) & m
    h ^= h >> np.uint64(15)
    h = (h * np.uint64(0x846CA68B)) & m
    h ^= h >> np.uint64(16)
    return (h >> np.uint64(8)).astype(np.float64) * 2.0**-24


def value_noise_ref(x: np.ndarray, y: np.ndarray, period: int, seed: int) -> np.ndarray:
    x0, y0 = np.floor(x), np.floor(y)
    i, j = x0.astype(np.int64), y0.astype(np.int64)
    u, v = x - x0, y - y0
    u, v = u * u * (3 - 2 * u), v * v * (3 - 2 * v)

    def lat(a, b):
        return lowbias32(np.mod(a, period), np.mod(b, period), seed)

    lo = lat(i, j) + (lat(i + 1, j) - lat(i, j)) * u
    hi = lat(i, j + 1) + (lat(i + 1, j + 1) - lat(i, j + 1)) * u
    return lo + (hi - lo) * v


def fbm_ref(s, t, frequency: int, octaves: int, seed: int) -> np.ndarray:
    total, amp, norm, f = 0.0, 1.0, 0.0, frequency
    for k in range(octaves):
        total = total + amp * value_noise_ref(s * f, t * f, f, seed + k)
        norm += amp
        amp *= 0.5
        f *= 2
    return total / norm


def procedural_value_ref(kind: str, s: np.ndarray, t: np.ndarray, p: dict) -> np.ndarray:
    if kind == "checker":
        n = p["checks"]
        return ((np.floor(s * n).astype(int) + np.floor(t * n).astype(int)) & 1).astype(float)
    if kind == "fakesphere":  # slide 47
        r = np.sqrt((s - 0.5) ** 2 + (t - 0.5) ** 2)
        return np.where(r < 0.3, 1 - r / 0.3, 0.2)
    if kind == "bricks":
        rows, cols, mortar = p["rows"], p["columns"], p["mortar"]
        y = t * rows
        course = np.floor(y)
        fy = y - course
        x = s * cols + 0.5 * (course.astype(int) & 1)
        fx = x - np.floor(x)
        mx, my = 0.5 * mortar * cols, 0.5 * mortar * rows
        return ((fx < mx) | (fx > 1 - mx) | (fy < my) | (fy > 1 - my)).astype(float)
    if kind == "noise":
        return fbm_ref(s, t, p["frequency"], p["octaves"], p["seed"])
    phase = s * p["stripes"] + p["turbulence"] * fbm_ref(s, t, p["frequency"], p["octaves"], p["seed"])
    return 0.5 + 0.5 * np.sin(2 * np.pi * phase)


# --------------------------------------------------------------------------- bitmap lookups


def test_nearest_is_slide_45_lookup_inside_the_unit_square():
    rng = np.random.default_rng(1)
    img = random_image(rng, 4, 6)  # R = 4 rows, C = 6 columns
    st = rng.uniform(0, 1, (4000, 2)).astype(np.float32).astype(np.float64)
    st = st[away_from_texel_edges(st, 4, 6, "repeat")]
    got = lookup([image_ref(img)], st)
    np.testing.assert_array_equal(got.astype(np.float32), nearest_ref(img, st, "repeat"))


def test_slide_45_worked_example():
    """texture(0.261, 0.783) of a 600 x 400 bitmap is texture[156][313] (column 156, row 313)."""
    rows, cols = 400, 600
    img_bottom_up = np.zeros((rows, cols, 3), np.float32)
    img_bottom_up[313, 156] = [1.0, 0.5, 0.25]
    got = lookup([image_ref(img_bottom_up[::-1])], np.array([[0.261, 0.783]]))
    np.testing.assert_array_equal(got[0], [1.0, 0.5, 0.25])


@pytest.mark.parametrize("wrap", WRAPS)
def test_nearest_wraps_negative_and_large_coordinates(wrap):
    rng = np.random.default_rng(2)
    img = random_image(rng, 5, 3)
    st = rng.uniform(-6, 7, (6000, 2)).astype(np.float32).astype(np.float64)
    st = st[away_from_texel_edges(st, 5, 3, wrap)]
    got = lookup([image_ref(img, wrap)], st)
    np.testing.assert_array_equal(got.astype(np.float32), nearest_ref(img, st, wrap))


def test_repeat_keeps_only_the_fractional_part():
    """Slides 49-50: (2.6, 3.77) samples like (0.6, 0.77); -0.25 like 0.75."""
    rng = np.random.default_rng(3)
    img = random_image(rng, 16, 16)
    a = lookup([image_ref(img)], np.array([[2.6, 3.77], [-0.25, -1.25], [7.03, -3.9]]))
    b = lookup([image_ref(img)], np.array([[0.6, 0.77], [0.75, 0.75], [0.03, 0.1]]))
    np.testing.assert_array_equal(a, b)


def test_clamp_and_mirror_at_the_edges():
    img = np.zeros((2, 4, 3), np.float32)
    img[..., 0] = np.arange(4)[None, :]  # red = column index
    img[..., 1] = np.array([[1.0], [0.0]])  # green = row from the bottom
    st = np.array([[1.2, 0.5], [-0.3, 0.5], [1.1, 0.5], [-0.1, 0.5], [1.9, 0.5], [0.5, 1.2], [0.5, 3.9]])
    clamp = lookup([image_ref(img, "clamp")], st)
    np.testing.assert_array_equal(clamp[:, 0], [3, 0, 3, 0, 3, 2, 2])
    np.testing.assert_array_equal(clamp[5:, 1], [1, 1])
    mirror = lookup([image_ref(img, "mirror")], st)
    # 1.2 -> 0.8 (column 3), -0.3 -> 0.3 (1), 1.1 -> 0.9 (3), -0.1 -> 0.1 (0), 1.9 -> 0.1 (0)
    np.testing.assert_array_equal(mirror[:, 0], [3, 1, 3, 0, 0, 2, 2])
    # t = 1.2 -> 0.8 (top row, green 1); 3.9 -> 0.1 (bottom row, green 0)
    np.testing.assert_array_equal(mirror[5:, 1], [1, 0])


@pytest.mark.parametrize("wrap", WRAPS)
def test_bilinear_matches_numpy_everywhere(wrap):
    rng = np.random.default_rng(4)
    img = random_image(rng, 5, 7)
    st = rng.uniform(-3, 4, (5000, 2)).astype(np.float32).astype(np.float64)
    got = lookup([image_ref(img, wrap, "bilinear")], st)
    np.testing.assert_allclose(got, bilinear_ref(img, st, wrap), atol=2e-5)


def test_bilinear_hits_texel_centres_and_blends_across_the_repeat_seam():
    img = np.zeros((1, 4, 3), np.float32)
    img[0, :, 0] = [0.0, 1.0, 2.0, 3.0]
    centres = np.array([[(c + 0.5) / 4, 0.5] for c in range(4)])
    np.testing.assert_allclose(lookup([image_ref(img, "repeat", "bilinear")], centres)[:, 0], [0, 1, 2, 3], atol=1e-6)
    # s = 0 lies between the last and the first texel: repeat blends them, clamp holds the first.
    edge = np.array([[0.0, 0.5], [1.0, 0.5]])
    np.testing.assert_allclose(lookup([image_ref(img, "repeat", "bilinear")], edge)[:, 0], [1.5, 1.5], atol=1e-6)
    np.testing.assert_allclose(lookup([image_ref(img, "clamp", "bilinear")], edge)[:, 0], [0.0, 3.0], atol=1e-6)


def test_huge_repeat_coordinates_stay_finite_and_periodic():
    rng = np.random.default_rng(5)
    img = random_image(rng, 8, 8)
    far = lookup([image_ref(img, "repeat", "bilinear")], np.array([[1e6 + 0.25, -1e6 + 0.75], [3e9, -3e9]]))
    near = lookup([image_ref(img, "repeat", "bilinear")], np.array([[0.25, 0.75]]))
    assert np.isfinite(far).all()
    np.testing.assert_allclose(far[0], near[0], atol=1e-3)


def test_uv_transform_scale_offset_rotate():
    rng = np.random.default_rng(6)
    img = random_image(rng, 8, 8)
    ref = image_ref(img, "repeat", "bilinear")
    angle = math.radians(30)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    ref.xform = rot @ np.diag([4.0, 2.0])
    ref.offset = np.array([0.3, -0.2])
    uv = rng.uniform(0, 1, (500, 2)).astype(np.float32).astype(np.float64)
    st = uv @ ref.xform.T + ref.offset
    np.testing.assert_allclose(lookup([ref], uv), bilinear_ref(img, st, "repeat"), atol=3e-5)


def test_factor_multiplies_and_several_textures_share_the_texel_buffer():
    rng = np.random.default_rng(7)
    a, b = random_image(rng, 3, 3), random_image(rng, 2, 5)
    refs = [image_ref(a), image_ref(b, factor=np.array([0.5, 2.0, 1.0]))]
    st = np.array([[0.1, 0.1], [0.9, 0.7]])
    np.testing.assert_allclose(lookup(refs, st, which=1), nearest_ref(b, st, "repeat") * [0.5, 2.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(lookup(refs, st, which=0), nearest_ref(a, st, "repeat"), rtol=1e-6)


# --------------------------------------------------------------------------- procedures


PROCEDURAL_CASES = [
    ("checker", {"checks": 8}),
    ("checker", {"checks": 3}),
    ("fakesphere", {}),
    ("bricks", {"rows": 4, "columns": 2, "mortar": 0.03}),
    ("noise", {"frequency": 8, "octaves": 4, "seed": 0}),
    ("noise", {"frequency": 3, "octaves": 1, "seed": 12345}),
    ("marble", {"frequency": 4, "octaves": 4, "seed": 2, "stripes": 4.0, "turbulence": 1.5}),
]


@pytest.mark.parametrize("kind,params", PROCEDURAL_CASES)
def test_procedural_values_match_numpy(kind, params):
    rng = np.random.default_rng(8)
    colors = np.array([[0.1, 0.2, 0.3], [0.9, 0.5, 0.0]])
    ref = TextureRef(kind=kind, field="test", colors=colors, params=params)
    st = rng.uniform(-2, 3, (4000, 2)).astype(np.float32).astype(np.float64)
    s, t = wrap_coord(st[:, 0], "repeat"), wrap_coord(st[:, 1], "repeat")
    v = procedural_value_ref(kind, s, t, params)
    expected = colors[0] + (colors[1] - colors[0]) * v[:, None]
    got = lookup([ref], st)
    if kind in ("checker", "bricks"):  # discontinuous: skip points at cell edges
        n = params.get("checks", 0) or max(params.get("rows", 1), params.get("columns", 1)) * 2
        ok = away_from_texel_edges(st, 4 * n, 4 * n, "repeat", margin=2e-3)
        got, expected = got[ok], expected[ok]
    np.testing.assert_allclose(got, expected, atol=2e-5)


def test_fake_sphere_is_white_at_the_centre_and_dark_outside():
    ref = TextureRef(kind="fakesphere", field="test")
    got = lookup([ref], np.array([[0.5, 0.5], [0.5 + 0.15, 0.5], [0.95, 0.95], [1.5, 1.5]]))[:, 0]
    np.testing.assert_allclose(got, [1.0, 0.5, 0.2, 1.0], atol=1e-6)


def test_noise_tiles_seamlessly():
    ref = TextureRef(kind="noise", field="test", params={"frequency": 5, "octaves": 3, "seed": 9})
    t = np.linspace(0.01, 0.99, 50)
    left = lookup([ref], np.stack([np.full_like(t, 1e-6), t], -1))
    right = lookup([ref], np.stack([np.full_like(t, 1 - 1e-6), t], -1))
    np.testing.assert_allclose(left, right, atol=1e-4)
    values = lookup([ref], np.random.default_rng(0).uniform(0, 1, (2000, 2)))[:, 0]
    assert values.min() >= 0.0 and values.max() <= 1.0 and values.std() > 0.05


# --------------------------------------------------------------------------- projections


def project(um, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    rec = np.zeros(1, UVMAP_DTYPE)
    rec["q"][0] = um.to_map
    rec["normal"][0, :, :3] = um.normal
    rec["info"][0, 0] = UVMAP_KIND[um.kind]
    out = np.zeros((len(p), 2), np.float32)
    res = run_kernel(SRC, ["texture.cl"], "project_k", [rec, float4(p), float4(n), out], len(p))
    return res[3].astype(np.float64)


def test_planar_projection_of_a_transformed_box():
    m = translate(np.array([2.0, 0.0, -1.0])) @ scale(np.array([2.0, 1.0, 1.0]))
    lo, hi = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])
    rng = np.random.default_rng(10)
    obj = rng.uniform(-1, 1, (100, 3))
    world = obj @ m[:3, :3].T + m[:3, 3]
    n = np.tile([0.0, 0.0, 1.0], (100, 1))
    got = project(uv_mapping(("planar", "z"), m, lo, hi), world, n)
    np.testing.assert_allclose(got, (obj[:, :2] + 1) / 2, atol=1e-5)
    got_y = project(uv_mapping(("planar", "y"), m, lo, hi), world, n)  # seen from above: (x, 1 - z)
    np.testing.assert_allclose(got_y, np.stack([(obj[:, 0] + 1) / 2, 1 - (obj[:, 2] + 1) / 2], -1), atol=1e-5)


def test_box_projection_picks_the_face_of_the_object_space_normal():
    m = rotate(np.array([0.0, 1.0, 0.0]), 90.0)  # object +z faces world +x
    lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    um = uv_mapping(("box", "y"), m, lo, hi)
    # A point on the object's +z face: world x = 1; its object-space (x, y) give (s, t).
    obj = np.array([[0.5, -0.2, 1.0], [-0.5, 0.6, 1.0]])
    world = obj @ m[:3, :3].T
    n_world = np.tile(m[:3, :3] @ [0.0, 0.0, 1.0], (2, 1))
    np.testing.assert_allclose(project(um, world, n_world), (obj[:, :2] + 1) / 2, atol=1e-5)
    # Its +y face: (x, 1 - z).
    obj = np.array([[0.5, 1.0, -0.2]])
    got = project(um, obj @ m[:3, :3].T, (m[:3, :3] @ [0.0, 1.0, 0.0])[None])
    np.testing.assert_allclose(got, [[0.75, 1 - 0.4]], atol=1e-5)


def test_cylindrical_and_spherical_projections():
    lo, hi = np.array([-1.0, 0.0, -1.0]), np.array([1.0, 4.0, 1.0])  # a cylinder of height 4
    m = translate(np.array([0.0, -2.0, 0.0]))
    angle = np.radians([0.0, 90.0, -90.0, 45.0])
    obj = np.stack([np.sin(angle), [1.0, 2.0, 3.0, 0.5], np.cos(angle)], -1)
    world = obj + m[:3, 3]
    n = np.zeros_like(obj)
    cyl = project(uv_mapping(("cylindrical", "y"), m, lo, hi), world, n)
    np.testing.assert_allclose(cyl[:, 0], 0.5 + angle / (2 * np.pi), atol=1e-6)
    np.testing.assert_allclose(cyl[:, 1], obj[:, 1] / 4, atol=1e-6)
    lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    d = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, -0.6, 0.8]])
    sph = project(uv_mapping(("spherical", "y"), np.eye(4), lo, hi), d, n)
    np.testing.assert_allclose(sph[[0, 2, 3], 0], [0.5, 0.75, 0.5], atol=1e-6)
    np.testing.assert_allclose(sph[:, 1], 1 - np.arccos(d[:, 1]) / np.pi, atol=1e-6)


def test_sphere_uv_faces_the_camera_upright():
    n = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    out = np.zeros((len(n), 2), np.float32)
    got = run_kernel(SRC, ["texture.cl"], "sphere_uv_k", [float4(n), out], len(n))[1]
    np.testing.assert_allclose(got[[0, 2, 3]], [[0.5, 0.5], [0.75, 0.5], [0.25, 0.5]], atol=1e-6)
    np.testing.assert_allclose(got[[1, 4], 1], [1.0, 0.0], atol=1e-6)


# --------------------------------------------------------------------------- scene schema


def scene_dict(kd, **shape) -> dict:
    return {
        "camera": {"eye": [0, 0, 3], "look_at": [0, 0, 0], "fov": 40, "width": 32, "height": 24},
        "materials": {"wall": {"kd": kd}},
        "shapes": [{"type": "quad", "material": "wall", **shape}],
        "lights": [{"type": "point", "position": [0, 0, 3], "intensity": 9}],
    }


@pytest.fixture
def texture_dir(tmp_path: Path) -> Path:
    img = (np.arange(12, dtype=np.uint8).reshape(2, 2, 3) * 20).astype(np.uint8)
    Image.fromarray(img).save(tmp_path / "small.png")
    return tmp_path


@pytest.mark.parametrize(
    "kd,shape,message",
    [
        ({"texture": "x.png"}, {}, "scene.toml: materials.wall.kd.texture: no such file 'x.png'"),
        ({"texture": "."}, {}, "scene.toml: materials.wall.kd.texture: is a folder, not an image file '.'"),
        ({"texture": 3}, {}, "scene.toml: materials.wall.kd.texture: must be a string (an image file name), got 3"),
        ({"procedural": "stripes"}, {}, "materials.wall.kd.procedural: must be one of checker, fakesphere, bricks"),
        ({"texture": "small.png", "procedural": "checker"}, {}, "materials.wall.kd.procedural: cannot be combined"),
        ({"scale": 2}, {}, 'materials.wall.kd: needs texture = "file.png" or procedural = one of'),
        ({"texure": "small.png"}, {}, "materials.wall.kd.texure: unknown key (did you mean 'texture'?)"),
        ({"texture": "small.png", "wrap": "tile"}, {}, "materials.wall.kd.wrap: must be one of repeat, clamp, mirror"),
        ({"texture": "small.png", "filter": "cubic"}, {}, "materials.wall.kd.filter: must be one of nearest, bilinear"),
        ({"texture": "small.png", "scale": [1, 0]}, {}, "materials.wall.kd.scale: must not be 0"),
        ({"texture": "small.png", "scale": [1, 2, 3]}, {}, "materials.wall.kd.scale: must be a list of 2 numbers"),
        ({"texture": "small.png", "factor": 2}, {}, "materials.wall.kd.factor: channels must be <= 1.0"),
        ({"procedural": "checker", "filter": "nearest"}, {}, "materials.wall.kd.filter: unknown key"),
        ({"procedural": "checker", "checks": 0}, {}, "materials.wall.kd.checks: must be >= 1, got 0"),
        ({"procedural": "checker", "colors": [0.5]}, {}, "materials.wall.kd.colors: must hold two colours"),
        ({"procedural": "checker", "colors": [0.5, 1.5]}, {}, "materials.wall.kd.colors[1]: channels must be <= 1.0"),
        (
            {"procedural": "bricks", "rows": 8, "mortar": 0.2},
            {},
            "materials.wall.kd.mortar: must be thinner than a brick",
        ),
        ({"procedural": "noise", "octaves": 9}, {}, "materials.wall.kd.octaves: must be <= 8, got 9"),
        (
            0.5,
            {"uv_mapping": "conical"},
            "shapes[0].uv_mapping: must be one of uv, planar, box, cylindrical, spherical",
        ),
        (0.5, {"uv_mapping": {"type": "box", "axis": "x"}}, "shapes[0].uv_mapping.axis: only planar, cylindrical"),
        (0.5, {"uv_mapping": {"type": "planar", "axis": "w"}}, "shapes[0].uv_mapping.axis: must be one of x, y, z"),
    ],
)
def test_texture_fields_are_validated_with_one_line_errors(texture_dir, kd, shape, message):
    with pytest.raises(SceneError) as err:
        clrender.load_dict(scene_dict(kd, **shape), source="scene.toml", base_dir=texture_dir)
    text = str(err.value)
    assert "\n" not in text
    assert message in text, text


def test_unreadable_texture_file_names_the_field(texture_dir):
    (texture_dir / "broken.png").write_bytes(b"not a png at all")
    with pytest.raises(SceneError) as err:
        clrender.load_dict(scene_dict({"texture": "broken.png"}), source="scene.toml", base_dir=texture_dir)
    assert str(err.value).startswith("scene.toml: materials.wall.kd.texture: 'broken.png': ")


def test_texture_images_are_decoded_from_srgb_and_bounded(texture_dir):
    scene = clrender.load_dict(scene_dict({"texture": "small.png", "scale": 4}), base_dir=texture_dir)
    ref = scene.materials[0].textures["kd"]
    raw = np.asarray(Image.open(texture_dir / "small.png"), np.float64) / 255
    np.testing.assert_allclose(ref.pixels, clrender.imageio.srgb_to_linear(raw), atol=1e-6)
    np.testing.assert_allclose(scene.materials[0].kd, ref.pixels.reshape(-1, 3).max(axis=0), rtol=1e-6)
    linear = clrender.load_dict(scene_dict({"texture": "small.png", "srgb": False}), base_dir=texture_dir)
    np.testing.assert_allclose(linear.materials[0].textures["kd"].pixels, raw, atol=1e-6)


def test_parse_texture_builds_the_uv_transform():
    f = Fields({"procedural": "checker", "scale": [4, 2], "offset": [0.5, 0.25], "rotate": 90}, "s", "kd")
    ref = parse_texture(f, Path("."), 1.0)
    np.testing.assert_allclose(ref.xform, [[0, -2], [4, 0]], atol=1e-12)
    np.testing.assert_allclose(ref.offset, [0.5, 0.25])


# --------------------------------------------------------------------------- renders


def emissive_quad_scene(emission, method_size=(40, 30), **quad) -> dict:
    w, h = method_size
    return {
        "camera": {"eye": [0.2, -0.1, 2.5], "look_at": [0, 0, 0], "fov": 45, "width": w, "height": h},
        "materials": {"glow": {"kd": 0.0, "emission": emission}},
        "shapes": [{"type": "quad", "material": "glow", **quad}],
    }


def quad_uv_per_pixel(scene, dx: float = 0.5, dy: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Where each pixel's ray through (x + dx, y + dy) meets the default quad (z = 0, [-1,1]^2):
    its (s, t), and a mask of rays inside the quad."""
    rec = camera_record(scene.camera)
    w, h = scene.camera.width, scene.camera.height
    eye = rec["eye"][0, :3].astype(np.float64)
    xs, ys = np.meshgrid(np.arange(w) + dx, np.arange(h) + dy)
    d = rec["corner"][0, :3] + xs[..., None] * rec["du"][0, :3] + ys[..., None] * rec["dv"][0, :3]
    t = -eye[2] / d[..., 2]
    p = eye + t[..., None] * d
    inside = (np.abs(p[..., 0]) < 0.999) & (np.abs(p[..., 1]) < 0.999)
    return (p[..., :2] + 1) / 2, inside


def texel_of(st: np.ndarray, rows: int, cols: int) -> np.ndarray:
    s, t = wrap_coord(st[..., 0], "repeat"), wrap_coord(st[..., 1], "repeat")
    return np.floor(s * cols).astype(int) * 1000 + np.floor(t * rows).astype(int)


@pytest.mark.parametrize("method", ["raycast", "whitted", "path"])
def test_emission_texture_seen_directly_is_the_texel(method, tmp_path):
    rng = np.random.default_rng(11)
    codes = rng.integers(0, 256, (6, 5, 3), dtype=np.uint8)
    Image.fromarray(codes).save(tmp_path / "e.png")
    d = emissive_quad_scene({"texture": "e.png", "filter": "nearest", "scale": [2, 1], "offset": [0.25, 0.0]})
    scene = clrender.load_dict(d, base_dir=tmp_path)
    img = clrender.render(scene, method=method, spp=1)  # the path tracer jitters inside the pixel

    def st_at(dx, dy):
        st, inside = quad_uv_per_pixel(scene, dx, dy)
        return st.reshape(-1, 2) * [2, 1] + [0.25, 0], inside.reshape(-1)

    st, ok = st_at(0.5, 0.5)
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):  # the whole pixel lies in one texel
        corner, inside = st_at(dx, dy)
        ok &= inside & (texel_of(corner, 6, 5) == texel_of(st, 6, 5))
    pixels = scene.materials[0].textures["emission"].pixels
    expected = nearest_ref(pixels, st[ok], "repeat")
    np.testing.assert_allclose(img.reshape(-1, 3)[ok], expected, rtol=1e-5, atol=1e-6)
    assert ok.sum() > 0.3 * st_at(0.5, 0.5)[1].sum()


@pytest.mark.parametrize("method", ["whitted", "path"])
def test_constant_texture_renders_like_the_constant(method, tmp_path):
    """A uniform image as kd (lit by a point light) and as an area light's emission gives the
    image of the plain colours: textures enter shading, light sampling and MIS consistently."""
    Image.fromarray(np.full((2, 2, 3), 153, np.uint8)).save(tmp_path / "grey.png")
    grey = float(clrender.imageio.srgb_to_linear(np.array(153 / 255)))

    def scene(kd, emission):
        return {
            "camera": {"eye": [0, 1, 3], "look_at": [0, 0, 0], "fov": 50, "width": 32, "height": 24},
            "materials": {"floor": {"kd": kd}, "lamp": {"kd": 0.0, "emission": emission, "two_sided": False}},
            "shapes": [
                {"type": "quad", "corner": [-2, 0, 2], "edge_u": [4, 0, 0], "edge_v": [0, 0, -4], "material": "floor"},
                {
                    "type": "quad",
                    "corner": [-0.3, 1.5, -0.3],
                    "edge_u": [0.6, 0, 0],
                    "edge_v": [0, 0, 0.6],
                    "material": "lamp",
                },
            ],
            "lights": [{"type": "point", "position": [1, 2, 1], "intensity": 3}],
        }

    plain = clrender.render(clrender.load_dict(scene(grey, 4 * grey)), method=method, spp=4, seed=3)
    tex = {"texture": "grey.png"}
    textured = clrender.render(
        clrender.load_dict(scene(tex, {**tex, "factor": 4.0}), base_dir=tmp_path), method=method, spp=4, seed=3
    )
    np.testing.assert_allclose(textured, plain, rtol=2e-5, atol=1e-6)


def test_procedural_checker_on_a_plane_uses_world_units(tmp_path):
    d = {
        "camera": {"eye": [0, 4, 0.001], "look_at": [0, 0, 0], "up": [0, 0, -1], "fov": 60, "width": 48, "height": 48},
        "materials": {
            "floor": {"kd": 0.0, "emission": {"procedural": "checker", "checks": 2, "scale": 0.5, "colors": [0.0, 1.0]}}
        },
        "shapes": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "floor"}],
    }
    scene = clrender.load_dict(d)
    img = clrender.render(scene, method="raycast")[..., 0]
    rec = camera_record(scene.camera)
    eye = rec["eye"][0, :3].astype(np.float64)
    xs, ys = np.meshgrid(np.arange(48) + 0.5, np.arange(48) + 0.5)
    dirs = rec["corner"][0, :3] + xs[..., None] * rec["du"][0, :3] + ys[..., None] * rec["dv"][0, :3]
    p = eye + (-eye[1] / dirs[..., 1])[..., None] * dirs
    s, t = p[..., 0], -p[..., 2]  # the plane's frame for n = +y: (+x, -z)
    expected = (np.floor(s).astype(int) + np.floor(t).astype(int)) & 1
    ok = (np.abs(s - np.round(s)) > 0.02) & (np.abs(t - np.round(t)) > 0.02)
    np.testing.assert_array_equal(img[ok], expected[ok])
