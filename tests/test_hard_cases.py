"""Hard cases for the whole pipeline (scene -> BVH -> kernels -> image).

Every case asserts finite output and, where it applies:

- no acne: with nothing between a surface and the light, Whitted (shadow rays) must equal ray
  casting (no shadow rays) exactly; a spurious self-shadow shows up as a difference;
- no leaks: light must not get through closed surfaces or their joins;
- agreement with a closed form (Lambert under a point light: kd/pi * I cos / r^2, computed in
  float64 from the same pixel-centre rays) or with an equivalent scene (scaled, invisible glass).

Kernel-level versions of some probes (single intersections, re-intersection) live in
tests/test_kernel_*.py; these go through load_dict, the BVH and the renderers.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest

import clrender
from clrender.camera import camera_record
from clrender.device_scene import LOCAL_SIZE, upload
from clrender.errors import SceneError
from clrender.methods import make_renderer
from clrender.program import build
from clrender.scene import METHODS

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- helpers


def pixel_rays(scene: clrender.Scene) -> tuple[np.ndarray, np.ndarray]:
    """Eye and unit pixel-centre directions (H, W, 3) in float64, from the camera record."""
    rec = camera_record(scene.camera)
    w, h = scene.camera.width, scene.camera.height
    xs, ys = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d = rec["corner"][0, :3].astype(np.float64) + xs[..., None] * rec["du"][0, :3] + ys[..., None] * rec["dv"][0, :3]
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return rec["eye"][0, :3].astype(np.float64), d


def lambert(p: np.ndarray, n: np.ndarray, light: np.ndarray, intensity: float, kd: float) -> np.ndarray:
    """kd/pi * I * max(cos, 0) / r^2 at points p with unit normals n facing the viewer."""
    to = light - p
    r2 = (to**2).sum(-1)
    cos = (n * to).sum(-1) / np.sqrt(r2)
    return kd / np.pi * intensity * np.clip(cos, 0.0, None) / r2


def render(scene: clrender.Scene, method: str, **kw) -> np.ndarray:
    r = make_renderer(scene, method, max_depth=kw.pop("max_depth", None))
    img = r.render(spp=kw.pop("spp", 1))
    assert np.isfinite(img).all(), f"{method}: non-finite pixels"
    assert r.stats.nonfinite == 0, f"{method}: {r.stats.nonfinite} non-finite samples"
    return img


def both(d: dict) -> tuple[clrender.Scene, np.ndarray, np.ndarray]:
    """The scene, its ray-cast image and its Whitted image."""
    scene = clrender.load_dict(d)
    return scene, render(scene, "raycast"), render(scene, "whitted")


def trace_closest(scene: clrender.Scene, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """kernels/trace_rays.cl over arbitrary rays: (t, prim) with prim = -1 on a miss."""
    device = clrender.get_device()
    dscene = upload(device, scene)
    kernel = build(device, ["trace_rays.cl"], dscene.defines).kernel("trace_closest")
    n = len(origins)

    def pad(a: np.ndarray) -> np.ndarray:
        out = np.zeros((n, 4), np.float32)  # C order: np.concatenate may keep a broadcast's strides
        out[:, :3] = a
        return out

    ctx, q, mf = device.context, device.queue, cl.mem_flags
    ob = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pad(origins))
    db = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pad(dirs))
    hb = cl.Buffer(ctx, mf.WRITE_ONLY, n * 16)
    kernel.set_args(*dscene.args, ob, db, np.int32(n), hb)
    cl.enqueue_nd_range_kernel(q, kernel, (-(-n // LOCAL_SIZE) * LOCAL_SIZE,), (LOCAL_SIZE,))
    hits = np.empty((n, 4), np.float32)
    cl.enqueue_copy(q, hits, hb)
    q.finish()
    return hits[:, 0], hits[:, 3].view(np.int32)


def f32_spacing(x: float) -> float:
    return float(np.spacing(np.float32(abs(x))))


def sphere_hits(o: np.ndarray, d: np.ndarray, centers, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest positive hit of pixel rays with spheres (float64, cancellation-free): t, normal
    facing the ray (t = inf on a miss)."""
    best = np.full(d.shape[:-1], np.inf)
    nrm = np.zeros_like(d)
    for c in centers:
        c = np.asarray(c, np.float64)
        f = o - c
        b = -(d * f).sum(-1)
        perp = f + b[..., None] * d
        disc = radius**2 - (perp**2).sum(-1)
        q = b + np.copysign(np.sqrt(np.maximum(disc, 0.0)), b)
        cc = (f * f).sum(-1) - radius**2
        with np.errstate(divide="ignore", invalid="ignore"):
            t0, t1 = np.minimum(cc / q, q), np.maximum(cc / q, q)
        t = np.where(t0 > 0, t0, t1)
        hit = (disc >= 0) & (t > 0) & (t < best)
        n = (o + t[..., None] * d - c) / radius
        best = np.where(hit, t, best)
        nrm = np.where(hit[..., None], n, nrm)
    facing = (nrm * d).sum(-1) > 0
    return best, np.where(facing[..., None], -nrm, nrm)


# --------------------------------------------------------------------------- scale and offset


def room(scale: float, offset: float, n: int = 32) -> dict:
    """Camera and point light inside a closed diffuse box [-1, 1]^3 * scale + offset: a convex
    room, so every wall point sees the light and shadow rays must all get through."""
    t = np.full(3, offset)

    def at(p):
        return [float(v) for v in np.asarray(p) * scale + t]

    return {
        "camera": {"eye": at([0.1, 0.2, 0.9]), "look_at": at([0.0, 0.0, -1.0]), "fov": 90.0, "width": n, "height": n},
        "materials": {"w": {"kd": 0.5}},
        "shapes": [{"type": "box", "material": "w", "transform": [{"scale": scale}, {"translate": t.tolist()}]}],
        "lights": [{"type": "point", "position": at([-0.3, 0.5, 0.2]), "intensity": 3.0 * scale * scale}],
    }


def box_inside_closed_form(scene, lo, hi, light, intensity, kd) -> np.ndarray:
    o, d = pixel_rays(scene)
    with np.errstate(divide="ignore"):
        tt = np.where(d > 0, (hi - o) / d, (lo - o) / d)
    axis = np.argmin(tt, axis=-1)[..., None]
    t = np.take_along_axis(tt, axis, -1)
    n = np.zeros_like(d)
    np.put_along_axis(n, axis, -np.sign(np.take_along_axis(d, axis, -1)), -1)
    return lambert(o + t * d, n, light, intensity, kd)


@pytest.mark.parametrize(
    ("scale", "offset"),
    [(1.0, 0.0), (1e-4, 0.0), (1e5, 0.0), (100.0, 1e5), (1.0, 1e5), (1e-4, 1.0)],
    ids=["unit", "scaled-1e-4", "scaled-1e5", "room100-at-1e5", "unit-at-1e5", "tiny-at-1"],
)
def test_closed_room_no_acne_and_closed_form(scale, offset):
    scene, ray, whit = both(room(scale, offset))
    assert np.array_equal(whit, ray), "acne: a wall shadows itself (whitted differs from raycast)"
    t = np.full(3, offset)
    light = np.array([-0.3, 0.5, 0.2]) * scale + t
    expected = box_inside_closed_form(scene, -scale + t, scale + t, light, 3.0 * scale**2, 0.5)
    # float32 can place geometry no better than the spacing of its coordinates
    rtol = 4e-6 + 16 * f32_spacing(offset) / scale
    np.testing.assert_allclose(whit[..., 0], expected, rtol=rtol)


def scaled_scene(d: dict, s: float) -> dict:
    """Every length times s; point intensities times s^2 so irradiance is unchanged."""
    d = copy.deepcopy(d)
    for key in ("eye", "look_at"):
        d["camera"][key] = [x * s for x in d["camera"][key]]
    for shape in d["shapes"]:
        steps = shape.get("transform", [])
        shape["transform"] = [*(steps if isinstance(steps, list) else [steps]), {"scale": s}]
    for light in d["lights"]:
        if light["type"] == "point":
            light["position"] = [x * s for x in light["position"]]
            light["intensity"] = [x * s * s for x in np.broadcast_to(light["intensity"], 3)]
    return d


@pytest.fixture(scope="module")
def cornell_dict() -> dict:
    d = tomllib.loads((REPO / "scenes" / "cornell_whitted.toml").read_text())
    d["camera"]["width"] = d["camera"]["height"] = 48
    return d


@pytest.mark.parametrize("s", [2.0**-13, 1e-4, 1e5])
def test_scaled_cornell_box_equals_unscaled(cornell_dict, s):
    """Mirror, glass, shadows and ambient, scaled by s: the same image. A power of two scales
    every float exactly, so the image is bit-identical; other factors round, and the few pixels
    on a discontinuity (silhouettes, shadow edges, their mirror images) may flip."""
    base = render(clrender.load_dict(cornell_dict), "whitted")
    img = render(clrender.load_dict(scaled_scene(cornell_dict, s)), "whitted")
    if np.log2(s) == int(np.log2(s)):
        assert np.array_equal(img, base)
        return
    rel = (np.abs(img - base) / np.maximum(base, 1e-2)).max(-1)
    assert np.percentile(rel, 99) < 1e-4
    assert np.mean(rel > 1e-3) < 0.01, f"{int((rel > 1e-3).sum())} pixels differ by > 1e-3"
    assert not ((img.max(-1) == 0) & (base.max(-1) > 0)).any(), "pixels went black: acne at this scale"


# --------------------------------------------------------------------------- spheres


SMALLPT_R = 1e5
SMALLPT_WALLS = [
    (SMALLPT_R + 1, 40.8, 81.6),
    (-SMALLPT_R + 99, 40.8, 81.6),
    (50, 40.8, SMALLPT_R),
    (50, 40.8, -SMALLPT_R + 170),
    (50, SMALLPT_R, 81.6),
    (50, -SMALLPT_R + 81.6, 81.6),
]


def test_smallpt_walls_of_huge_spheres():
    light, intensity = np.array([50.0, 65.0, 81.6]), 2000.0
    d = {
        "camera": {"eye": [50, 40, 160], "look_at": [50, 35, 0], "fov": 80.0, "width": 32, "height": 32},
        "materials": {"w": {"kd": 0.75}},
        "shapes": [{"type": "sphere", "center": list(c), "radius": SMALLPT_R, "material": "w"} for c in SMALLPT_WALLS],
        "lights": [{"type": "point", "position": light.tolist(), "intensity": intensity}],
    }
    scene, ray, whit = both(d)
    assert np.array_equal(whit, ray), "acne on the radius-1e5 walls"
    o, dirs = pixel_rays(scene)
    t, n = sphere_hits(o, dirs, SMALLPT_WALLS, SMALLPT_R)
    assert np.isfinite(t).all()
    expected = lambert(o + t[..., None] * dirs, n, light, intensity, 0.75)
    # wall centres at 1e5 are stored in float32: the surfaces move by up to ~ulp(1e5) = 0.008
    np.testing.assert_allclose(whit[..., 0], expected, rtol=2e-3)


@pytest.mark.parametrize("radius", [1e-3, 1e-6, 1e3])
def test_small_and_large_sphere_under_point_light(radius):
    c = np.array([0.2, -0.1, 0.3]) * radius
    light = c + np.array([2.0, 3.0, 2.0]) * radius
    d = {
        "camera": {
            "eye": (c + np.array([0.0, 0.5, 4.0]) * radius).tolist(),
            "look_at": c.tolist(),
            "fov": 40.0,
            "width": 32,
            "height": 32,
        },
        "materials": {"w": {"kd": 0.6}},
        "shapes": [{"type": "sphere", "center": c.tolist(), "radius": radius, "material": "w"}],
        "lights": [{"type": "point", "position": light.tolist(), "intensity": 5.0 * radius**2}],
    }
    scene, ray, whit = both(d)
    assert np.array_equal(whit, ray), "acne: the sphere shadows itself"
    o, dirs = pixel_rays(scene)
    t, n = sphere_hits(o, dirs, [c], radius)
    hit = np.isfinite(t)
    expected = np.where(hit, lambert(o + np.where(hit, t, 0)[..., None] * dirs, n, light, 5.0 * radius**2, 0.6), 0)
    lit = expected > 0
    assert lit.sum() > 100
    np.testing.assert_allclose(whit[..., 0][lit], expected[lit], rtol=2e-4)
    assert (whit[~lit] == 0).all()


# --------------------------------------------------------------------------- grazing


def grazing_plane(height: float, tilted: bool) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    n = np.array([0.3, 0.9, 0.1]) if tilted else np.array([0.0, 1.0, 0.0])
    n /= np.linalg.norm(n)
    p = np.array([3.0, -2.0, 7.0]) if tilted else np.zeros(3)
    u = np.cross(n, [0.0, 0.0, 1.0]) if tilted else np.array([0.0, 0.0, -1.0])
    u /= np.linalg.norm(u)
    light = p + 0.05 * n - 5.0 * u  # low over the horizon: shadow rays graze the plane too
    d = {
        "camera": {
            "eye": (p + height * n).tolist(),
            "look_at": (p + 10.0 * u).tolist(),
            "up": n.tolist(),
            "fov": 20.0,
            "width": 48,
            "height": 48,
        },
        "materials": {"w": {"kd": 0.5}},
        "shapes": [{"type": "plane", "point": p.tolist(), "normal": n.tolist(), "material": "w"}],
        "lights": [{"type": "point", "position": light.tolist(), "intensity": 10.0}],
    }
    return d, p, n, light


@pytest.mark.parametrize(("height", "tilted"), [(1e-2, False), (1e-4, False), (1e-3, True)])
def test_grazing_rays_on_a_plane(height, tilted):
    d, p0, n, light = grazing_plane(height, tilted)
    scene, ray, whit = both(d)
    assert np.array_equal(whit, ray), "acne: grazing shadow rays hit the plane they start on"
    o, dirs = pixel_rays(scene)
    t = ((p0 - o) @ n) / (dirs @ n)
    hit = t > 0
    assert hit.sum() > 500
    expected = lambert(o + t[..., None] * dirs, np.broadcast_to(n, dirs.shape), light, 10.0, 0.5)
    np.testing.assert_allclose(whit[..., 0][hit], expected[hit], rtol=1e-4)
    assert (whit[~hit] == 0).all()


def fan_floor(n_triangles: int, height: float) -> dict:
    """A floor z in [-10, 10] made of one fan of sliver triangles (apex at z = -10), seen from
    `height` above it, over a blue background."""
    xs = np.linspace(-10.0, 10.0, n_triangles + 1)
    return {
        "camera": {"eye": [0.0, height, 9.0], "look_at": [0.0, 0.0, -10.0], "fov": 20.0, "width": 64, "height": 64},
        "materials": {"w": {"kd": 0.5}},
        "shapes": [
            {
                "type": "mesh",
                "vertices": [[0.0, 0.0, -10.0]] + [[float(x), 0.0, 10.0] for x in xs],
                "triangles": [[0, i + 1, i + 2] for i in range(n_triangles)],
                "material": "w",
            }
        ],
        "lights": [{"type": "point", "position": [0.3, 2.0, 0.0], "intensity": 10.0}],
        "render": {"background": [0.0, 0.0, 1.0]},
    }


def fan_holes(d: dict) -> tuple[int, int]:
    scene = clrender.load_dict(d)
    img = render(scene, "raycast")
    o, dirs = pixel_rays(scene)
    t = -o[1] / dirs[..., 1]
    p = o + t[..., None] * dirs
    frac = (p[..., 2] + 10.0) / 20.0  # where the fan's width is 20 * frac
    inside = (t > 0) & (frac > 0.01) & (frac < 0.99) & (np.abs(p[..., 0]) < 10.0 * frac * 0.99)
    holes = inside & (img[..., 2] == 1.0) & (img[..., 0] == 0.0)  # background seen through the floor
    return int(inside.sum()), int(holes.sum())


def test_sliver_fan_floor_seen_at_a_moderate_angle_has_no_holes():
    floor, holes = fan_holes(fan_floor(200, 1e-1))
    assert floor > 1000 and holes == 0


def test_sliver_fan_floor_seen_at_grazing_angle_has_no_holes():
    floor, holes = fan_holes(fan_floor(200, 1e-3))
    assert floor > 1000
    assert holes == 0, f"{holes} of {floor} floor pixels show the background through the floor"


# --------------------------------------------------------------------------- dielectrics


def glass_sphere_from_inside(eye) -> dict:
    return {
        "camera": {"eye": list(eye), "look_at": [eye[0], eye[1], -1.0], "fov": 150.0, "width": 48, "height": 48},
        "materials": {"g": {"kt": 1.0, "ior": 1.5}},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "material": "g"}],
        "render": {"background": [1.0, 1.0, 1.0], "max_depth": 8},
    }


@pytest.mark.parametrize("eye", [(0.75, 0.0, 0.0), (0.5, -0.5, 0.3)])
def test_rays_from_inside_glass_sphere_total_internal_reflection(eye):
    """kt = 1, kr = 0: a ray leaving the unit sphere sees the white background (1); one beyond the
    critical angle (sin = 1/1.5) reflects at the same angle forever and ends black (0) at the
    depth limit. sin of the incidence angle is the impact parameter |eye x d|."""
    scene = clrender.load_dict(glass_sphere_from_inside(eye))
    img = render(scene, "whitted")
    o, dirs = pixel_rays(scene)
    sin_i = np.linalg.norm(np.cross(o, dirs), axis=-1)
    expected = (1.5 * sin_i < 1.0).astype(np.float32)
    clear = np.abs(1.5 * sin_i - 1.0) > 1e-3
    assert (expected == 0).sum() > 300  # some rays are trapped
    np.testing.assert_array_equal(img[..., 0][clear], expected[clear])


R_GLASS, R_WATER, N_GLASS, N_WATER = 0.6, 1.0, 1.5, 1.33


def glass_in_water(glass_ior: float) -> dict:
    eye = [0.55, 0.1, 0.0]  # inside the glass, off centre
    return {
        "camera": {"eye": eye, "look_at": [eye[0], 0.0, -1.0], "fov": 150.0, "width": 48, "height": 48},
        "materials": {"glass": {"kt": 1.0, "ior": glass_ior}, "water": {"kt": 1.0, "ior": N_WATER}},
        "shapes": [
            {"type": "sphere", "center": [0, 0, 0], "radius": R_GLASS, "material": "glass"},
            {"type": "sphere", "center": [0, 0, 0], "radius": R_WATER, "material": "water"},
        ],
        "render": {"background": [1.0, 1.0, 1.0], "max_depth": 16},
    }


def concentric_escape(scene: clrender.Scene, margin: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Which pixel rays escape a glass sphere in a concentric water sphere (camera in the glass).
    For spherically symmetric media n * (impact parameter) is conserved (Snell at every
    interface), so a ray crosses the interface at radius R from n_in to n_out iff
    L = n_glass |eye x d| < n_out R; a ray that reflects totally is trapped for good."""
    o, dirs = pixel_rays(scene)
    L = N_GLASS * np.linalg.norm(np.cross(o, dirs), axis=-1)
    escapes = (L < N_WATER * R_GLASS) & (L < 1.0 * R_WATER)
    clear = (np.abs(L - N_WATER * R_GLASS) > margin) & (np.abs(L - R_WATER) > margin)
    return escapes.astype(np.float32), clear


@pytest.mark.parametrize("method", ["whitted", "distributed", "hybrid"])
def test_nested_dielectrics_glass_in_water_absolute_ior(method):
    """Each ior absolute (glass 1.5, water 1.33): the rays' medium stacks (kernels/media.cl), started
    from the media around the eye (glass in water), make every interface refract by the ratio of
    its two sides, so Snell's law holds through both."""
    scene = clrender.load_dict(glass_in_water(N_GLASS))
    if method == "hybrid":  # rasterised primary hits, then whitted's rays
        from clrender.methods import make_renderer

        img = make_renderer(scene, method).render(spp=1)
    else:
        img = render(scene, method)
    expected, clear = concentric_escape(scene)
    assert (expected == 0).sum() > 200 and (expected == 1).sum() > 200
    if method == "distributed":  # its camera rays are jittered in the pixel: L moves by up to ~0.05
        expected, clear = concentric_escape(scene, margin=0.08)
    np.testing.assert_array_equal(img[..., 0][clear], expected[clear])


def test_more_nested_media_than_tracked_are_counted():
    """Six concentric glass shells, the camera outside: rays that enter a fifth are counted
    (MEDIA_DEPTH = 4, kernels/media.cl) and the image stays finite."""
    d = {
        "camera": {"eye": [0, 0, 8], "look_at": [0, 0, 0], "fov": 30.0, "width": 24, "height": 24},
        "materials": {f"g{i}": {"kt": 0.9, "ior": 1.1 + 0.1 * i} for i in range(6)},
        "shapes": [{"type": "sphere", "radius": 2.0 - 0.3 * i, "material": f"g{i}"} for i in range(6)],
        "render": {"background": [1.0, 1.0, 1.0], "max_depth": 12},
    }
    r = make_renderer(clrender.load_dict(d), "whitted")
    img = r.render(spp=1)
    assert np.isfinite(img).all() and r.stats.nonfinite == 0
    assert r.stats.medium_overflows > 0
    d["shapes"] = d["shapes"][:4]
    r = make_renderer(clrender.load_dict(d), "whitted")
    r.render(spp=1)
    assert r.stats.medium_overflows == 0


def test_nested_dielectric_type_with_exterior_ior():
    from clrender import scene as scene_module

    if "dielectric" not in getattr(scene_module, "MATERIAL_TYPES", ()):
        pytest.skip("no 'dielectric' material type in this build")
    d = glass_in_water(N_GLASS)
    d["materials"]["glass"] = {"type": "dielectric", "int_ior": N_GLASS, "ext_ior": N_WATER}
    d["materials"]["water"] = {"type": "dielectric", "int_ior": N_WATER, "ext_ior": 1.0}
    d["render"]["max_depth"] = 6  # Fresnel splits every hit in two
    scene = clrender.load_dict(d)
    img = render(scene, "whitted")
    expected, clear = concentric_escape(scene)
    assert (img[..., 0][clear & (expected == 0)] == 0).all(), "light escaped where it is trapped"
    assert (img[..., 0][clear & (expected == 1)] > 0.05).all(), "no light where rays escape"


TOUCHING_BASE = {
    "camera": {"eye": [0.0, 0.6, 3.0], "look_at": [0.0, 0.3, 0.0], "fov": 45.0, "width": 64, "height": 64},
    "materials": {"w": {"kd": 0.6}, "invisible": {"kt": 1.0, "ior": 1.0}},
    "shapes": [
        {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "w"},
        {"type": "quad", "corner": [-2, 0, -0.5], "edge_u": [4, 0, 0], "edge_v": [0, 3, 0], "material": "w"},
    ],
    "lights": [{"type": "point", "position": [0.7, 1.5, 1.5], "intensity": 4.0}],
}


def with_invisible_glass(shape: dict) -> tuple[np.ndarray, np.ndarray]:
    """Images without and with a kt = 1, ior = 1 object: it must not change anything."""
    d = copy.deepcopy(TOUCHING_BASE)
    base = render(clrender.load_dict(d), "whitted")
    d["shapes"].append({**shape, "material": "invisible"})
    return base, render(clrender.load_dict(d), "whitted")


@pytest.mark.parametrize(
    "shape",
    [
        {"type": "sphere", "center": [-0.4, 0.3, 0.3], "radius": 0.3},  # resting on the floor
        {"type": "sphere", "center": [0.5, 0.5, -0.2], "radius": 0.3},  # touching the wall
        {"type": "box", "min": [-0.2, 0.001, 0.2], "max": [0.3, 0.5, 0.7]},  # hovering just above
    ],
    ids=["sphere-on-floor", "sphere-on-wall", "box-above-floor"],
)
def test_touching_invisible_glass_changes_nothing(shape):
    base, img = with_invisible_glass(shape)
    np.testing.assert_allclose(img, base, rtol=1e-5, atol=1e-7)


def test_glass_box_flush_against_wall_changes_nothing():
    base, img = with_invisible_glass({"type": "box", "min": [0.3, 0.2, -0.5], "max": [0.8, 0.7, 0.0]})
    np.testing.assert_allclose(img, base, rtol=1e-5, atol=1e-7)


# --------------------------------------------------------------------------- meshes


@pytest.mark.parametrize(("scale", "offset"), [(1.0, 0.0), (1e-4, 0.0), (1e5, 0.0), (1.0, 1e4), (1e3, 1e5)], ids=str)
def test_closed_triangulated_sphere_from_inside_always_hit(icosphere, scale, offset):
    rng = np.random.default_rng(7)
    v, f = icosphere(3)
    v = v * (1 + rng.uniform(-0.02, 0.02, (len(v), 1)))  # jittered: no symmetry to hide behind
    centre = np.array([offset, -offset, offset])
    d = {
        "camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0], "width": 8, "height": 8},
        "shapes": [
            {
                "type": "mesh",
                "vertices": v.tolist(),
                "triangles": f.tolist(),
                "transform": [{"scale": scale}, {"translate": centre.tolist()}],
            }
        ],
    }
    scene = clrender.load_dict(d)
    n = 100_000
    origins = rng.uniform(-0.5, 0.5, (n, 3)) * scale + centre
    dirs = rng.standard_normal((n, 3))
    t, prim = trace_closest(scene, origins, dirs)
    assert (prim >= 0).all(), f"{int((prim < 0).sum())} of {n} rays escaped the closed mesh"
    assert np.isfinite(t).all() and (t > 0).all()
    # rays aimed exactly at every vertex and every edge midpoint
    tri = scene.meshes[0].positions
    targets = np.concatenate([tri.reshape(-1, 3), (tri[:, 0] + tri[:, 1]) / 2, (tri[:, 1] + tri[:, 2]) / 2])
    o = np.broadcast_to(centre + 0.01 * scale * rng.standard_normal(3), targets.shape)
    t, prim = trace_closest(scene, o, targets - o)
    assert (prim >= 0).all(), f"{int((prim < 0).sum())} vertex/edge-aimed rays escaped"


def floor_points(scene: clrender.Scene) -> np.ndarray:
    o, dirs = pixel_rays(scene)
    t = -o[1] / dirs[..., 1]
    return o + t[..., None] * dirs


def test_coplanar_overlapping_triangles():
    """Three overlapping shapes in the plane y = 0: every pixel shows one of them (either is
    right), never a hole or a self-shadow."""
    light = np.array([0.2, 1.5, 0.3])
    d = {
        "camera": {"eye": [0.0, 2.0, 2.0], "look_at": [0.0, 0.0, 0.0], "fov": 40.0, "width": 48, "height": 48},
        "materials": {"a": {"kd": 0.3}, "b": {"kd": 0.7}},
        "shapes": [
            {"type": "quad", "corner": [-1, 0, 1], "edge_u": [2, 0, 0], "edge_v": [0, 0, -2], "material": "a"},
            {
                "type": "quad",
                "corner": [-0.5, 0, 1.3],
                "edge_u": [1.7, 0, 0],
                "edge_v": [0.3, 0, -2.1],
                "material": "b",
            },
            {
                "type": "mesh",
                "vertices": [[-1.2, 0, -1.1], [1.1, 0, 0.9], [-0.3, 0, 1.2]],
                "triangles": [[0, 1, 2]],
                "material": "b",
            },
        ],
        "lights": [{"type": "point", "position": light.tolist(), "intensity": 3.0}],
    }
    scene, ray, whit = both(d)
    assert np.array_equal(whit, ray)
    p = floor_points(scene)
    la = lambert(p, np.broadcast_to([0.0, 1.0, 0.0], p.shape), light, 3.0, 0.3)
    lb = la * 0.7 / 0.3
    on = (np.abs(p[..., 0]) < 0.98) & (np.abs(p[..., 2]) < 0.98)
    got = whit[..., 0]
    ok = (np.abs(got - la) <= 1e-5 * la) | (np.abs(got - lb) <= 1e-5 * lb)
    assert on.sum() > 1000
    assert ok[on].all(), f"{int((~ok & on).sum())} pixels show neither surface"


def test_sliver_fan_renders_like_one_triangle():
    """4000 triangles of aspect ratio ~4000 tile one big triangle: the same image."""
    n_tri = 4000
    xs = np.linspace(-1.0, 1.0, n_tri + 1)
    verts = [[0.0, 0.0, -1.0]] + [[float(x), 0.0, 1.0] for x in xs]
    d = {
        "camera": {"eye": [0.0, 2.0, 2.0], "look_at": [0.0, 0.0, 0.0], "fov": 40.0, "width": 48, "height": 48},
        "materials": {"a": {"kd": 0.3}},
        "shapes": [{"type": "mesh", "vertices": verts, "triangles": [[0, i + 1, i + 2] for i in range(n_tri)]}],
        "lights": [{"type": "point", "position": [0.2, 1.5, 0.3], "intensity": 3.0}],
    }
    one = copy.deepcopy(d)
    one["shapes"] = [{"type": "mesh", "vertices": [verts[0], verts[1], verts[-1]], "triangles": [[0, 1, 2]]}]
    fan_scene, ray, fan = both(d)
    assert not fan_scene.warnings
    assert np.array_equal(fan, ray)
    single = render(clrender.load_dict(one), "whitted")
    covered = single.max(-1) > 0
    assert covered.sum() > 300
    assert not (covered & (fan.max(-1) == 0)).any(), "holes between the slivers"
    np.testing.assert_allclose(fan, single, rtol=1e-4, atol=1e-7)


# --------------------------------------------------------------------------- lights inside objects


@pytest.mark.parametrize(
    ("radius", "centre"), [(1.0, (0, 0, 0)), (1e-3, (0, 0, 0)), (1e4, (0, 0, 0)), (1.0, (100.0, -50.0, 20.0))]
)
@pytest.mark.parametrize("method", ["raycast", "whitted"])
def test_point_light_at_centre_of_diffuse_sphere(method, radius, centre):
    """pbrt's analytic scene: kd = 0.5, intensity pi r^2 at the centre of a sphere of radius r.
    Direct light alone is kd/pi * I / r^2 = 0.5 everywhere (global illumination would give 1)."""
    c = np.asarray(centre, np.float64)
    d = {
        "camera": {
            "eye": (c + [0, 0, 0.1 * radius]).tolist(),
            "look_at": (c + [0.3, 0.2, -1.0]).tolist(),
            "fov": 120.0,
            "width": 16,
            "height": 16,
        },
        "materials": {"w": {"kd": 0.5}},
        "shapes": [{"type": "sphere", "center": c.tolist(), "radius": radius, "material": "w"}],
        "lights": [{"type": "point", "position": c.tolist(), "intensity": np.pi * radius**2}],
    }
    img = render(clrender.load_dict(d), method)
    rtol = 2e-6 + 8 * f32_spacing(float(np.abs(c).max())) / radius
    np.testing.assert_allclose(img, 0.5, rtol=rtol)


@pytest.mark.skipif("path" not in METHODS, reason="no path tracer in this build")
def test_point_light_at_centre_of_diffuse_sphere_path_traced():
    """The same scene with global illumination: L = 0.5 + 0.5 L = 1 (pbrt-v4's analytic test)."""
    d = {
        "camera": {"eye": [0, 0, 0.1], "look_at": [0.3, 0.2, -1.0], "fov": 120.0, "width": 8, "height": 8},
        "materials": {"w": {"kd": 0.5}},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "material": "w"}],
        "lights": [{"type": "point", "position": [0, 0, 0], "intensity": np.pi}],
    }
    img = render(clrender.load_dict(d), "path", spp=256, max_depth=64)
    assert abs(float(img.mean()) - 1.0) < 0.01, img.mean()


def floating_box(light: list, camera: dict | None = None, lights: list | None = None) -> dict:
    return {
        "camera": camera or {"eye": [0, 2.0, 4.0], "look_at": [0, 0.3, 0], "fov": 60.0, "width": 48, "height": 48},
        "materials": {"w": {"kd": 0.7}},
        "shapes": [
            {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "w"},
            {"type": "box", "min": [-0.5, 0.2, -0.5], "max": [0.5, 1.2, 0.5], "material": "w"},
        ],
        "lights": lights or [{"type": "point", "position": light, "intensity": 5.0}],
    }


def test_light_inside_closed_box_does_not_leak():
    """The floor and the box's outside stay black; ray casting (no shadows) shows the test can see."""
    _, ray, whit = both(floating_box([0.1, 0.7, -0.1]))
    assert (ray > 0).sum() > 1000
    assert (whit == 0).all(), f"{int((whit.max(-1) > 0).sum())} pixels lit through the closed box"


def test_camera_inside_closed_box_with_lights_outside_sees_black():
    cam = {"eye": [0.1, 0.6, 0.3], "look_at": [0, 0.2, -0.5], "fov": 100.0, "width": 48, "height": 48}
    lights = [
        {"type": "point", "position": [0.3, 3.0, 0.2], "intensity": 5.0},
        {"type": "directional", "direction": [0.2, -1, 0.1], "irradiance": 2.0},
    ]
    _, ray, whit = both(floating_box([0, 0, 0], cam, lights))
    assert (ray > 0).sum() > 1000
    assert (whit == 0).all(), f"{int((whit.max(-1) > 0).sum())} pixels lit inside the closed box"


# --------------------------------------------------------------------------- rejected input

BASE = {"camera": {"eye": [0, 0, 4], "look_at": [0, 0, 0], "width": 8, "height": 8}}


@pytest.mark.parametrize(
    ("shape", "field", "words"),
    [
        (
            {
                "type": "quad",
                "corner": [0, 0, 0],
                "edge_u": [1, 0, 0],
                "edge_v": [2, 0, 0],
                "material": {"emission": 1},
            },
            "shapes[0].edge_v",
            "zero area",
        ),
        ({"type": "quad", "edge_u": [0, 0, 0], "material": {"emission": 1}}, "shapes[0].edge_v", "zero area"),
        (
            {
                "type": "mesh",
                "vertices": [[0, 0, 0], [1, 1, 1], [2, 2, 2]],
                "triangles": [[0, 1, 2]],
                "material": {"emission": 1},
            },
            "shapes[0]",
            "zero area",
        ),
        ({"type": "sphere", "radius": 0}, "shapes[0].radius", "must be > 0, got 0"),
        ({"type": "sphere", "radius": -1e-3}, "shapes[0].radius", "must be > 0"),
        ({"type": "sphere", "transform": {"scale": 0}}, "shapes[0].transform", "not invertible"),
        ({"type": "sphere", "transform": {"scale": 1e-20}}, "shapes[0].radius", ">= 1e-18"),
        ({"type": "box", "transform": {"scale": [1, 0, 1]}}, "shapes[0].transform", "not invertible"),
        (
            {"type": "box", "transform": {"matrix": [[1, 2, 3, 0], [2, 4, 6, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}},
            "shapes[0].transform",
            "not invertible",
        ),
        (
            {"type": "plane", "transform": [{"translate": [1, 2, 3]}, {"scale": [1, 0, 1]}]},
            "shapes[0].transform",
            "not invertible",
        ),
        ({"type": "box", "min": [0, 0, 0], "max": [1, 0, 1]}, "shapes[0].max", "must exceed min"),
    ],
    ids=[
        "zero-area-emitter-quad",
        "zero-edge-emitter-quad",
        "zero-area-emitter-mesh",
        "zero-radius",
        "negative-radius",
        "sphere-scaled-to-zero",
        "sphere-scaled-below-float32",
        "zero-scale-axis",
        "singular-matrix",
        "singular-plane-transform",
        "flat-box",
    ],
)
def test_degenerate_input_is_rejected_with_one_clear_line(shape, field, words):
    d = copy.deepcopy(BASE)
    d["shapes"] = [shape]
    with pytest.raises(SceneError) as info:
        clrender.load_dict(d, source="bad.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"bad.toml: {field}: "), msg
    assert words in msg, msg


# --------------------------------------------------------------------------- accumulation


def emitter_pixel(value: float) -> clrender.Scene:
    """A 1x1 image filled by an emissive quad: every sample is exactly `value`."""
    return clrender.load_dict(
        {
            "camera": {"eye": [0, 0, 2], "look_at": [0, 0, 0], "fov": 10.0, "width": 1, "height": 1},
            "materials": {"e": {"emission": value}},
            "shapes": [{"type": "quad", "material": "e"}],
        }
    )


def check_no_drift(value: float, spp: int) -> None:
    img = make_renderer(emitter_pixel(value), "raycast").render(spp=spp, seed=1)
    exact = float(np.float32(value))
    np.testing.assert_allclose(img.ravel(), exact, rtol=1e-6)


def test_naive_float32_sum_would_drift():
    """What the test below guards against: summing 1M samples of 0.7 in float32 is 1 % off."""
    naive = np.cumsum(np.full(1_000_000, 0.7, np.float32), dtype=np.float32)[-1] / 1e6
    assert abs(naive / np.float32(0.7) - 1) > 1e-3


@pytest.mark.parametrize("value", [0.7, 0.1, 3.3])
def test_one_million_samples_do_not_drift(value):
    check_no_drift(value, 1_000_000)


@pytest.mark.slow
@pytest.mark.parametrize("value", [0.7, 0.1])
def test_sixteen_million_samples_do_not_drift(value):
    check_no_drift(value, 1 << 24)


@pytest.mark.parametrize("radius", [None, 2.5], ids=["plane", "disk"])
def test_directional_light_on_a_plane_whose_normal_is_nearly_an_axis(radius):
    """Mitsuba's disk rotated -90 degrees about x has the normal (0, 1, 6e-17): a point on it at
    y = 0 must still get an offset (its error bound is isotropic, as a triangle's), else the
    plane blocks its own shadow rays wherever z < 0 (15 % of shapes.xml's floor pixels there
    came out dark). Lit by a directional light alone, two bounces, one sample a pixel: every
    sample on the floor is kd / pi * E * cos exactly, the same samples as with the normal
    exactly +y."""

    def render(normal):
        plane = {"type": "plane", "point": [0, 0, 0], "normal": normal, "material": "grey"}
        if radius is not None:
            plane["radius"] = radius
        cam = {"eye": [3, 2.5, 3], "look_at": [0, 0.3, 0], "up": [0, 1, 0], "fov": 50, "width": 32, "height": 32}
        d = {
            "camera": cam,
            "render": {"method": "path", "max_depth": 2, "background": [0, 0, 0]},
            "materials": {"grey": {"kd": 0.5}},
            "shapes": [plane],
            "lights": [{"type": "directional", "direction": [-1, -2, -0.5], "irradiance": [2, 2, 2]}],
        }
        renderer = make_renderer(clrender.load_dict(d), "path")
        return np.concatenate([renderer.render(spp=1, seed=k) for k in range(8)])

    img, exact = render([0, 1, 6.123234e-17]), render([0, 1, 0])
    lit = exact[..., 0] > 0
    assert lit.mean() > 0.3 and (radius is None or lit.mean() < 1)  # a disk: its rim in view
    np.testing.assert_array_equal(img[..., 0] > 0, lit)
    np.testing.assert_allclose(img[lit], 0.5 / np.pi * 2 * (2 / np.linalg.norm([1, 2, 0.5])), rtol=2e-6)
